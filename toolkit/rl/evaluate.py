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
- policies: SB3 zips with their ``.json`` metadata sidecar; deterministic actions, gains
  projected, fallback as trained. The metadata's training setting (feedforward or not) must
  match the evaluation's, or evaluation is refused.

**Seed split.** Training draws terrain seeds below 10000
(:data:`~toolkit.rl.config.TRAIN_SEED_LIMIT`); evaluation uses seeds ``seed .. seed +
episodes - 1`` with ``seed >= 10000``, the same for every controller and terrain level.

**Statistics.** Each metric is the mean over episodes (all terrains together) with a 95%
Student-t interval. Policies trained with several seeds are evaluated seed by seed (each
``name/seedN``) and aggregated over the seeds' means (t-interval over seeds). Relative changes
are ``100 (mean - baseline mean) / |baseline mean|``, against every fixed baseline evaluated
(``vs_hand``, ``vs_nominal``, ``vs_NAME`` of each tuned baseline).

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
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.errors import ToolkitInputError
from toolkit.rl.config import TRAIN_SEED_LIMIT
from toolkit.sim.runner import SIMULATE_KEYS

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
    "run_episode",
    "summarize",
    "tuned_controller",
]

#: Metric keys: those of ``sacpid simulate`` plus ``falls``, ``fallbacks``, ``gain_violations``.
METRICS = (*SIMULATE_KEYS, "falls", "fallbacks", "gain_violations", "torque_var")

#: Fixed-gain baselines: ``name -> initial_gains`` of the env.
BASELINES = ("hand", "nominal")

#: The paper's claims against a fixed-gain PID, relative change in percent (ranges as tuples).
PAPER_CLAIMS = {
    "avg_mech_power_w": (-25.0, -20.0),
    "tracking_rmse_rad": (-12.0, -12.0),
    "cot": (-18.0, -18.0),
}


@dataclass(frozen=True)
class Controller:
    """One controller to evaluate.

    Attributes
    ----------
    name : str
        ``hand``, ``nominal`` or a policy name (``sac``); several policies may share a name
        (training seeds), told apart by ``label``.
    label : str
        Unique label (``sac/seed0``).
    initial_gains : str or tuple
        Env ``initial_gains`` (``"nominal"`` for policies: they start there; one triple per
        action group for a tuned baseline).
    policy_path : Path or None
        The SB3 zip of a policy.
    meta : dict
        A policy's metadata sidecar (empty for ``hand`` and ``nominal``); for a tuned baseline
        ``{"tuned": path, "env_config": the tuned env config}``.
    """

    name: str
    label: str
    initial_gains: str | tuple = "nominal"
    policy_path: Path | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def is_policy(self) -> bool:
        """Whether actions come from a trained policy."""
        return self.policy_path is not None

    @property
    def is_tuned(self) -> bool:
        """Whether this is a tuned fixed-gain baseline (``sacpid tune``)."""
        return "tuned" in self.meta


def fixed_controller(name: str) -> Controller:
    """A fixed-gain baseline: ``"hand"`` or ``"nominal"``.

    Examples
    --------
    >>> fixed_controller("hand").initial_gains
    'hand'
    """
    if name not in BASELINES:
        raise ToolkitInputError(f"unknown baseline {name!r}; known: {', '.join(BASELINES)}")
    return Controller(name, name, initial_gains=name)


def tuned_controller(name: str, path: str | Path, *, feedforward: str | None) -> Controller:
    """A tuned fixed-gain baseline from a ``sacpid tune`` file, setting checked.

    Raises
    ------
    ToolkitInputError
        On a bad name (empty, ``hand``/``nominal``), a missing or malformed file, or a file
        tuned with another feedforward setting than the evaluation's.
    """
    from toolkit.rl.tune import load_tuned_gains

    if not name or name in BASELINES or "/" in name:
        raise ToolkitInputError(
            f"tuned baseline name {name!r} must be non-empty, without '/', and not "
            f"{' or '.join(BASELINES)} (use NAME=FILE, e.g. tuned=FILE)"
        )
    tuned = load_tuned_gains(path)
    if tuned.feedforward != feedforward:
        want = "with feedforward" if feedforward else "without feedforward (--feedforward absent)"
        have = f"feedforward={tuned.feedforward!r}" if tuned.feedforward else "without feedforward"
        raise ToolkitInputError(
            f"tuned gains {path} were tuned {have}; refusing to evaluate them {want}: "
            f"{'drop' if tuned.feedforward is None else 'add'} --feedforward"
        )
    gains = tuple(tuple(float(g) for g in row) for row in tuned.gains)
    meta = {"tuned": str(path), "env_config": dict(tuned.env_config), "labels": tuned.labels}
    controller = Controller(name, name, initial_gains=gains, meta=meta)
    _check_tuned_inside(controller, path)
    return controller


def _check_tuned_inside(controller: Controller, path: str | Path) -> None:
    """Refuse tuned gains that do not fit their grouping or lie outside their gain set (a
    re-certified set, say): projecting them would silently evaluate other gains."""
    from toolkit.envs.actions import GainActionMap, GainGrouping, resolve_gain_set
    from toolkit.robots import load_robot

    cfg = _policy_env_config(controller)
    robot = load_robot(cfg.robot)
    gain_set = resolve_gain_set(cfg.gain_set, robot)
    amap = GainActionMap(gain_set, GainGrouping.build(robot, gain_set, cfg.grouping))
    gains = np.asarray(controller.initial_gains, dtype=float)
    if gains.shape != amap.shape or not amap.contains(gains):
        raise ToolkitInputError(
            f"tuned gains {path} ({gains.shape[0]} groups) do not lie inside the gain set "
            f"{cfg.gain_set or 'provisional'} with grouping {cfg.grouping!r} "
            f"({amap.shape[0]} groups); tune again against the current gain set"
        )


def load_policy(spec: str, *, feedforward: str | None) -> Controller:
    """A policy from ``[NAME=]PATH`` (zip with a ``.json`` sidecar), setting checked.

    Raises
    ------
    ToolkitInputError
        When the zip or its metadata is missing, or the policy was trained in another setting
        (feedforward) than the one asked.
    """
    import json

    name, _, path = spec.rpartition("=")
    p = Path(path)
    if not p.is_file():
        raise ToolkitInputError(f"policy not found: {p}")
    meta_path = p.with_suffix(".json")
    if not meta_path.is_file():
        raise ToolkitInputError(f"policy {p} has no metadata file {meta_path}")
    meta = json.loads(meta_path.read_text())
    trained_ff = (meta.get("setting") or {}).get("feedforward", "missing")
    if trained_ff != feedforward:
        want = "with feedforward" if feedforward else "without feedforward (--feedforward absent)"
        have = f"feedforward={trained_ff!r}" if trained_ff else "without feedforward"
        raise ToolkitInputError(
            f"policy {p} was trained {have}; refusing to evaluate it {want}: "
            f"{'drop' if trained_ff is None else 'add'} --feedforward"
        )
    name = name or meta.get("algo", p.stem)
    label = f"{name}/seed{meta.get('seed', '?')}"
    return Controller(name, label, "nominal", p, meta)


def parse_terrains(text: str) -> list[int]:
    """``"flat,rough:1,rough:2"`` -> terrain levels ``[0, 1, 2]``.

    Examples
    --------
    >>> parse_terrains("flat,rough:1,rough:3")
    [0, 1, 3]
    >>> parse_terrains("bumpy")
    Traceback (most recent call last):
    ...
    toolkit.errors.ToolkitInputError: bad terrain 'bumpy': use flat or rough:LEVEL
    """
    levels = []
    for item in (t.strip() for t in text.split(",")):
        if item == "flat":
            levels.append(0)
            continue
        kind, _, lvl = item.partition(":")
        if kind != "rough" or not lvl.isdigit() or int(lvl) < 1:
            raise ToolkitInputError(f"bad terrain {item!r}: use flat or rough:LEVEL")
        levels.append(int(lvl))
    return levels


@dataclass
class EpisodeResult:
    """Metrics of one episode, and its per-decision trace when asked for."""

    label: str
    terrain_level: int
    seed: int
    metrics: dict[str, float]
    trace: dict[str, np.ndarray] | None = None


def _env_for(controller: Controller, base: Any, level: int) -> Any:
    if controller.is_policy:
        cfg = _policy_env_config(controller)
        return dataclasses.replace(cfg, terrain_level=level)
    if controller.is_tuned:
        tuned = _policy_env_config(controller)
        return dataclasses.replace(
            base,
            gain_set=tuned.gain_set,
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


def _policy_env_config(controller: Controller) -> Any:
    from toolkit.envs import EnvConfig

    d = dict(controller.meta["env_config"])
    if isinstance(d.get("initial_gains"), list):
        d["initial_gains"] = tuple(d["initial_gains"])
    known = {f.name for f in dataclasses.fields(EnvConfig)}
    return EnvConfig(**{k: v for k, v in d.items() if k in known})


_MODEL_CACHE: dict[str, Any] = {}


def _model(controller: Controller) -> Any:
    key = str(controller.policy_path)
    if key not in _MODEL_CACHE:
        from stable_baselines3 import DDPG, SAC, TD3

        cls = {"sac": SAC, "ddpg": DDPG, "td3": TD3}[controller.meta.get("algo", "sac")]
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
        Record per-decision power, gains, gait phase and torque variance.
    """
    import gymnasium as gym

    import toolkit.envs  # noqa: F401

    cfg = _env_for(controller, base_config, terrain_level)
    steps = max(1, round(seconds * cfg.decision_hz))
    env = gym.make("toolkit/Solo12GainTuning-v0", config=cfg, max_episode_steps=steps)
    model = _model(controller) if controller.is_policy else None
    rec: dict[str, list] = {"t": [], "power_mech_w": [], "gains": [], "gait_phase": []}
    torque = _TorqueStats(env.unwrapped.robot.torque_limits())
    env.unwrapped.set_torque_hook(torque)
    try:
        obs, info = env.reset(seed=int(seed))
        zero = np.zeros(env.action_space.shape, dtype=np.float32)
        k = 0
        while True:
            action = zero if model is None else model.predict(obs, deterministic=True)[0]
            obs, _, terminated, truncated, info = env.step(action)
            k += 1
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
    out["fell"] = float(bool(m.get("fell", False)))
    out["falls"] = out["fell"]
    out["fallbacks"] = float(m.get("fallbacks", 0))
    out["gain_violations"] = float(m.get("gain_violations", 0))
    if torque.n:
        out["torque_var"] = torque.variance()
    arrays = {k: np.asarray(v) for k, v in rec.items()} if trace else None
    return EpisodeResult(controller.label, terrain_level, int(seed), out, arrays)


def summarize(values: Sequence[float], confidence: float = 0.95) -> dict[str, Any]:
    """Mean and Student-t confidence interval of the finite values (``n`` counts them).

    With one value the interval is the point; with none, all are NaN.
    """
    from scipy import stats

    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], float)
    n = int(x.size)
    if n == 0:
        return {"mean": math.nan, "ci_low": math.nan, "ci_high": math.nan, "n": 0}
    mean = float(x.mean())
    if n == 1 or float(x.std()) == 0.0:
        return {"mean": mean, "ci_low": mean, "ci_high": mean, "n": n}
    half = float(stats.t.ppf(0.5 + confidence / 2, n - 1) * x.std(ddof=1) / math.sqrt(n))
    return {"mean": mean, "ci_low": mean - half, "ci_high": mean + half, "n": n}


def _by_metric(episodes: Sequence[EpisodeResult]) -> dict[str, dict[str, Any]]:
    keys = [k for k in METRICS if any(k in e.metrics for e in episodes)]
    return {k: summarize([e.metrics.get(k, math.nan) for e in episodes]) for k in keys}


def aggregate(
    controllers: Sequence[Controller], episodes: Sequence[EpisodeResult]
) -> dict[str, Any]:
    """Summaries per controller name, per seed label and per terrain level.

    Returns
    -------
    dict
        ``{"controllers": {name: {metric: {mean, ci_low, ci_high, n}}}, "per_seed": {label:
        ...}, "per_terrain": {name: {level: ...}}, "totals": {name: {episodes, falls,
        fallbacks, gain_violations}}}``. A name with several seed labels is aggregated over
        the seeds' means.
    """
    names = list(dict.fromkeys(c.name for c in controllers))
    per_seed = {
        c.label: _by_metric([e for e in episodes if e.label == c.label]) for c in controllers
    }
    out: dict[str, Any] = {"controllers": {}, "per_seed": {}, "per_terrain": {}, "totals": {}}
    for name in names:
        labels = [c.label for c in controllers if c.name == name]
        eps = [e for e in episodes if e.label in labels]
        if len(labels) == 1:
            out["controllers"][name] = per_seed[labels[0]]
        else:
            keys = per_seed[labels[0]].keys()
            out["controllers"][name] = {
                k: {**summarize([per_seed[lb][k]["mean"] for lb in labels]), "over": "seeds"}
                for k in keys
            }
            for lb in labels:
                out["per_seed"][lb] = per_seed[lb]
        levels = sorted({e.terrain_level for e in eps})
        out["per_terrain"][name] = {
            str(lv): _by_metric([e for e in eps if e.terrain_level == lv]) for lv in levels
        }
        out["totals"][name] = {
            "episodes": len(eps),
            "seeds": len(labels),
            "falls": int(sum(e.metrics.get("falls", 0) for e in eps)),
            "fallbacks": int(sum(e.metrics.get("fallbacks", 0) for e in eps)),
            "gain_violations": int(sum(e.metrics.get("gain_violations", 0) for e in eps)),
        }
    return out


def relative_change(summary: dict[str, Any], baselines: Sequence[str]) -> dict[str, Any]:
    """``{controller: {"vs_<baseline>": {metric: percent}}}`` of the means.

    Examples
    --------
    >>> s = {"controllers": {"hand": {"p": {"mean": 2.0}}, "sac": {"p": {"mean": 1.5}}}}
    >>> relative_change(s, ["hand"])["sac"]["vs_hand"]["p"]
    -25.0
    """
    ctrl = summary["controllers"]
    out: dict[str, Any] = {}
    for name, metrics in ctrl.items():
        for base in baselines:
            if base == name or base not in ctrl:
                continue
            row = {}
            for k, v in metrics.items():
                b = ctrl[base].get(k, {}).get("mean", math.nan)
                a = v["mean"]
                ok = math.isfinite(a) and math.isfinite(b) and abs(b) > 1e-12
                row[k] = 100.0 * (a - b) / abs(b) if ok else None
            out.setdefault(name, {})[f"vs_{base}"] = row
    return out


def check_eval_seed(seed: int) -> None:
    """Refuse evaluation seeds that training may have used (below 10000)."""
    if seed < TRAIN_SEED_LIMIT:
        raise ToolkitInputError(
            f"--seed {seed} overlaps the training terrain seeds (< {TRAIN_SEED_LIMIT}); "
            f"held-out evaluation seeds start at {TRAIN_SEED_LIMIT}"
        )


def base_env_config(controllers: Sequence[Controller], feedforward: str | None) -> Any:
    """The baselines' env config: the first policy's (same gait, reward and episode), else the
    default; with the evaluation's feedforward and the default gain-set file."""
    from toolkit.envs import EnvConfig

    pol = next((c for c in controllers if c.is_policy), None)
    cfg = _policy_env_config(pol) if pol is not None else EnvConfig()
    # The baselines' gain set is the current default: the certified file when it exists (its
    # nominal gains are then the certified ones), whatever set a policy trained with.
    # Delta actions of zero keep the initial (hand or nominal) gains fixed, whatever action mode
    # the policy used (absolute zeros would mean the box centre).
    return dataclasses.replace(
        cfg, feedforward=feedforward, gain_set=EnvConfig().gain_set, action_mode="delta"
    )


def _run_task(task: tuple[Controller, Any, int, int, float, bool]) -> EpisodeResult:
    controller, base, level, seed, seconds, trace = task
    return run_episode(controller, base, level, seed, seconds, trace=trace)


def evaluate(
    controllers: Sequence[Controller],
    *,
    episodes: int,
    seed: int,
    levels: Sequence[int],
    feedforward: str | None,
    seconds: float,
    workers: int = 1,
) -> tuple[dict[str, Any], list[EpisodeResult]]:
    """Run every controller on every level and held-out seed; summarise.

    The first seed of each level is traced (power, gains, gait phase) for the plots.

    Returns
    -------
    (summary, episodes)
        ``summary`` is :func:`aggregate`'s dict plus ``relative_change``; ``episodes`` the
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
    tasks = [
        (c, base, lv, seed + i, float(seconds), i == 0)
        for c in controllers
        for lv in levels
        for i in range(episodes)
    ]
    if workers > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        ctx = mp.get_context("forkserver")
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            results = list(pool.map(_run_task, tasks, chunksize=max(1, episodes // 2)))
    else:
        results = [_run_task(t) for t in tasks]
    summary = aggregate(controllers, results)
    present = [b for b in BASELINES if b in summary["controllers"]]
    present += list(dict.fromkeys(c.name for c in controllers if c.is_tuned))
    summary["relative_change"] = relative_change(summary, present)
    return summary, results
