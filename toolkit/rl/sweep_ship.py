"""A finished sweep's policies picked by training return and shipped as policy bundles.

The last mile of a sweep (:mod:`toolkit.rl.sweep`): per configuration (grid point), the seed
to ship is picked on **training data only** (:data:`PICK_RULE`: the highest mean return over
the last :data:`PICK_EPISODES` training episodes of the trial's ``episodes.csv``), never on the
held-out evaluation that the sweep also ran. :func:`training_return` and :func:`pick_trial`
give the merged results file its ``training_return`` and ``picked`` entries;
:func:`ship_sweep` (``sacpid sweep --config X --ship DIR``) writes, with
:func:`toolkit.deploy.ship.ship_policy` (the ONNX actor checked against the zip):

- ``DIR/seeds/NAME_sS/``: every trial's policy bundle, ``S`` its training seed;
- ``DIR/NAME/``: the picked trial's policy, shipped again under the configuration's name;
- ``DIR/picked_BASE.json``: the ship manifest: the rule, each configuration's picked trial
  and seed, every trial's training return, the bundles and the zips' SHA-256, the provenance.

Each bundle is exactly what ``sacpid export --ship --policy RUN/trials/TRIAL/policy.zip --out
BUNDLE`` writes, and its manifest records that command.

``NAME`` is ``BASE`` (the sweep's name, or ``--ship-name``) for a sweep of one configuration,
else ``BASE`` followed by the values of the grid keys that vary (:func:`ship_names`). A run
folder that is missing, holds another sweep, or has an unfinished trial (no policy at the full
budget, or no evaluation), and a bundle that exists already, are refused in one line before
anything is written; the bundles are built in a temporary folder inside ``DIR``
(``DIR/.sweep-ship.*.tmp``, locked while its ship runs) and moved into place at the end, so a
failed parity check leaves nothing behind. A staging folder left by a killed ship (SIGKILL,
power loss: no ``finally`` ran) is removed by the next ship into ``DIR``, which says so in one
line on stderr; one whose ship still runs (its lock held) is left alone.

Examples
--------
>>> PICK_EPISODES, PICK_RULE.startswith("the trial with the highest training return")
(5, True)
"""

from __future__ import annotations

__all__ = [
    "PICK_EPISODES",
    "PICK_RULE",
    "SHIP_FORMAT",
    "pick_trial",
    "ship_names",
    "ship_sweep",
    "training_return",
]

import contextlib
import csv
import json
import math
import os
import re
import shutil
import sys
import tempfile
from pathlib import Path
from typing import IO, Any

from toolkit.errors import ToolkitInputError
from toolkit.rl.curves import CURVE_WINDOW
from toolkit.rl.sweep_config import SweepSpec

#: Training episodes averaged for a trial's training return: the window of ``sacpid curves``'
#: ``final_return`` and of the rule the shipped policies were picked by (data/policies/README.md).
PICK_EPISODES = CURVE_WINDOW

#: How a configuration's policy to ship is picked among its seeds (stated in the merged results
#: file and the ship manifest).
PICK_RULE = (
    f"the trial with the highest training return: the mean return of the last {PICK_EPISODES} "
    "training episodes in the episodes.csv of its run (all of them when it has fewer; the "
    "stochastic policy on training terrains, seeds < 10000; the final_return of sacpid "
    "curves); a tie goes to the lowest seed; held-out evaluation numbers are never looked at"
)

#: ``format`` of the ship manifest.
SHIP_FORMAT = "sacpid-sweep-ship/1"

_NAME = re.compile(r"^[A-Za-z0-9_.-]{1,60}$")
#: A ship's staging folder ``DIR/.sweep-ship.XXXX.tmp`` and the lock file it holds there.
_STAGE_PREFIX, _STAGE_SUFFIX, _STAGE_LOCK = ".sweep-ship.", ".tmp", ".lock"


def training_return(source: str | os.PathLike[str]) -> dict[str, Any]:
    """A trial's training return: the mean return of the last :data:`PICK_EPISODES` training
    episodes of its training curve (in the order they finished).

    ``source`` is a run folder (its ``episodes.csv``, ``policy.json`` and ``policy.zip``), a
    shipped policy bundle ``NAME/`` (its ``NAME.csv``, byte for byte the run's
    ``episodes.csv``, and ``NAME.json``; :mod:`toolkit.deploy.policy`) or a training curve
    ``X.csv`` itself (``X.json`` and ``X.zip`` beside it, or the bundle it lies in): the one
    rule for a sweep's trials and for the shipped policies the README reports.

    Returns
    -------
    dict
        ``{"seed", "mean", "episodes", "last_step", "curve", "policy"}``: the training seed
        (from the metadata; None without it), the mean (None when the curve has no finished
        episode or one of those returns is not a number), how many episodes it averages (fewer
        than :data:`PICK_EPISODES` in a short run), the agent step of the last one, and the
        paths of the CSV and of the policy (the run's ``policy.zip``, or the bundle).

    Examples
    --------
    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> rows = [f"{250 * i},{r},250" for i, r in enumerate([-9, -5, -4, -3, -2, -1], 1)]
    >>> _ = (d / "episodes.csv").write_text("step,return,length\\n" + "\\n".join(rows) + "\\n")
    >>> r = training_return(d)
    >>> r["mean"], r["episodes"], r["last_step"], r["seed"]
    (-3.0, 5, 1500, None)
    >>> r = training_return("data/policies/sac_paper")  # a shipped bundle
    >>> r["curve"], r["episodes"], r["seed"] is not None
    ('data/policies/sac_paper/sac_paper.csv', 5, True)
    """
    curve, meta, policy = _curve_files(Path(source))
    rows: list[tuple[float, float]] = []
    if curve.is_file():
        with curve.open(newline="") as fh:
            for row in csv.DictReader(fh):
                rows.append((_number(row.get("step")), _number(row.get("return"))))
    last = rows[-PICK_EPISODES:]
    ok = bool(last) and all(math.isfinite(r) for _, r in last)
    seed = None
    with contextlib.suppress(OSError, ValueError, AttributeError):
        seed = json.loads(meta.read_text()).get("seed")
    step = last[-1][0] if last else math.nan
    return {
        "seed": seed,
        "mean": sum(r for _, r in last) / len(last) if ok else None,
        "episodes": len(last),
        "last_step": int(step) if math.isfinite(step) else None,
        "curve": str(curve),
        "policy": str(policy),
    }


def pick_trial(returns: dict[str, dict[str, Any]]) -> dict[str, Any] | None:
    """The trial :data:`PICK_RULE` picks among ``{trial_id: training_return(...)}``; None when
    none has a training return.

    Examples
    --------
    >>> pick_trial({"c0_seed0": {"seed": 0, "mean": -5.0, "policy": "a.zip"},
    ...             "c0_seed1": {"seed": 1, "mean": -2.0, "policy": "b.zip"},
    ...             "c0_seed2": {"seed": 2, "mean": -2.0, "policy": "c.zip"}})["trial"]
    'c0_seed1'
    """
    have = [(tid, r) for tid, r in returns.items() if r.get("mean") is not None]
    if not have:
        return None
    # The highest mean; among equal means the lowest seed, then trial id: no hidden order.
    tid, best = min(have, key=lambda kv: (-kv[1]["mean"], _seed_key(kv[1].get("seed")), kv[0]))
    return {
        "trial": tid,
        "seed": best.get("seed"),
        "training_return": best["mean"],
        "episodes": best.get("episodes"),
        "policy": best["policy"],
        "among": sorted(returns),
        "rule": PICK_RULE,
    }


def ship_names(spec: SweepSpec, base: str | None = None) -> dict[str, str]:
    """``{configuration label: bundle name}``: ``base`` (default the sweep's name) alone for
    one configuration, else followed by the values of the grid keys that vary, ``_``-joined.

    Raises
    ------
    ToolkitInputError
        For a name that is not 1-60 letters, digits, ``_``, ``-`` or ``.``.

    Examples
    --------
    >>> from toolkit.rl.sweep_config import sweep_from_dict
    >>> spec = sweep_from_dict({"base": "configs/sac_solo12.toml", "seeds": [0],
    ...     "grid": {"algo": ["td3", "ddpg"], "steps": [300]}}, "sweep_cmp.toml")
    >>> ship_names(spec)
    {'algo=td3 steps=300': 'cmp_td3', 'algo=ddpg steps=300': 'cmp_ddpg'}
    """
    base = spec.name if base is None else base
    if not _NAME.match(base):
        raise ToolkitInputError(
            f"--ship-name must be 1-60 letters, digits, '_', '-' or '.', got {base!r}"
        )
    points = {t.label: t.point for t in spec.trials()}
    varying = [k for k, values in spec.grid.items() if len(values) > 1]
    out = {}
    for label, point in points.items():
        parts = [re.sub(r"[^A-Za-z0-9.-]+", "-", str(point[k])) for k in varying]
        out[label] = "_".join([base, *parts])[:120]
    if len(set(out.values())) < len(out):
        raise ToolkitInputError(f"two configurations of sweep {spec.name} get one bundle name")
    return out


def ship_sweep(
    spec: SweepSpec,
    run_dir: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    name: str | None = None,
    command: str = "",
) -> dict[str, Any]:
    """Ship every trial of a finished sweep and each configuration's picked one (module
    docstring); returns the ship manifest (written as ``out/picked_BASE.json``).

    Raises
    ------
    ToolkitInputError
        Before anything is written: ``run_dir`` missing, not a sweep's run folder or another
        sweep's; an unfinished trial; a configuration without a training return; a bundle or
        the manifest already in ``out``. After: what :func:`~toolkit.deploy.ship.ship_policy`
        refuses (then nothing is left in ``out``).

    Examples
    --------
    >>> from toolkit.rl.sweep_config import load_sweep
    >>> ship_sweep(load_sweep("configs/sweep_sac_paper_switching.toml"), "no/such/run", "x")
    ... # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    toolkit.errors.ToolkitInputError: no sweep run folder no/such/run (run sacpid sweep ...
    """
    from toolkit._io import plain_json
    from toolkit._provenance import code_commit, code_stamp
    from toolkit.deploy.ship import ship_policy
    from toolkit.rl.config import config_hash

    code_commit()  # read now: the code that runs, not the checkout when it ends
    run, target = Path(run_dir), Path(out)
    base = spec.name if name is None else name
    names = ship_names(spec, base)
    _check_finished(spec, run)
    plan = _plan(spec, run, target, names)
    manifest_path = target / f"picked_{base}.json"
    for path in [manifest_path, *(p for c in plan.values() for p in c["_targets"])]:
        if path.exists() and not (path.is_dir() and not any(path.iterdir())):
            raise ToolkitInputError(
                f"--ship {target}: {path} exists; ship to a new folder or give another --ship-name"
            )
    target.mkdir(parents=True, exist_ok=True)
    stale = _remove_stale_stages(target)
    if stale:
        print(
            f"sacpid sweep: removed {len(stale)} staging folder(s) of an interrupted --ship "
            f"in {target}: {', '.join(stale)}",
            file=sys.stderr,
        )
    stage = Path(tempfile.mkdtemp(prefix=_STAGE_PREFIX, suffix=_STAGE_SUFFIX, dir=target))
    lock: IO[str] | None = None
    try:
        lock = _hold_lock(stage / _STAGE_LOCK)  # held to the end: the stage is in use
        (stage / "seeds").mkdir()
        moves: list[tuple[Path, Path]] = []
        for conf in plan.values():
            for row in conf["seeds"]:
                bundle = Path(row["bundle"])
                m = ship_policy(
                    row["policy"], stage / "seeds" / bundle.name, command=_export(row, bundle)
                )
                row["policy_sha256"] = m["policy"]["sha256"]
                moves.append((stage / "seeds" / bundle.name, bundle))
            picked = conf["picked"]
            bundle = Path(conf["bundle"])
            m = ship_policy(picked["policy"], stage / bundle.name, command=_export(picked, bundle))
            picked["policy_sha256"] = m["policy"]["sha256"]
            moves.append((stage / bundle.name, bundle))
            del conf["_targets"]
        manifest = {
            "format": SHIP_FORMAT,
            "rule": PICK_RULE,
            "rule_episodes": PICK_EPISODES,
            "sweep": spec.name,
            "run_dir": str(run),
            "configurations": plan,
            "provenance": {
                "command": command or f"sacpid sweep --config {spec.path} --ship {target}",
                "sweep_config": spec.path,
                "sweep_sha256": spec.sha256(),
                "base_config": spec.base,
                "train_config_hashes": {t.trial_id: config_hash(t.config) for t in spec.trials()},
                "seeds": list(spec.seeds),
                **code_stamp(),
            },
        }
        text = json.dumps(plain_json(manifest), indent=2, allow_nan=False) + "\n"
        (stage / manifest_path.name).write_text(text)
        (target / "seeds").mkdir(exist_ok=True)
        for src, dst in moves:
            if dst.is_dir():
                dst.rmdir()  # empty (checked above): replaced by the bundle
            os.replace(src, dst)
        os.replace(stage / manifest_path.name, manifest_path)  # last: it names the bundles
    finally:
        shutil.rmtree(stage, ignore_errors=True)
        if lock is not None:
            lock.close()
    return manifest


def _check_finished(spec: SweepSpec, run: Path) -> None:
    """Refuse a run folder that is not this sweep's, or one with an unfinished trial."""
    from toolkit.rl.sweep import EVALUATION_FILE, _trained, _trial_params

    where = f"sacpid sweep --config {spec.path or 'SWEEP.toml'}"
    if not run.is_dir():
        raise ToolkitInputError(f"no sweep run folder {run} (run {where} first, or give its --out)")
    try:
        have = json.loads((run / "sweep.json").read_text()).get("sweep_sha256")
    except (OSError, ValueError, AttributeError):
        raise ToolkitInputError(
            f"{run} holds no readable sweep.json: not a sweep's run folder"
        ) from None
    if have != spec.sha256():
        raise ToolkitInputError(
            f"run folder {run} holds another sweep (hash {str(have)[:12]} there, "
            f"{spec.sha256()[:12]} of {spec.path}); give the --out it ran in"
        )
    trials = spec.trials()
    unfinished = [
        t.trial_id
        for t in trials
        if not (
            _trained(run / "trials" / t.trial_id, _trial_params(t))
            and (run / "trials" / t.trial_id / EVALUATION_FILE).is_file()
        )
    ]
    if unfinished:
        raise ToolkitInputError(
            f"{len(unfinished)} of {len(trials)} trials unfinished in {run} "
            f"({', '.join(unfinished)}): run {where} again to finish them, then ship"
        )


def _plan(spec: SweepSpec, run: Path, target: Path, names: dict[str, str]) -> dict[str, Any]:
    """Per configuration: its name, point, every seed's training return and bundle, the pick."""
    plan: dict[str, Any] = {}
    for t in spec.trials():
        conf = plan.setdefault(t.label, {"name": names[t.label], "point": t.point, "seeds": []})
        r = training_return(run / "trials" / t.trial_id)
        bundle = target / "seeds" / f"{names[t.label]}_s{t.seed}"
        conf["seeds"].append({
            "trial": t.trial_id, "seed": t.seed, "training_return": r["mean"],
            "episodes": r["episodes"], "last_step": r["last_step"], "curve": r["curve"],
            "policy": r["policy"], "bundle": str(bundle),
        })  # fmt: skip
    for label, conf in plan.items():
        rows = {row["trial"]: {**row, "mean": row["training_return"]} for row in conf["seeds"]}
        picked = pick_trial(rows)
        if picked is None:
            raise ToolkitInputError(
                f"configuration {label!r}: no trial has a training return (no finished "
                "training episode in episodes.csv); nothing to pick"
            )
        conf["bundle"] = str(target / conf["name"])
        conf["picked"] = {k: picked[k] for k in ("trial", "seed", "training_return", "policy")}
        conf["picked"]["seed_bundle"] = next(
            row["bundle"] for row in conf["seeds"] if row["trial"] == picked["trial"]
        )
        conf["_targets"] = [Path(conf["bundle"]), *(Path(r["bundle"]) for r in conf["seeds"])]
    return plan


def _export(row: dict[str, Any], bundle: Path) -> str:
    """The ``sacpid export --ship`` line that writes this bundle (recorded in its manifest)."""
    import shlex

    return shlex.join(
        ["sacpid", "export", "--ship", "--policy", row["policy"], "--out", str(bundle)]
    )


def _curve_files(source: Path) -> tuple[Path, Path, Path]:
    """``(curve, metadata, policy)`` of a run folder, a policy bundle or a curve CSV."""
    if source.suffix == ".csv" and not source.is_dir():
        if source.name == "episodes.csv":  # a run's own curve: the run folder's files
            return _curve_files(source.parent)
        bundle = source.parent
        policy = bundle if bundle.name == source.stem else source.with_suffix(".zip")
        return source, source.with_suffix(".json"), policy
    bundle_curve = source / f"{source.name}.csv"
    if not (source / "episodes.csv").is_file() and bundle_curve.is_file():
        return bundle_curve, source / f"{source.name}.json", source
    return source / "episodes.csv", source / "policy.json", source / "policy.zip"


def _remove_stale_stages(target: Path) -> list[str]:
    """Remove the staging folders in ``target`` of ships that no longer run; their names.

    Only ``.sweep-ship.*.tmp`` folders (this module's own) are touched, and only when no
    process holds their lock: the lock goes with its process, however it ended, so a folder
    whose lock can be taken is a killed ship's (or one killed before it locked it; a ship
    between its ``mkdtemp`` and its lock would lose its folder and fail, before any move).
    On Windows (no :func:`fcntl.flock`) none is removed.
    """
    removed = []
    for path in sorted(target.glob(f"{_STAGE_PREFIX}*{_STAGE_SUFFIX}")):
        if path.is_symlink() or not path.is_dir() or _locked(path / _STAGE_LOCK):
            continue
        shutil.rmtree(path, ignore_errors=True)
        if not path.exists():
            removed.append(path.name)
    return removed


def _hold_lock(path: Path) -> IO[str]:
    """``path`` opened and exclusively locked (:func:`fcntl.flock`) until it is closed."""
    fh = path.open("w")
    if sys.platform != "win32":  # no flock there; an open file cannot be removed anyway
        import fcntl

        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    return fh


def _locked(path: Path) -> bool:
    """Whether a running process holds the lock file ``path`` (False when there is none)."""
    if sys.platform == "win32":
        return True  # no flock: a running ship's folder cannot be told apart, so it stays
    import fcntl

    try:
        with path.open() as fh:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)  # released when fh closes
    except FileNotFoundError:
        return False
    except OSError:  # BlockingIOError: held; another error: not ours to judge, leave it
        return True
    return False


def _number(text: str | None) -> float:
    try:
        return float(text) if text not in (None, "") else math.nan
    except ValueError:  # a malformed cell: no number, so no training return from this row
        return math.nan


def _seed_key(seed: Any) -> float:
    return float(seed) if isinstance(seed, int | float) else math.inf
