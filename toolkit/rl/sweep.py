"""Sweeps on Ray Tune: seeds x configurations, each a resumable training plus an evaluation.

The sweep TOML (base training config, grid, evaluation) is parsed and validated by
:mod:`toolkit.rl.sweep_config`; its names are re-exported here.

Each (configuration, seed) is one Ray Tune trial (:func:`run_trial`): it trains with
:func:`toolkit.rl.train.train` into ``<run>/trials/cK_seedS`` (resuming from that folder's
newest checkpoint when a killed sweep is run again), evaluates the policy beside the baselines
with :func:`toolkit.rl.evaluate.evaluate`, writes ``evaluation.json`` there and reports the
policy's metrics to Tune. Ray's own state lives in ``<run>/tune`` (``Tuner.restore`` skips
finished trials); the baselines' episodes are run once and kept in ``<run>/episodes``
(:data:`EPISODE_CACHE`, :mod:`toolkit.rl.episode_cache`); ``<run>/sweep.json`` records the
sweep's hash, so that a changed sweep is refused against an existing run folder.
:func:`merge_results` gathers the finished trials: per configuration, the mean over seeds of
each metric with a 95% t-interval, and the trial picked by training return (:data:`PICK_RULE`,
:func:`training_return` and :func:`pick_trial`, re-exported from :mod:`toolkit.rl.sweep_ship`):
the policy to ship (:func:`toolkit.rl.sweep_ship.ship_sweep`), chosen on training data, never
on the evaluation.

Examples
--------
>>> from toolkit.rl import sweep_config
>>> load_sweep is sweep_config.load_sweep, EVALUATION_FILE, PICK_EPISODES
(True, 'evaluation.json', 5)
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import sys
from pathlib import Path
from typing import Any

from toolkit.errors import ToolkitInputError
from toolkit.rl.config import AgentConfig, config_from_dict, config_hash, config_to_dict
from toolkit.rl.sweep_config import (
    GRID_KEYS,
    SweepEvaluation,
    SweepSpec,
    SweepTrial,
    load_sweep,
    sweep_from_dict,
)
from toolkit.rl.sweep_progress import PROGRESS_INTERVAL, SweepProgress
from toolkit.rl.sweep_ship import PICK_EPISODES, PICK_RULE, pick_trial, training_return

__all__ = [
    "GRID_KEYS",
    "PICK_EPISODES",
    "PICK_RULE",
    "SweepEvaluation",
    "SweepSpec",
    "SweepTrial",
    "check_run_dir",
    "load_sweep",
    "merge_results",
    "pick_trial",
    "run_sweep",
    "run_trial",
    "sweep_from_dict",
    "training_return",
    "trial_result",
]

#: What a trial writes beside its training run.
EVALUATION_FILE = "evaluation.json"
#: The run folder's store of the baselines' episodes (:mod:`toolkit.rl.episode_cache`),
#: shared by its trials.
EPISODE_CACHE = "episodes"


def check_run_dir(spec: SweepSpec, run_dir: str | os.PathLike[str]) -> bool:
    """Refuse a run folder holding another sweep; True when it holds this one (resume).

    A new folder gets ``sweep.json`` (the sweep's hash and content) written.
    """
    from toolkit._io import atomic_write_text

    run = Path(run_dir)
    record = run / "sweep.json"
    digest = spec.sha256()
    if record.is_file():
        try:
            have = json.loads(record.read_text()).get("sweep_sha256")
        except (OSError, ValueError, AttributeError):
            have = None
        if have != digest:
            raise ToolkitInputError(
                f"run folder {run} holds another sweep (sweep config or base config changed: "
                f"hash {str(have)[:12]} there, {digest[:12]} now); give a new --out"
            )
        return True
    if run.is_dir() and any(run.iterdir()):
        raise ToolkitInputError(
            f"run folder {run} is not empty and holds no sweep.json; give a new --out"
        )
    doc = {"name": spec.name, "sweep_sha256": digest, "sweep": spec.source, "path": spec.path}
    atomic_write_text(record, json.dumps(doc, indent=2, default=str) + "\n")
    return False


def run_sweep(
    spec: SweepSpec,
    run_dir: str | os.PathLike[str],
    *,
    cpus: int | None = None,
    address: str | None = None,
    progress_interval: float = PROGRESS_INTERVAL,
) -> dict[str, str]:
    """Run (or resume) the sweep's trials on Ray Tune; returns ``{trial_id: status}``.

    A local Ray with ``cpus`` CPUs is started (and shut down after), or the cluster at
    ``address`` is joined. Each trial asks for as many CPUs as its training config has env
    workers. When ``<run>/tune`` holds Tune's state of an earlier, killed run,
    :meth:`ray.tune.Tuner.restore` continues it: finished trials are kept, unfinished and
    errored ones run again (resuming from their own checkpoints). A status is ``finished``,
    ``unfinished`` (stopped by Ctrl-C) or ``error: <the exception's last line>``.

    While it runs, a line on ``stderr`` when a trial starts, resumes, ends its training or is
    evaluated, and every ``progress_interval`` seconds the agent steps of each training trial
    with its rate and time left (:class:`toolkit.rl.sweep_progress.SweepProgress`).
    """
    import ray
    from ray import tune

    run = Path(run_dir).resolve()
    trials = spec.trials()
    started = False
    if not ray.is_initialized():
        kwargs: dict[str, Any] = {"include_dashboard": False, "logging_level": "ERROR"}
        if address:
            ray.init(address=address, **kwargs)
        else:
            ray.init(num_cpus=cpus, **kwargs)
        started = True
    try:
        trainable = tune.with_resources(run_trial, _trial_resources)
        exp = run / "tune"
        if tune.Tuner.can_restore(str(exp)):
            tuner = tune.Tuner.restore(str(exp), trainable, resume_errored=True)
        else:
            space = {
                "trial": tune.grid_search([_trial_params(t) for t in trials]),
                "run": {"cwd": os.getcwd(), "out": str(run), "evaluation": _eval_params(spec)},
            }
            tuner = tune.Tuner(
                trainable,
                param_space=space,
                tune_config=tune.TuneConfig(trial_dirname_creator=_trial_dirname),
                run_config=tune.RunConfig(
                    name="tune",
                    storage_path=str(run),
                    verbose=0,
                    failure_config=tune.FailureConfig(max_failures=0),
                ),
            )
        # Tune prints its experiment box and paths on stdout: moved to stderr, so that stdout
        # holds the sweep's table only. Its status table is off (verbose=0); the trial folders
        # say how far each trial is, on stderr (toolkit.rl.sweep_progress).
        budgets = {t.trial_id: t.config.steps for t in trials}
        with (
            contextlib.redirect_stdout(sys.stderr),
            SweepProgress(run, budgets, interval=progress_interval),
        ):
            grid = tuner.fit()
        out: dict[str, str] = {}
        for i in range(len(grid)):
            res = grid[i]
            tid = (res.config or {}).get("trial", {}).get("trial_id")
            if tid is None:
                continue
            if res.error:
                # The exception's last line (Ray wraps it in its own traceback text).
                lines = [ln for ln in str(res.error).strip().splitlines() if ln.strip()]
                out[tid] = f"error: {lines[-1].strip() if lines else type(res.error).__name__}"
            else:
                out[tid] = "finished" if res.metrics else "unfinished"
        return out
    finally:
        if started:
            ray.shutdown()


def run_trial(params: dict[str, Any]) -> None:
    """The Tune trainable: one trial's (resumed) training, evaluation and report.

    ``params`` is Tune's config: ``{"trial": {...}, "run": {"cwd", "out", "evaluation"}}``.
    A finished training (``policy.json`` at the budget, same config hash) is not repeated,
    nor an evaluation already written for the same policy.
    """
    from ray import tune

    os.chdir(params["run"]["cwd"])  # Tune starts trials in its own folder: relative paths
    trial = params["trial"]
    folder = Path(params["run"]["out"]) / "trials" / trial["trial_id"]
    result = trial_result(trial, folder, params["run"]["evaluation"])
    tune.report(_flat_metrics(result))


def trial_result(trial: dict[str, Any], folder: Path, evaluation: dict[str, Any]) -> dict[str, Any]:
    """Train (or resume, or reuse) and evaluate one trial in ``folder``; its result dict."""
    from toolkit._io import atomic_write_text, file_sha256, plain_json
    from toolkit.rl.checkpoint import list_checkpoints
    from toolkit.rl.train import train

    cfg = config_from_dict(trial["train_config"])
    if not _trained(folder, trial):
        train(cfg, folder, resume=bool(list_checkpoints(folder)))
    policy = folder / "policy.zip"
    stamp = {"policy_sha256": file_sha256(policy), "evaluation": evaluation}
    path = folder / EVALUATION_FILE
    if path.is_file():
        try:
            done = json.loads(path.read_text())
        except (OSError, ValueError):
            done = {}
        if done.get("stamp") == stamp:
            return done
    # The baselines' episodes are the same in every trial: kept beside the trials, run once.
    cache = folder.parent.parent / EPISODE_CACHE
    summary = _evaluate(cfg, policy, evaluation, workers=int(trial.get("cpus", 1)), cache=cache)
    meta = json.loads(policy.with_suffix(".json").read_text())
    doc = {
        "trial_id": trial["trial_id"],
        "configuration": trial["label"],
        "point": trial["point"],
        "seed": trial["seed"],
        "train_config_hash": trial["train_config_hash"],
        "train_steps": meta.get("steps"),
        "train_gain_violations": meta.get("gain_violations"),
        "policy": str(policy),
        "stamp": stamp,
        "summary": summary,
        "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
    }
    atomic_write_text(path, json.dumps(plain_json(doc), indent=2) + "\n")
    return doc


def merge_results(spec: SweepSpec, run_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """The finished trials of a run folder, per configuration summarised over seeds.

    Returns
    -------
    dict
        ``{"configurations": {label: {"point", "seeds", "trials", "metrics": {metric: {mean,
        ci_low, ci_high, n}}, "relative_change": {vs_B: {metric: ...}}, "baselines": {B:
        {metric: ...}}, "training_return": {trial_id: {...}}, "picked": {...}}}, "trials":
        {trial_id: {...}}, "missing": [trial_id, ...], "pick_rule": PICK_RULE}`` (each
        metric's interval is a 95% t-interval over the seeds' means; the baselines' numbers
        are those of the configuration's first finished seed, the same held-out episodes).
        ``training_return`` is :func:`training_return` of each finished trial and ``picked``
        :func:`pick_trial`'s choice among them: the policy to ship, by :data:`PICK_RULE`.
    """
    from toolkit.rl.evaluate import summarize

    run = Path(run_dir)
    trials, missing = {}, []
    for t in spec.trials():
        path = run / "trials" / t.trial_id / EVALUATION_FILE
        try:
            trials[t.trial_id] = json.loads(path.read_text())
        except (OSError, ValueError):
            missing.append(t.trial_id)
    configs: dict[str, Any] = {}
    for t in spec.trials():
        if t.trial_id not in trials:
            continue
        doc = trials[t.trial_id]["summary"]
        entry = configs.setdefault(
            t.label,
            {"point": t.point, "seeds": [], "trials": [], "_runs": [], "training_return": {}},
        )
        entry["seeds"].append(t.seed)
        entry["trials"].append(t.trial_id)
        entry["_runs"].append(doc)
        entry["training_return"][t.trial_id] = training_return(run / "trials" / t.trial_id)
    for entry in configs.values():
        entry["picked"] = pick_trial(entry["training_return"])
        runs = entry.pop("_runs")
        metrics = runs[0]["controllers"]["policy"].keys()
        entry["metrics"] = {
            k: summarize([r["controllers"]["policy"].get(k, {}).get("mean") for r in runs])
            for k in metrics
        }
        rel: dict[str, Any] = {}
        for base, row in runs[0].get("relative_change", {}).get("policy", {}).items():
            rel[base] = {
                k: summarize([r["relative_change"]["policy"].get(base, {}).get(k) for r in runs])
                for k in row
            }
        entry["relative_change"] = rel
        entry["baselines"] = {n: m for n, m in runs[0]["controllers"].items() if n != "policy"}
    return {"configurations": configs, "trials": trials, "missing": missing, "pick_rule": PICK_RULE}


def _trial_params(t: SweepTrial) -> dict[str, Any]:
    return {
        "trial_id": t.trial_id,
        "label": t.label,
        "seed": t.seed,
        "point": t.point,
        "train_config": config_to_dict(t.config),
        "train_config_hash": config_hash(t.config),
        "cpus": t.config.workers,
    }


def _eval_params(spec: SweepSpec) -> dict[str, Any]:
    e = spec.evaluation
    return {
        "episodes": e.episodes,
        "seconds": e.seconds,
        "seed": e.seed,
        "terrain": e.terrain,
        "baselines": list(e.baselines),
    }


def _trial_resources(params: dict[str, Any]) -> Any:
    """What a trial asks Ray for: one CPU per env worker of its training config."""
    from ray import tune

    return tune.PlacementGroupFactory([{"CPU": float(params["trial"]["cpus"])}])


def _trial_dirname(trial: Any) -> str:
    """Tune's folder of a trial: its sweep id (not Tune's long parameter string)."""
    return str(trial.config["trial"]["trial_id"])


def _trained(folder: Path, trial: dict[str, Any]) -> bool:
    """Whether ``folder`` holds the finished policy of this trial (same config, full budget)."""
    meta = folder / "policy.json"
    if not (meta.is_file() and (folder / "policy.zip").is_file()):
        return False
    try:
        doc = json.loads(meta.read_text())
        cfg = config_from_dict(doc["train_config"])
    except (OSError, ValueError, KeyError, ToolkitInputError):
        return False
    want = config_from_dict(trial["train_config"])
    return config_hash(cfg) == config_hash(want) and int(doc.get("steps", 0)) >= want.steps


def _evaluate(
    cfg: AgentConfig,
    policy: Path,
    evaluation: dict[str, Any],
    *,
    workers: int = 1,
    cache: Path | None = None,
) -> dict[str, Any]:
    """The policy (named ``policy``) beside the baselines, on the evaluation's seeds, in
    ``workers`` episode processes (the trial's CPUs: one process left the other idle); the
    baselines' episodes read from (or stored in) ``cache``."""
    from toolkit.rl.env_factory import env_config
    from toolkit.rl.evaluate import (
        evaluate,
        fixed_controller,
        load_policy,
        parse_terrains,
        tuned_controller,
    )

    env = env_config(cfg.env)
    ff = getattr(env, "feedforward", None)
    controllers = []
    for b in evaluation["baselines"]:
        name, eq, path = b.partition("=")
        if eq:
            controllers.append(tuned_controller(name.strip(), path.strip(), feedforward=ff))
        else:
            controllers.append(fixed_controller(b))
    controllers.append(load_policy(f"policy={policy}", feedforward=ff))
    summary, _ = evaluate(
        controllers,
        episodes=int(evaluation["episodes"]),
        seed=int(evaluation["seed"]),
        levels=parse_terrains(evaluation["terrain"]),
        feedforward=ff,
        seconds=float(evaluation["seconds"]),
        workers=workers,
        episode_cache=cache,
    )
    return summary


def _flat_metrics(result: dict[str, Any]) -> dict[str, float]:
    """What a trial reports to Tune: the policy's metric means and its changes (percent)."""
    summary = result["summary"]
    out = {
        k: v["mean"]
        for k, v in summary["controllers"]["policy"].items()
        if v.get("mean") is not None
    }
    for base, row in summary.get("relative_change", {}).get("policy", {}).items():
        out.update({f"{base}_{k}": v for k, v in row.items() if v is not None})
    out["train_steps"] = result.get("train_steps") or 0
    return {k: float(v) for k, v in out.items()}
