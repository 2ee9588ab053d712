"""``sacpid sweep``: seeds x configurations as Ray Tune trials, each trained and evaluated.

``sacpid sweep --config configs/sweep_NAME.toml [--out runs/sweeps/NAME] [--results
data/results/sweep_NAME.json] [--cpus N | --address ADDR]``. The sweep TOML (see
:mod:`toolkit.rl.sweep`) is checked whole before Ray starts. Re-running the same command
after a kill resumes the sweep (finished trials are kept, a trial that was running continues
from its last checkpoint); a changed sweep against an existing run folder is refused. The
results file holds every finished trial's evaluation and, per configuration, the mean over
seeds of each metric with a 95% t-interval, with the provenance (command, sweep config and its
hash, each trial's training config hash, seeds, version, library versions, commit), and per
configuration the trial picked by training return (:data:`toolkit.rl.sweep_ship.PICK_RULE`).
It is written when at least one trial finished (exit status 1 while any is unfinished).
While the trials run, their progress goes to stderr (:mod:`toolkit.rl.sweep_progress`).

``sacpid sweep --config configs/sweep_NAME.toml [--out RUN] --ship DIR [--ship-name BASE]``
runs nothing: it ships the finished sweep in ``RUN`` (:func:`toolkit.rl.sweep_ship.ship_sweep`):
every trial's policy bundle in ``DIR/seeds/BASE_sS/``, each configuration's picked one in
``DIR/BASE/`` (a suffix of the varying grid values when there are several configurations) and
the manifest ``DIR/picked_BASE.json``; a missing or other sweep's run folder, an unfinished
trial or an existing bundle is refused in one line before anything is written.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from toolkit._provenance import code_commit, code_stamp
from toolkit.commands._common import outputs
from toolkit.errors import ToolkitInputError

__all__ = ["cmd_sweep", "print_table", "register"]


def register(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``sweep`` subcommand.

    Examples
    --------
    >>> p = argparse.ArgumentParser(); sub = p.add_subparsers(); _ = register(sub)
    >>> a = p.parse_args(["sweep", "--config", "configs/sweep_sac_paper_switching.toml"])
    >>> a.cpus, a.address, a.out
    (None, None, None)
    """
    p = subparsers.add_parser(
        "sweep",
        help="run seeds x configurations as Ray Tune trials (train + evaluate), resumable",
        description="Each grid point of the sweep TOML and each seed is a Ray Tune trial: a "
        "resumable training then an evaluation on held-out seeds. Re-run the same command "
        "to resume a killed sweep; results merge into one JSON with provenance.",
    )
    p.add_argument("--config", help="sweep TOML (e.g. configs/sweep_sac_paper_switching.toml)")
    p.add_argument("--out", help="run folder: Ray's state and the trials (runs/sweeps/NAME)")
    p.add_argument("--results", help="merged results JSON (data/results/sweep_NAME.json)")
    p.add_argument(
        "--cpus", type=int,
        help="CPUs of the local Ray (default: this machine's); a trial takes one per env worker",
    )  # fmt: skip
    p.add_argument("--address", help="join the Ray cluster at this address instead")
    p.add_argument(
        "--ship", metavar="DIR",
        help="run nothing: ship the finished sweep of --out as policy bundles (every seed in "
        "DIR/seeds/BASE_sS, the one picked by training return in DIR/BASE) with a manifest",
    )  # fmt: skip
    p.add_argument(
        "--ship-name", metavar="BASE",
        help="--ship: the bundles' base name (default: the sweep's name)",
    )  # fmt: skip
    p.add_argument("--quiet", action="store_true", help="no table on stdout")
    outputs(p, out="dir", results="file", ship="dir")
    p.set_defaults(handler=cmd_sweep)
    return p


def cmd_sweep(args: argparse.Namespace) -> int:
    """Handler of ``sacpid sweep``; returns the exit status (1 when trials are unfinished)."""
    code_commit()  # read now: the code that runs, not the checkout when it ends
    from toolkit._io import atomic_write_text, check_output_path, plain_json
    from toolkit.rl.sweep import check_run_dir, load_sweep, merge_results, run_sweep

    if not args.config:
        raise ToolkitInputError("give --config FILE (a sweep TOML, e.g. configs/sweep_*.toml)")
    if args.cpus is not None and args.address:
        raise ToolkitInputError("give --cpus (a local Ray) or --address (a cluster), not both")
    if args.ship is not None:
        return _ship(args)
    if args.ship_name is not None:
        raise ToolkitInputError("--ship-name goes with --ship DIR")
    spec = load_sweep(args.config)
    out = Path(args.out or f"runs/sweeps/{spec.name}")
    results = Path(args.results or f"data/results/sweep_{spec.name}.json")
    check_output_path(out, "--out", directory=True)
    check_output_path(results, "--results")
    cpus = args.cpus
    if not args.address:
        cpus = cpus or _machine_cpus()
        need = max(t.config.workers for t in spec.trials())
        if need > cpus:
            raise ToolkitInputError(
                f"a trial needs {need} CPUs (env workers) but the local Ray has {cpus} (--cpus)"
            )
    resumed = check_run_dir(spec, out)
    n = len(spec.trials())
    print(
        f"sacpid sweep: {'resuming' if resumed else 'starting'} {spec.name}: {n} trials in {out}",
        file=sys.stderr,
    )
    t0 = time.perf_counter()
    statuses = run_sweep(spec, out, cpus=cpus, address=args.address)
    merged = merge_results(spec, out)
    merged["statuses"] = statuses
    merged["provenance"] = _provenance(args, spec, out, cpus, resumed, t0)
    for tid, status in statuses.items():
        if status.startswith("error"):
            print(f"sacpid sweep: trial {tid} failed: {status[7:]}", file=sys.stderr)
    if not merged["trials"]:
        # A results file of no finished trial holds nothing to report and, in data/results,
        # would be taken for a result; the run folder keeps what the trials left to resume.
        print(
            f"sacpid sweep: no trial of {n} finished; {results} not written; run the same "
            "command again to resume them",
            file=sys.stderr,
        )
        return 1
    atomic_write_text(results, json.dumps(plain_json(merged), indent=2) + "\n")
    if not args.quiet:
        print_table(merged)
        print(f"results: {results}")
    if merged["missing"]:
        print(
            f"sacpid sweep: {len(merged['missing'])} of {n} trials unfinished "
            f"({', '.join(merged['missing'])}); run the same command again to resume them",
            file=sys.stderr,
        )
        return 1
    return 0


def _ship(args: argparse.Namespace) -> int:
    """``sacpid sweep --ship DIR``: pick by training return and ship a finished sweep."""
    from toolkit.rl.sweep import load_sweep
    from toolkit.rl.sweep_ship import PICK_EPISODES, ship_sweep

    for flag in ("results", "cpus", "address"):
        if getattr(args, flag) is not None:
            raise ToolkitInputError(f"--ship runs nothing and writes no results: drop --{flag}")
    spec = load_sweep(args.config)
    out = Path(args.out or f"runs/sweeps/{spec.name}")
    command = shlex.join(["sacpid", *_argv(args)])
    manifest = ship_sweep(spec, out, args.ship, name=args.ship_name, command=command)
    if not args.quiet:
        for label, conf in manifest["configurations"].items():
            pick = conf["picked"]
            seeds = ", ".join(
                f"{r['seed']} {_num(r['training_return'])}" for r in conf["seeds"]
            )  # fmt: skip
            print(
                f"{label}: picked {pick['trial']} (seed {pick['seed']}), training return "
                f"{_num(pick['training_return'])} over its last {PICK_EPISODES} training "
                f"episodes (seeds: {seeds}) -> {conf['bundle']}; every seed in "
                f"{Path(args.ship) / 'seeds'}/{conf['name']}_s*"
            )
        print(f"manifest: {Path(args.ship) / ('picked_' + (args.ship_name or spec.name))}.json")
    return 0


def _num(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.2f}"


def _machine_cpus() -> int:
    """The CPUs this process may run on (a container's share, not the host's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        return os.cpu_count() or 1


def _provenance(
    args: argparse.Namespace, spec: Any, out: Path, cpus: int | None, resumed: bool, t0: float
) -> dict[str, Any]:
    import ray

    from toolkit.rl.config import config_hash

    ev = spec.evaluation
    return {
        "command": shlex.join(["sacpid", *_argv(args)]),
        "sweep_config": spec.path,
        "sweep": spec.source,
        "sweep_sha256": spec.sha256(),
        "base_config": spec.base,
        "base_config_hash": config_hash(spec.base_config),
        "train_config_hashes": {t.trial_id: config_hash(t.config) for t in spec.trials()},
        "seeds": list(spec.seeds),
        "eval_seeds": [ev.seed, ev.seed + ev.episodes - 1],
        "seed_split": "training terrain seeds < 10000, evaluation seeds >= 10000",
        "run_dir": str(out),
        "ray": {"version": ray.__version__, "address": args.address, "cpus": cpus},
        "resumed": resumed,
        **code_stamp(),
        "wall_s": round(time.perf_counter() - t0, 1),
    }


def _argv(args: argparse.Namespace) -> list[str]:
    out = ["sweep", "--config", args.config]
    for flag in ("out", "results", "cpus", "address", "ship", "ship_name"):
        value = getattr(args, flag, None)
        if value is not None:
            out += [f"--{flag.replace('_', '-')}", str(value)]
    return out


_TABLE = (
    ("avg_mech_power_w", "P mech W", 3),
    ("tracking_rmse_rad", "RMSE rad", 4),
    ("cot_mech", "CoT_mech", 3),
    ("speed_ratio", "speed/cmd", 2),
    ("fell", "fall rate", 2),
)


#: What the table's numbers are (printed under it).
_NOTE = (
    "(means over training seeds of each seed's held-out evaluation; [95% t-interval over seeds])"
)


def print_table(merged: dict[str, Any]) -> None:
    """Per configuration: the mean over seeds [95% interval] of the policy's metrics, then its
    change against each baseline (percent, interval over seeds).

    Examples
    --------
    >>> s = {"mean": 1.0, "ci_low": 0.5, "ci_high": 1.5, "n": 2}
    >>> print_table({"configurations": {"algo=sac": {"seeds": [0, 1], "metrics":
    ...     {"avg_mech_power_w": s}, "relative_change": {"vs_hand": {"avg_mech_power_w": s}}}}})
    ... # doctest: +NORMALIZE_WHITESPACE
    configuration                  seeds   P mech W [95%]   RMSE rad [95%]   CoT_mech [95%]
      speed/cmd [95%]  fall rate [95%]
    algo=sac                           2  1.000 [0.500,1.500]   -   -   -   -
      vs_hand                             +1.0% [+0.5,+1.5]   -   -   -   -
    (means over training seeds of each seed's held-out evaluation; [95% t-interval over seeds])
    """
    heads = " ".join(f"{h + ' [95%]':>16}" for _, h, _ in _TABLE)
    print(f"{'configuration':30} {'seeds':>5} {heads}")
    for label, entry in merged["configurations"].items():
        m = entry["metrics"]
        cells = [_cell(m.get(k), d) for k, _, d in _TABLE]
        print(f"{label:30} {len(entry['seeds']):5d}  " + "   ".join(cells))
        for base, row in entry.get("relative_change", {}).items():
            cells = [_change(row.get(k)) for k, _, _ in _TABLE]
            print(f"  {base:28} {'':5}  " + "   ".join(cells))
        pick = entry.get("picked")
        if pick:
            print(
                f"  picked by training return: {pick['trial']} (seed {pick['seed']}, mean "
                f"return {_num(pick['training_return'])} of its last {pick['episodes']} "
                "training episodes)"
            )
    print(_NOTE)


def _cell(s: dict[str, Any] | None, digits: int) -> str:
    if not s or s.get("mean") is None or not math.isfinite(s["mean"]):
        return "-"
    return f"{s['mean']:.{digits}f} [{s['ci_low']:.{digits}f},{s['ci_high']:.{digits}f}]"


def _change(s: dict[str, Any] | None) -> str:
    if not s or s.get("mean") is None or not math.isfinite(s["mean"]):
        return "-"
    return f"{s['mean']:+.1f}% [{s['ci_low']:+.1f},{s['ci_high']:+.1f}]"
