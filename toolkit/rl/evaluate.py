"""Evaluation: fixed-gain baselines and trained policies on the same held-out terrains.

Every controller runs through the very same env and metrics (``info["episode_metrics"]`` of
``toolkit/Solo12GainTuning-v0``):

- ``hand``: the hand-tuned fixed PID (Kp 3, Ki 0, Kd 0.3, as on the real Solo12), delta
  actions of zero, gains not projected (they may lie outside the certified set, and the
  ``gain_violations`` count then says so), stability fallback off (a fixed PID);
- ``nominal``: the certified margin-optimal fixed PID, likewise;
- tuned baselines (``NAME=FILE`` of ``sacpid tune``, :func:`tuned_controller`): the best fixed
  gains found inside the agent's gain set on its reward, one triple per action group (a fixed
  stance/swing schedule with ``stance_swing``), run in the tuned file's gain set and grouping
  under the evaluation's setting (gait, reward, feedforward, terrains), delta actions of zero,
  gains projected (they are inside the set: a no-op), fallback off. A file tuned with another
  feedforward setting than the evaluation's is refused, like policies;
- policies: SB3/SBX zips with their ``.json`` metadata sidecar, or ONNX actor bundles (the
  shipped ``data/policies/NAME/``, run with onnxruntime); deterministic actions, gains
  projected, fallback as trained. The metadata's training setting (feedforward or not) must
  match the evaluation's, or evaluation is refused.

Loading and checking controllers lives in :mod:`toolkit.rl.controllers`; a policy or tuned
baseline from another task (robot, gait, start, termination, pushes:
:data:`~toolkit.rl.controllers.SCENARIO_FIELDS`) than the evaluation's is refused.

**Scenarios.** ``evaluate(..., scenario=S)`` (``sacpid evaluate --payload/--speed/--pushes/
--friction/--kt-scale``) runs every episode in the :class:`~toolkit.envs.scenario.Scenario`
``S`` over each controller's own env config (its terrain: each level); the controllers are
checked against the task without it. Each :class:`EpisodeResult` records the scenario it ran
(``info["scenario"]`` at reset) and the summary's ``scenario`` the condition of the run;
:mod:`toolkit.rl.suite` runs a list of them.

**Seed split.** Training draws terrain seeds below 10000
(:data:`~toolkit.rl.config.TRAIN_SEED_LIMIT`); evaluation uses seeds ``seed .. seed +
episodes - 1`` with ``seed >= 10000``, the same for every controller and terrain level.

**Statistics** (:mod:`toolkit.rl.eval_stats`). Each metric is the mean over episodes (all
terrains together) with a 95% Student-t interval. Policies trained with several seeds are
evaluated seed by seed (each ``name/seedN``) and aggregated over the seeds' means (t-interval
over seeds). Relative changes are ``100 (mean - baseline mean) / |baseline mean|``, against
every fixed baseline evaluated (``vs_hand``, ``vs_nominal``, ``vs_NAME`` of each tuned baseline).

Examples
--------
>>> summarize([1.0, 2.0, 3.0])["mean"]
2.0
>>> round(summarize([1.0, 2.0, 3.0])["ci_high"], 3)
4.484
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.envs.config import ENV_ID
from toolkit.errors import ToolkitInputError
from toolkit.rl.algorithms import algorithm_class, policy_backend
from toolkit.rl.config import TRAIN_SEED_LIMIT
from toolkit.rl.controllers import (
    BASELINES,
    Controller,
    check_same_scenario,
    controller_env_config,
    fixed_controller,
    load_policy,
    tuned_controller,
)
from toolkit.rl.eval_stats import (
    METRICS,
    aggregate,
    relative_change,
    relative_change_over_seeds,
    summarize,
)
from toolkit.sim.energy import speed_tracking

__all__ = [
    "BASELINES",
    "METRICS",
    "PAPER_CLAIMS",
    "Controller",
    "EpisodeResult",
    "aggregate",
    "base_env_config",
    "check_eval_seed",
    "evaluate",
    "fixed_controller",
    "load_policy",
    "parse_terrains",
    "relative_change",
    "relative_change_over_seeds",
    "run_episode",
    "summarize",
    "tuned_controller",
]

#: The paper's claims against a fixed-gain PID, relative change in percent (ranges as tuples).
#: The paper's cost of transport is mechanical: its claim is on ``cot_mech``.
PAPER_CLAIMS = {
    "avg_mech_power_w": (-25.0, -20.0),
    "tracking_rmse_rad": (-12.0, -12.0),
    "cot_mech": (-18.0, -18.0),
}


def parse_terrains(text: str) -> list[int]:
    """``"flat,rough:1,rough:2"`` -> terrain levels ``[0, 1, 2]``.

    Each item is read by :func:`toolkit.sim.terrain.parse_terrain`, the rule ``simulate``
    uses (``rough:0`` is flat).

    Examples
    --------
    >>> parse_terrains("flat,rough:1,rough:3")
    [0, 1, 3]
    >>> parse_terrains("rough:0")
    [0]
    >>> parse_terrains("bumpy")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    toolkit.errors.ToolkitInputError: unknown terrain 'bumpy'; use 'flat' or 'rough:LEVEL' ...
    """
    from toolkit.sim.terrain import parse_terrain

    return [parse_terrain(item).level for item in text.split(",")]


@dataclass
class EpisodeResult:
    """Metrics of one episode, and its per-decision trace when asked for."""

    label: str
    terrain_level: int
    seed: int
    metrics: dict[str, float]
    trace: dict[str, np.ndarray] | None = None
    #: The episode's :class:`~toolkit.envs.scenario.Scenario` (its dict, from the reset info).
    scenario: dict[str, Any] | None = None
    #: Decisions whose applied gains left the certified boxes, where the gain set's switching
    #: certificate covers the env (``None`` where there is none to violate).
    certificate_violations: int | None = None


def _env_for(controller: Controller, base: Any, level: int) -> Any:
    if controller.is_policy:
        cfg = controller_env_config(controller)
        return dataclasses.replace(cfg, terrain_level=level)
    if controller.is_tuned:
        tuned = controller_env_config(controller)
        return dataclasses.replace(
            base,
            gain_set=tuned.gain_set,
            legacy_gain_set=tuned.legacy_gain_set,
            grouping=tuned.grouping,
            initial_gains=controller.initial_gains,
            project_gains=True,
            fallback=False,
            terrain_level=level,
        )
    return dataclasses.replace(
        base,
        initial_gains=controller.initial_gains,
        project_gains=False,
        fallback=False,
        terrain_level=level,
    )


_MODEL_CACHE: dict[str, Any] = {}


def _model(controller: Controller) -> Any:
    """What gives a policy's actions (``predict(obs, deterministic=True)``): the zip's model,
    or a bundle's ONNX actor (onnxruntime), loaded once per process."""
    key = str(controller.policy_path)
    if key not in _MODEL_CACHE:
        onnx = controller.onnx_path
        if onnx is not None:
            from toolkit.deploy.policy import OnnxPolicy

            _MODEL_CACHE[key] = OnnxPolicy(onnx)
        else:
            meta = controller.meta
            cls = algorithm_class(meta.get("algo", "sac"), policy_backend(meta))
            _MODEL_CACHE[key] = cls.load(key, device="cpu")
    return _MODEL_CACHE[key]


class _TorqueStats:
    """A pass-through torque hook that accumulates the applied (clipped) torques' variance
    per joint over the episode (the mean over joints is reported)."""

    def __init__(self, limits: np.ndarray) -> None:
        self.limits = np.asarray(limits, float)
        self.n = 0
        self.s1 = np.zeros_like(self.limits)
        self.s2 = np.zeros_like(self.limits)

    def __call__(self, t: float, tau: np.ndarray) -> np.ndarray:
        c = np.clip(tau, -self.limits, self.limits)
        if np.all(np.isfinite(c)):
            self.n += 1
            self.s1 += c
            self.s2 += c * c
        return tau

    def variance(self) -> float:
        mean = self.s1 / self.n
        return float(np.mean(np.maximum(self.s2 / self.n - mean * mean, 0.0)))


def run_episode(
    controller: Controller,
    base_config: Any,
    terrain_level: int,
    seed: int,
    seconds: float,
    *,
    trace: bool = False,
    scenario: Any = None,
) -> EpisodeResult:
    """Run one episode of a controller and return its metrics (and trace).

    Parameters
    ----------
    controller : Controller
    base_config : EnvConfig
        The env config of the baselines (policies use their own, from their metadata).
    terrain_level : int
    seed : int
        Terrain / reset seed (held out: >= 10000 for reported results).
    seconds : float
        Episode length in gait seconds.
    trace : bool
        Record per-decision power, gains and gait phase, and the gain groups' labels
        (``group_labels``, e.g. ``stance_HAA``).
    scenario : Scenario or None
        The condition to run in (:mod:`toolkit.envs.scenario`; its terrain is
        ``terrain_level``), over the controller's own env config; ``None``: the config's.
    """
    import gymnasium as gym

    import toolkit.envs  # noqa: F401

    cfg = _env_for(controller, base_config, terrain_level)
    if scenario is not None:
        cfg = cfg.replace(**scenario.replace(terrain_level=terrain_level).env_overrides())
    steps = max(1, round(seconds * cfg.decision_hz))
    env: Any = gym.make(ENV_ID, config=cfg, max_episode_steps=steps)  # unwrapped: GainTuningEnv
    model = _model(controller) if controller.is_policy else None
    rec: dict[str, list] = {"t": [], "power_mech_w": [], "gains": [], "gait_phase": []}
    torque = _TorqueStats(env.unwrapped.robot.torque_limits())
    env.unwrapped.set_torque_hook(torque)
    try:
        obs, info = env.reset(seed=int(seed))
        drawn = dict(info["scenario"])
        zero = np.zeros(env.action_space.shape, dtype=np.float32)
        certified = bool(env.unwrapped.certificate.active)
        k = outside = 0
        while True:
            action = zero if model is None else model.predict(obs, deterministic=True)[0]
            obs, _, terminated, truncated, info = env.step(action)
            k += 1
            outside += not info["in_certificate"]
            if trace:
                rec["t"].append(k / cfg.decision_hz)
                rec["power_mech_w"].append(float(info["power_mech_w"]))
                rec["gains"].append(np.asarray(info["gains"], float))
                rec["gait_phase"].append(float(info["gait_phase"]))
            if terminated or truncated:
                break
    finally:
        env.close()
    m = dict(info["episode_metrics"])
    out = {k: float(m[k]) for k in METRICS if k in m and k not in ("falls", "torque_var")}
    # The commanded speed is the env's: the share of the commanded distance covered.
    _, ratio, short = speed_tracking(
        float(m.get("distance_m", math.nan)), env.unwrapped.stats.time, float(cfg.trot_speed)
    )
    out["speed_ratio"] = ratio
    out["short_distance"] = float(short)
    out["fell"] = float(bool(m.get("fell", False)))
    out["falls"] = out["fell"]
    out["fallbacks"] = float(m.get("fallbacks", 0))
    out["gain_violations"] = float(m.get("gain_violations", 0))
    if torque.n:
        out["torque_var"] = torque.variance()
    arrays = {k: np.asarray(v) for k, v in rec.items()} if trace else None
    if arrays is not None:
        arrays["group_labels"] = np.asarray(env.unwrapped.grouping.labels)
    violations = int(outside) if certified else None
    return EpisodeResult(controller.label, terrain_level, int(seed), out, arrays, drawn, violations)


def check_eval_seed(seed: int) -> None:
    """Refuse evaluation seeds that training may have used (below 10000)."""
    if seed < TRAIN_SEED_LIMIT:
        raise ToolkitInputError(
            f"--seed {seed} overlaps the training terrain seeds (< {TRAIN_SEED_LIMIT}); "
            f"held-out evaluation seeds start at {TRAIN_SEED_LIMIT}"
        )


def base_env_config(controllers: Sequence[Controller], feedforward: str | None) -> Any:
    """The baselines' env config: the first policy's (same gait, reward and episode), else the
    first tuned baseline's, else the default; with the evaluation's feedforward and the
    default gain-set file (for another robot than the default's, the policy's own set)."""
    from toolkit.envs import EnvConfig

    pol = next((c for c in controllers if c.is_policy), None)
    pol = pol or next((c for c in controllers if c.is_tuned), None)
    cfg = controller_env_config(pol) if pol is not None else EnvConfig()
    # The baselines' gain set is the current default: the certified file when it exists (its
    # nominal gains are then the certified ones), whatever set a policy trained with. The
    # default set is Solo12's: another robot (Go1) keeps the set its policy or tuned baseline
    # was made in, whose nominal gains are then the baselines' "nominal".
    default = EnvConfig()
    gain_set = default.gain_set if cfg.robot == default.robot else cfg.gain_set
    # Delta actions of zero keep the initial (hand or nominal) gains fixed, whatever action mode
    # the policy used (absolute zeros would mean the box centre).
    return dataclasses.replace(cfg, feedforward=feedforward, gain_set=gain_set, action_mode="delta")


def _run_task(task: tuple[Controller, Any, int, int, float, bool, Any]) -> EpisodeResult:
    controller, base, level, seed, seconds, trace, scenario = task
    return run_episode(controller, base, level, seed, seconds, trace=trace, scenario=scenario)


def evaluate(
    controllers: Sequence[Controller],
    *,
    episodes: int,
    seed: int,
    levels: Sequence[int],
    feedforward: str | None,
    seconds: float,
    workers: int = 1,
    scenario: Any = None,
    episode_cache: str | os.PathLike[str] | None = None,
) -> tuple[dict[str, Any], list[EpisodeResult]]:
    """Run every controller on every level and held-out seed; summarise.

    ``scenario`` (a :class:`~toolkit.envs.scenario.Scenario`, its terrain replaced by each
    level) sets the condition of every episode over each controller's own env config; the
    controllers are checked against the evaluation's task without it (a policy trained at
    0.25 m/s may be evaluated at 0.35). The summary's ``scenario`` is the condition run (the
    first episode's; ``terrain_level`` lists the levels).

    The first seed of each level is traced (power, gains, gait phase) for the plots.

    ``episode_cache`` (a folder; :mod:`toolkit.rl.episode_cache`) keeps the episodes of the
    fixed-gain controllers: one already stored for the same task, code and libraries is read
    instead of run (a sweep's trials share their baselines' episodes).

    Returns
    -------
    (summary, episodes)
        ``summary`` is :func:`aggregate`'s dict plus ``relative_change`` and
        ``relative_change_over_seeds``; ``episodes`` the
        :class:`EpisodeResult` of every run, in task order.
    """
    if episodes < 1:
        raise ToolkitInputError(f"--episodes must be >= 1, got {episodes}")
    if not (math.isfinite(seconds) and seconds > 0):
        raise ToolkitInputError(f"--seconds must be > 0, got {seconds}")
    check_eval_seed(seed)
    labels = [c.label for c in controllers]
    if len(set(labels)) != len(labels):
        raise ToolkitInputError(f"two controllers share a label: {labels}")
    base = base_env_config(controllers, feedforward)
    check_same_scenario(controllers, base)
    tasks = [
        (c, base, lv, seed + i, float(seconds), i == 0, scenario)
        for c in controllers
        for lv in levels
        for i in range(episodes)
    ]
    results = _run_tasks(tasks, workers, episodes, episode_cache)
    summary = aggregate(controllers, results)
    present = [b for b in BASELINES if b in summary["controllers"]]
    present += list(dict.fromkeys(c.name for c in controllers if c.is_tuned))
    summary["relative_change"] = relative_change(summary, present)
    summary["relative_change_over_seeds"] = relative_change_over_seeds(summary, present)
    if results and results[0].scenario is not None:
        summary["scenario"] = {**results[0].scenario, "terrain_level": list(levels)}
    return summary, results


def _run_tasks(
    tasks: list[tuple[Any, ...]],
    workers: int,
    episodes: int,
    cache: str | os.PathLike[str] | None,
) -> list[EpisodeResult]:
    """Each task's episode, in task order: read from ``cache`` where stored, else run (in
    ``workers`` processes) and stored there when it may be (:func:`episode_key`)."""
    from toolkit.rl.episode_cache import episode_key, load_episode, store_episode

    folder = Path(cache) if cache is not None else None
    keys = [episode_key(t) if folder is not None else None for t in tasks]
    done: dict[int, EpisodeResult] = {}
    for i, key in enumerate(keys):
        if folder is not None and key is not None and (hit := load_episode(folder, key)):
            done[i] = hit
    todo = [i for i in range(len(tasks)) if i not in done]
    if workers > 1 and len(todo) > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        ctx = mp.get_context("forkserver")
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            chunk = max(1, episodes // 2)
            ran = list(pool.map(_run_task, [tasks[i] for i in todo], chunksize=chunk))
    else:
        ran = [_run_task(tasks[i]) for i in todo]
    for i, result in zip(todo, ran, strict=True):
        done[i] = result
        key = keys[i]
        if folder is not None and key is not None:
            store_episode(folder, key, result)
    return [done[i] for i in range(len(tasks))]
