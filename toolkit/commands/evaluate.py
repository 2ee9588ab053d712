"""``sacpid evaluate``: fixed baselines and trained policies on held-out terrain seeds.

``sacpid evaluate --policy PATH [--policy NAME=PATH ...] [--baselines hand,nominal[,NAME=FILE]]
--episodes 20 --seed 10000 --terrain flat,rough:1,rough:2 [--feedforward] --json FILE
--plots DIR``. ``PATH`` is a model zip with its ``.json`` metadata or an ONNX actor bundle
(a shipped ``data/policies/NAME`` of ``sacpid export --ship``, or a deploy bundle of ``sacpid
export``; :func:`toolkit.rl.controllers.load_policy`). Policies given under the same name
(training seeds) are evaluated one by one and aggregated over seeds. A ``NAME=FILE`` entry of
``--baselines`` is a tuned fixed-gain baseline written by ``sacpid tune`` (e.g.
``tuned=runs/tuned.json``). Prints a comparison table; the JSON holds every metric as ``{mean,
ci_low, ci_high}`` per controller, relative changes against each baseline (tuned ones
included), and the provenance (command, seeds, policies, tuned baselines, version, library
versions, date, commit). ``--episode-cache DIR`` keeps the fixed-gain controllers' episodes
there and reads back those of the same task (:mod:`toolkit.rl.episode_cache`).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import shlex
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from toolkit._io import check_output_path
from toolkit._provenance import code_commit, code_stamp
from toolkit.commands._common import outputs
from toolkit.commands.simulate import scenario_args, scenario_of_args
from toolkit.errors import ToolkitInputError

__all__ = ["cmd_evaluate", "print_table", "register"]

_REPO = Path(__file__).resolve().parents[2]


def register(subparsers) -> argparse.ArgumentParser:
    """Add the ``evaluate`` subcommand.

    Examples
    --------
    >>> p = argparse.ArgumentParser(); sub = p.add_subparsers(); _ = register(sub)
    >>> a = p.parse_args(["evaluate", "--baselines", "hand"])
    >>> a.episodes, a.seed, a.terrain
    (20, 10000, 'flat,rough:1,rough:2')
    """
    p = subparsers.add_parser(
        "evaluate",
        help="compare fixed-gain baselines and trained policies on held-out terrain seeds",
        description="Runs every controller through the same env and metrics on the same "
        "held-out seeds (>= 10000; training uses < 10000); means with 95% t-intervals.",
    )
    p.add_argument(
        "--policy", action="append", default=[], metavar="[NAME=]PATH",
        help="policy zip with its .json metadata, or an ONNX policy bundle folder "
        "(data/policies/NAME; repeatable; same NAME = training seeds)",
    )  # fmt: skip
    p.add_argument(
        "--baselines", default="hand,nominal",
        help="fixed baselines: hand, nominal and NAME=FILE tuned gains of sacpid tune "
        "(default hand,nominal)",
    )  # fmt: skip
    p.add_argument("--episodes", type=int, default=20, help="episodes per terrain (20)")
    p.add_argument("--seed", type=int, default=10000, help="first held-out seed (>= 10000)")
    p.add_argument("--terrain", default="flat,rough:1,rough:2", help="terrain levels")
    p.add_argument("--seconds", type=float, default=10.0, help="episode length in s (10)")
    p.add_argument("--feedforward", action="store_true", help="static gravity feedforward on")
    p.add_argument("--workers", type=int, default=1, help="parallel episode processes (1)")
    p.add_argument("--json", dest="json_out", metavar="FILE", help="write the results JSON here")
    p.add_argument("--plots", metavar="DIR", help="write the plots into this directory")
    p.add_argument("--quiet", action="store_true", help="no table on stdout")
    scenario_args(p)
    p.add_argument(
        "--suite",
        metavar="TOML",
        help="run the evaluation suite of this file "
        "(configs/eval_suite.toml): its scenarios, episodes, seeds and tuned schedule",
    )
    p.add_argument(
        "--oracle-dir",
        metavar="DIR",
        help="--suite: cache of the per-scenario "
        "oracles (tuned there once, reused while their key matches)",
    )
    p.add_argument("--no-oracle", action="store_true", help="--suite: skip the oracles")
    p.add_argument(
        "--episode-cache",
        metavar="DIR",
        help="keep the fixed-gain controllers' episodes here and read back those of the same "
        "task, files, toolkit code and library versions (a second run with another policy skips "
        "the baselines); off with uncommitted code",
    )
    outputs(p, json_out="file", plots="dir")
    p.set_defaults(handler=cmd_evaluate)
    return p


def cmd_evaluate(args: argparse.Namespace) -> int:
    """Handler of ``sacpid evaluate``; returns the exit status."""
    code_commit()  # read now: the code that runs, not the checkout when it ends
    if args.episode_cache is not None:
        check_output_path(args.episode_cache, "--episode-cache", directory=True)
    if args.suite:
        return _cmd_suite(args)
    if args.oracle_dir or args.no_oracle:
        raise ToolkitInputError("--oracle-dir and --no-oracle go with --suite")
    from toolkit.rl.evaluate import (
        evaluate,
        fixed_controller,
        load_policy,
        parse_terrains,
        tuned_controller,
    )

    feedforward = "static" if args.feedforward else None
    baselines = [b.strip() for b in args.baselines.split(",") if b.strip()]
    controllers = []
    for b in baselines:
        name, eq, path = b.partition("=")
        if eq:
            controllers.append(
                tuned_controller(name.strip(), path.strip(), feedforward=feedforward)
            )
        else:
            controllers.append(fixed_controller(b))
    controllers += [load_policy(spec, feedforward=feedforward) for spec in args.policy]
    if not controllers:
        raise ToolkitInputError("nothing to evaluate: give --policy and/or --baselines")
    levels = parse_terrains(args.terrain)
    legacy = _legacy_sets(controllers)
    scenario = scenario_of_args(args)
    t0 = time.perf_counter()
    summary, results = evaluate(
        controllers,
        episodes=args.episodes,
        seed=args.seed,
        levels=levels,
        feedforward=feedforward,
        seconds=args.seconds,
        workers=args.workers,
        scenario=scenario,
        episode_cache=args.episode_cache,
    )
    summary["provenance"] = {
        "command": shlex.join(["sacpid", *_argv(args)]),
        "setting": {"feedforward": feedforward},
        "terrain_levels": levels,
        "eval_seeds": [args.seed, args.seed + args.episodes - 1],
        "seed_split": "training terrain seeds < 10000, evaluation seeds >= 10000",
        "episodes_per_terrain": args.episodes,
        "episode_seconds": args.seconds,
        # The options' condition on each level of --terrain.
        **({"scenario": {**scenario.to_dict(), "terrain_level": levels}} if scenario else {}),
        "policies": {
            c.label: {
                "path": str(c.policy_path),
                **({"format": "onnx bundle"} if c.onnx_path is not None else {}),
                "algo": c.meta.get("algo"),
                "train_steps": c.meta.get("steps"),
                "train_seed": c.meta.get("seed"),
                "train_gain_violations": c.meta.get("gain_violations"),
                "trained": c.meta.get("date"),
            }
            for c in controllers
            if c.is_policy
        },
        **_tuned_provenance(controllers),
        **({"legacy_gain_set": True, "legacy_gain_sets": legacy} if legacy else {}),
        **code_stamp(),
        "wall_s": round(time.perf_counter() - t0, 1),
    }

    def draw(tmp: Path) -> list[str]:
        from toolkit.rl.result_plots import write_plots

        return [p.name for p in write_plots(summary, results, controllers, tmp)]

    _write_outputs(args, summary, draw)
    if not args.quiet:
        print_table(summary)
    return 0


def _write_outputs(
    args: argparse.Namespace, doc: dict[str, Any], draw: Callable[[Path], list[str]]
) -> None:
    """Write ``--plots`` (``draw(folder)`` names the files it drew there) and ``--json``.

    The plots and the JSON appear together or not at all: the plots are drawn into a
    temporary folder, the JSON written, and only then are the plots moved into --plots.
    """
    from toolkit._io import atomic_output_dir, atomic_write_text, plain_json

    with contextlib.ExitStack() as stack:
        if args.plots:
            tmp = stack.enter_context(atomic_output_dir(args.plots))
            doc["provenance"]["plots"] = [str(Path(args.plots) / name) for name in draw(tmp)]
        if args.json_out:
            atomic_write_text(args.json_out, json.dumps(plain_json(doc), indent=2) + "\n")


def _legacy_sets(controllers) -> list[str]:
    """The legacy (margin-only) gain sets the policies and tuned schedules adapt in, each said
    on stderr once; one recorded without its acknowledgement is refused (one line).

    A policy or tuned baseline made in a legacy set is evaluated in it: its metadata is the
    acknowledgement (files from before ``legacy_gain_set`` existed count as acknowledged, see
    :func:`toolkit.rl.controllers.controller_env_config`).
    """
    from toolkit.certify.gainset import check_legacy, load_gain_set
    from toolkit.rl.controllers import controller_env_config

    found: list[str] = []
    for c in controllers:
        if not (c.is_policy or c.is_tuned):
            continue
        cfg = controller_env_config(c)
        path = cfg.gain_set
        if not isinstance(path, str) or path in found:
            continue
        # Where the env finds it: the working directory, then the repository.
        where = next((f for f in (Path(path), _REPO / path) if f.is_file()), None)
        if where is not None:
            gs = load_gain_set(where)
            if check_legacy(gs, path, acknowledged=cfg.legacy_gain_set, command="sacpid evaluate"):
                found.append(path)
    return found


def _tuned_provenance(controllers) -> dict:
    """``{"tuned_baselines": {name: {path, score, ...}}}`` when there are any, else ``{}``."""
    tuned = {
        c.name: {
            "path": c.meta["tuned"],
            "labels": list(c.meta.get("labels", ())),
            "gains": [list(row) for row in c.initial_gains],
            "gain_set": c.meta["env_config"].get("gain_set"),
            "grouping": c.meta["env_config"].get("grouping"),
        }
        for c in controllers
        if c.is_tuned
    }
    return {"tuned_baselines": tuned} if tuned else {}


def _argv(args: argparse.Namespace) -> list[str]:
    out = ["evaluate"]
    for spec in args.policy:
        out += ["--policy", spec]
    out += ["--baselines", args.baselines, "--episodes", str(args.episodes)]
    out += ["--seed", str(args.seed), "--terrain", args.terrain, "--seconds", str(args.seconds)]
    if args.feedforward:
        out.append("--feedforward")
    if args.workers != 1:
        out += ["--workers", str(args.workers)]
    if args.episode_cache is not None:
        out += ["--episode-cache", args.episode_cache]
    for dest in ("payload", "speed", "pushes", "friction", "kt_scale"):
        if getattr(args, dest, None) is not None:
            out += ["--" + dest.replace("_", "-"), f"{getattr(args, dest):g}"]
    if args.json_out:
        out += ["--json", args.json_out]
    if args.plots:
        out += ["--plots", args.plots]
    return out


def _cmd_suite(args: argparse.Namespace) -> int:
    """``sacpid evaluate --suite FILE``: :func:`toolkit.rl.suite.run_suite`, its table, JSON
    (with provenance) and plot (``--plots DIR``: ``suite.png``)."""
    import sys

    from toolkit.rl.suite import load_suite, run_suite
    from toolkit.rl.suite_report import print_suite, write_suite_plot

    if scenario_of_args(args) is not None:
        raise ToolkitInputError("--suite sets the scenarios; drop --payload, --speed, --pushes, "
                                "--friction and --kt-scale")  # fmt: skip
    suite = load_suite(args.suite)
    if not args.no_oracle and not args.oracle_dir:
        raise ToolkitInputError("--suite needs --oracle-dir DIR for the oracles (or --no-oracle)")
    t0 = time.perf_counter()
    argv = ["evaluate", "--suite", args.suite]
    for spec in args.policy:
        argv += ["--policy", spec]
    argv += ["--oracle-dir", args.oracle_dir] if args.oracle_dir else []
    argv += ["--no-oracle"] if args.no_oracle else []
    argv += ["--workers", str(args.workers)] if args.workers != 1 else []
    argv += ["--episode-cache", args.episode_cache] if args.episode_cache is not None else []
    argv += ["--json", args.json_out] if args.json_out else []
    argv += ["--plots", args.plots] if args.plots else []

    def log(msg: str) -> None:
        if not args.quiet:
            print(f"sacpid evaluate: {msg}", file=sys.stderr)

    doc = run_suite(
        suite, policies=args.policy, oracle_dir=args.oracle_dir, oracle=not args.no_oracle,
        workers=args.workers, log=log, episode_cache=args.episode_cache,
    )  # fmt: skip
    doc["provenance"] = {
        "command": shlex.join(["sacpid", *argv]),
        "suite": args.suite,
        "config": {
            "episodes": suite.episodes,
            "seconds": suite.seconds,
            "feedforward": suite.feedforward,
            "tuned": suite.tuned,
            "oracle": vars(suite.oracle),
        },
        "eval_seeds": [suite.seed, suite.seed + suite.episodes - 1],
        "seed_split": "training and oracle-tuning seeds < 10000, evaluation seeds >= 10000",
        "scenarios": [{"name": n, **s.to_dict()} for n, s in suite.scenarios],
        "policies": list(args.policy),
        **code_stamp(),
        "wall_s": round(time.perf_counter() - t0, 1),
    }

    def draw(tmp: Path) -> list[str]:
        write_suite_plot(doc, Path(tmp) / "suite.png")
        return ["suite.png"]

    _write_outputs(args, doc, draw)
    if not args.quiet:
        print_suite(doc)
    return 0


_TABLE = (
    ("avg_mech_power_w", "P mech W", 3),
    ("avg_elec_power_w", "P batt W", 3),
    ("cot", "CoT_elec", 3),
    ("cot_mech", "CoT_mech", 3),
    ("tracking_rmse_rad", "RMSE rad", 4),
    ("speed_ratio", "speed/cmd", 2),
    ("distance_m", "dist m", 2),
    ("fell", "fall rate", 2),
)

#: What the table's CoT columns are (printed under it).
_COT_NOTE = (
    "CoT_elec = battery energy / (m g d) (JSON 'cot', alias 'cot_elec'); CoT_mech = "
    "sum |tau qdot| dt / (m g d), the paper's definition; speed/cmd = achieved / commanded "
    "forward speed; 'short' = episodes under 70% of the commanded distance"
)


def print_table(summary: dict) -> None:
    """Print means [95% CI] per controller and the changes against the baselines."""
    ctrl = summary["controllers"]
    rel = summary.get("relative_change", {})
    tot = summary.get("totals", {})
    print(f"{'controller':20} " + " ".join(f"{h:>22}" for _, h, _ in _TABLE) + "  short")
    for name, m in ctrl.items():
        cells = []
        for key, _, d in _TABLE:
            s = m.get(key)
            cells.append(
                f"{_num(s['mean'], d)} [{_num(s['ci_low'], d)},{_num(s['ci_high'], d)}]"
                if s
                else "-"
            )
        print(f"{name:20} " + " ".join(f"{c:>22}" for c in cells) + _short_flag(tot.get(name)))
    over = summary.get("relative_change_over_seeds", {})
    for name, by in rel.items():
        for base, row in by.items():
            seeds = over.get(name, {}).get(base, {})
            cells = [_change(row.get(k), seeds.get(k)) for k, _, _ in _TABLE]
            print(f"{name + ' ' + base:20} " + " ".join(f"{c:>22}" for c in cells))
    if over:
        print("(changes of a name with several training seeds: [95% interval over the seeds])")
    print(
        "totals: "
        + "; ".join(
            f"{n}: {t['episodes']} episodes, {t['falls']} falls, {t['fallbacks']} fallbacks, "
            f"{t['gain_violations']} gain violations"
            + (f", {t['short_distance']} short" if "short_distance" in t else "")
            for n, t in tot.items()
        )
    )
    print(_COT_NOTE)
    if "id_floor_power_w" in next(iter(ctrl.values()), {}):
        floor = next(iter(ctrl.values()))["id_floor_power_w"]["mean"]
        print(f"inverse-dynamics floor of the gait: {floor:.3f} W")


def _short_flag(totals: dict | None) -> str:
    """``  2/5 SHORT`` when episodes covered under 70% of the commanded distance, else
    ``  0/5``."""
    if not totals or "short_distance" not in totals:
        return ""
    n, k = totals["episodes"], totals["short_distance"]
    return f"  {k}/{n}" + (" SHORT" if k else "")


def _change(mean: float | None, seeds: dict | None) -> str:
    """``-14.7%``, or ``-14.7% [-23.2,-6.2]`` with the interval over training seeds."""
    if mean is None:
        return "-"
    if not seeds:
        return f"{mean:+.1f}%"
    return f"{mean:+.1f}% [{seeds['ci_low']:+.1f},{seeds['ci_high']:+.1f}]"


def _num(x: float, digits: int) -> str:
    return "nan" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"
