"""The strongest fixed baseline: fixed gains tuned inside the agent's gain set, on its reward.

:func:`tune_fixed_gains` searches the per-action-group boxes of the env's
:class:`~toolkit.envs.actions.GainActionMap` (``amap.lower`` .. ``amap.upper``; phase boxes
when the gain set is scheduled) for the fixed gains of highest mean episode return of the
env's own reward, the objective the agent maximises. With the ``stance_swing`` grouping the
result is a fixed stance/swing gain schedule.

**Search.** ``candidates`` points: first the nominal (certified margin-optimal) gains, then
the points an engineer would try first (:func:`structured_candidates`: the nominal without its
integral action, the box's lowest corner, each block's lowest corner with the other blocks at
nominal, the box centre), then points uniform in the box; then ``refine`` Gaussian
perturbations (sigma 10% of the box width, clipped into the box) around the best so far. The
best score is therefore never below the nominal's. ``extra_candidates`` (named gains, e.g. the
tuned fixed schedule the evaluation suite's oracle must beat) run right after the nominal, on
top of the ``candidates`` budget, so the best score is never below theirs either (on these
episodes); the provenance lists them (``extra_candidates``: index, source, score, whether
they had to be clipped into the box).

**Episodes.** Every candidate runs the same ``seeds`` episodes (common random numbers): the
env is the training env (the config's env id, ``[env.overrides]``), its gains held fixed
(``initial_gains`` = the candidate, delta actions of zero, gains inside the set so the
projection is a no-op, stability fallback off so the fixed controller is not altered), each
episode ``seconds`` long (time limit ``round(seconds * decision_hz)`` decisions; the default 5 s
is the shipped config's 250). Seeds are training seeds (below
:data:`~toolkit.rl.config.TRAIN_SEED_LIMIT`) drawn from ``seed``. **Terrain:** episode ``j``
runs on level ``j mod (max_level + 1)``, every level ``0 .. max_level`` of the curriculum in
turn (``max_level`` as training computes it: the curriculum's cap and the env's maximum, 0
when the curriculum is off), so ``seeds >= max_level + 1`` covers every level the agent trains
on.

Examples
--------
>>> t = TunedGains(np.ones((1, 3)), ("HFE",), -1.0, 2.0, 0.1, [], {}, {})
>>> t.gains.shape, t.score
((1, 3), -1.0)
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from toolkit._io import plain_json
from toolkit._provenance import code_commit, code_stamp
from toolkit.errors import ToolkitInputError
from toolkit.rl.config import TRAIN_SEED_LIMIT, SACConfig

__all__ = [
    "TUNED_FORMAT",
    "TunedGains",
    "load_tuned_gains",
    "save_tuned_gains",
    "structured_candidates",
    "training_levels",
    "tune_fixed_gains",
]

#: ``format`` tag of a tuned-gains JSON file.
TUNED_FORMAT = "sacpid-tuned-gains/1"

#: Refinement step: Gaussian sigma as a fraction of each gain's box width.
_REFINE_SIGMA = 0.1


@dataclass(frozen=True)
class TunedGains:
    """Fixed gains tuned on the agent's objective, and how they were found.

    Attributes
    ----------
    gains : ndarray, shape (n_groups, 3)
        Best ``(Kp, Ki, Kd)`` per action group.
    labels : tuple of str
        Action-group labels (``stance_HFE``...), rows of ``gains``.
    score : float
        Mean episode return of the best gains.
    power_w, tracking_rmse_rad : float
        Their mean mechanical power and joint tracking RMSE over the episodes.
    candidates : list of dict
        Every candidate in search order: ``gains``, ``score``, ``power_w``,
        ``tracking_rmse_rad`` (candidate 0 is the nominal).
    env_config : dict
        The env config the gains were tuned in (``dataclasses.asdict`` of the EnvConfig,
        with ``initial_gains`` set to the tuned gains).
    provenance : dict
        Command, seed, episode seeds and levels, seconds, version, commit, date.
    """

    gains: np.ndarray
    labels: tuple[str, ...]
    score: float
    power_w: float
    tracking_rmse_rad: float
    candidates: list[dict[str, Any]]
    env_config: dict[str, Any]
    provenance: dict[str, Any]

    @property
    def feedforward(self) -> str | None:
        """The feedforward setting the gains were tuned under."""
        return self.env_config.get("feedforward")


def tune_fixed_gains(
    config: SACConfig,
    *,
    candidates: int = 48,
    refine: int = 16,
    seeds: int = 3,
    seconds: float = 5.0,
    seed: int = 0,
    progress: Callable[[int, int, float], None] | None = None,
    command: str | None = None,
    levels: list[int] | None = None,
    extra_candidates: Mapping[str, Any] | None = None,
) -> TunedGains:
    """Random search for the best fixed gains in the agent's gain set (module docstring).

    Parameters
    ----------
    config : SACConfig
        Training config: its env section (id, overrides) and curriculum define the env.
    candidates : int
        Uniform candidates, the nominal gains included (>= 1).
    refine : int
        Gaussian refinements around the best so far (>= 0).
    seeds : int
        Episodes per candidate (the same for every candidate; >= 1).
    seconds : float
        Episode length in gait seconds.
    seed : int
        Seeds the search and the episodes' training terrain seeds.
    progress : callable, optional
        ``progress(done, total, best_score)`` after each candidate.
    command : str, optional
        Command line recorded in the provenance.
    levels : list of int, optional
        Terrain levels of the episodes in turn (default: the training levels); the evaluation
        suite's per-scenario oracle tunes on its scenario's level only.
    extra_candidates : mapping of str to array, optional
        ``source -> gains (n_groups, 3)``: candidates run after the nominal, in this order,
        each clipped into the box (module docstring); none by default.

    Raises
    ------
    ToolkitInputError
        On bad counts or lengths, an extra candidate of the wrong shape or not finite, or an
        env id other than the toolkit's Solo12 env.
    """
    from toolkit.rl.env_factory import SOLO12_ENV_ID, env_config

    _check_counts(candidates, refine, seeds, seconds, seed)
    if config.env.id != SOLO12_ENV_ID:
        raise ToolkitInputError(f"tuning needs the {SOLO12_ENV_ID} env, not {config.env.id}")
    code_commit()  # now: the code that runs, not the checkout when it ends
    base = env_config(config.env)
    levels_all = list(levels) if levels else training_levels(config, base)
    steps = max(1, round(seconds * base.decision_hz))
    rng = np.random.default_rng(seed)
    ep_seeds = [int(s) for s in rng.choice(TRAIN_SEED_LIMIT, size=seeds, replace=False)]
    ep_levels = [levels_all[j % len(levels_all)] for j in range(seeds)]
    probe = _make(config, base, "nominal", steps)
    amap = probe.unwrapped.action_map
    lower, upper, labels = amap.lower.copy(), amap.upper.copy(), amap.grouping.labels
    nominal = np.clip(amap.nominal, lower, upper)
    probe.close()

    extras = _extras(extra_candidates or {}, lower, upper)
    n_first = candidates + len(extras)  # the extras come on top of the budget
    total = n_first + refine
    rows: list[dict[str, Any]] = []
    best = 0
    first = structured_candidates(nominal, lower, upper, amap.grouping.blocks)
    first = [first[0], *(g for _, g, _ in extras), *first[1:]]  # right after the nominal
    for i in range(total):
        if i < min(n_first, len(first)):
            g = first[i]
        elif i < n_first:
            g = rng.uniform(lower, upper)
        else:
            sigma = _REFINE_SIGMA * (upper - lower)
            g = np.clip(
                rows[best]["gains"] + rng.normal(0.0, 1.0, lower.shape) * sigma, lower, upper
            )
        rows.append(_score(config, base, g, steps, ep_seeds, ep_levels))
        if 1 <= i <= len(extras):
            rows[-1]["source"] = extras[i - 1][0]
        if rows[-1]["score"] > rows[best]["score"]:
            best = i
        if progress is not None:
            progress(i + 1, total, rows[best]["score"])
    b = rows[best]
    env_cfg = base.replace(initial_gains=_as_tuple(b["gains"])).to_dict()
    provenance: dict[str, Any] = {
        "command": command,
        "seed": seed,
        "episode_seeds": ep_seeds,
        "episode_levels": ep_levels,
        "seconds": float(seconds),
        "candidates": candidates,
        "refine": refine,
        "best_index": best,
        **code_stamp(),
    }
    if extras:  # only then: the files of plain `sacpid tune` keep their keys
        provenance["extra_candidates"] = [
            {"index": k + 1, "source": src, "score": rows[k + 1]["score"], "clipped": clipped}
            for k, (src, _, clipped) in enumerate(extras)
        ]
    return TunedGains(
        gains=np.array(b["gains"], dtype=float),
        labels=tuple(labels),
        score=b["score"],
        power_w=b["power_w"],
        tracking_rmse_rad=b["tracking_rmse_rad"],
        candidates=[{**r, "gains": np.asarray(r["gains"]).tolist()} for r in rows],
        env_config=plain_json(env_cfg),
        provenance=provenance,
    )


def structured_candidates(
    nominal: np.ndarray, lower: np.ndarray, upper: np.ndarray, blocks: Any = ()
) -> list[np.ndarray]:
    """The first candidates of the search, each ``(n_groups, 3)`` inside the box.

    The nominal gains; the nominal without integral action (Ki at its lower bound); the box's
    lowest corner (least stiffness, damping and integral action: the least power a fixed
    controller can spend here); for each block of groups (e.g. stance, swing), that block's
    lowest corner with the others at nominal; the box centre. Duplicates are dropped.

    >>> lo, hi = np.zeros((2, 3)), np.ones((2, 3))
    >>> c = structured_candidates(np.full((2, 3), 0.5), lo, hi, blocks=[[0], [1]])
    >>> len(c), c[2].tolist()
    (5, [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    """
    no_integral = nominal.copy()
    no_integral[:, 1] = lower[:, 1]
    out = [nominal, no_integral, lower.copy()]
    for block in blocks:
        g = nominal.copy()
        g[np.asarray(block)] = lower[np.asarray(block)]
        out.append(g)
    out.append(0.5 * (lower + upper))
    unique: list[np.ndarray] = []
    for g in out:
        if not any(np.array_equal(g, u) for u in unique):
            unique.append(g)
    return unique


def save_tuned_gains(tuned: TunedGains, path: str | os.PathLike[str]) -> Path:
    """Write tuned gains as JSON, atomically; returns the path."""
    from toolkit._io import atomic_write_text

    doc = {
        "format": TUNED_FORMAT,
        "labels": list(tuned.labels),
        "gains": np.asarray(tuned.gains, float).tolist(),
        "score": tuned.score,
        "power_w": tuned.power_w,
        "tracking_rmse_rad": tuned.tracking_rmse_rad,
        "env_config": tuned.env_config,
        "provenance": tuned.provenance,
        "candidates": tuned.candidates,
    }
    p = Path(path)
    atomic_write_text(p, json.dumps(plain_json(doc), indent=2) + "\n")
    return p


def load_tuned_gains(path: str | os.PathLike[str]) -> TunedGains:
    """Read a file of :func:`save_tuned_gains`.

    Raises
    ------
    ToolkitInputError
        When the file is missing, not JSON, or lacks a field or holds a bad one (named).
    """
    p = Path(path)
    if not p.is_file():
        raise ToolkitInputError(f"tuned-gains file not found: {p}")
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ToolkitInputError(f"tuned-gains file {p} is not valid JSON: {exc}") from None
    if not isinstance(doc, dict) or doc.get("format") != TUNED_FORMAT:
        raise ToolkitInputError(f"{p} is not a tuned-gains file (format {TUNED_FORMAT!r})")
    for key, kind in (("labels", list), ("gains", list), ("env_config", dict)):
        if not isinstance(doc.get(key), kind):
            raise ToolkitInputError(
                f"tuned-gains file {p}: '{key}' missing or not a {kind.__name__}"
            )
    try:
        gains = np.asarray(doc["gains"], dtype=float)
    except (TypeError, ValueError):
        raise ToolkitInputError(f"tuned-gains file {p}: 'gains' is not a numeric array") from None
    labels = tuple(str(x) for x in doc["labels"])
    if gains.shape != (len(labels), 3):
        raise ToolkitInputError(
            f"tuned-gains file {p}: 'gains' must have shape ({len(labels)}, 3) (one row per "
            f"label), got {gains.shape}"
        )
    if not np.all(np.isfinite(gains)) or np.any(gains < 0):
        raise ToolkitInputError(f"tuned-gains file {p}: 'gains' must be finite and >= 0")
    metrics = {}
    for key in ("score", "power_w", "tracking_rmse_rad"):
        v = doc.get(key)
        if v is None:
            v = math.nan
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise ToolkitInputError(f"tuned-gains file {p}: '{key}' must be a number, got {v!r}")
        metrics[key] = float(v)
    return TunedGains(
        gains=gains,
        labels=labels,
        candidates=list(doc.get("candidates") or []),
        env_config=dict(doc["env_config"]),
        provenance=dict(doc.get("provenance") or {}),
        **metrics,
    )


def training_levels(config: SACConfig, env_cfg: Any) -> list[int]:
    """Terrain levels ``0 .. max_level`` the agent trains on, as training computes the cap.

    >>> from toolkit.envs import EnvConfig
    >>> training_levels(SACConfig(), EnvConfig())
    [0, 1, 2, 3, 4]
    """
    if not config.curriculum.enabled:
        return [0]
    cap = config.curriculum.max_level
    top = env_cfg.max_terrain_level if cap is None else min(cap, env_cfg.max_terrain_level)
    return list(range(top + 1))


def _extras(
    extra: Mapping[str, Any], lower: np.ndarray, upper: np.ndarray
) -> list[tuple[str, np.ndarray, bool]]:
    """``(source, gains clipped into the box, whether clipping changed them)`` of each."""
    out = []
    for src, gains in extra.items():
        try:
            g = np.asarray(gains, dtype=float)
        except (TypeError, ValueError):
            g = np.full(1, np.nan)
        if g.shape != lower.shape or not np.all(np.isfinite(g)):
            raise ToolkitInputError(
                f"extra candidate {src!r} must be finite gains of shape {lower.shape} (one "
                f"(kp, ki, kd) per action group), got shape {g.shape}"
            )
        c = np.clip(g, lower, upper)
        out.append((str(src), c, not np.array_equal(c, g)))
    return out


def _check_counts(candidates: int, refine: int, seeds: int, seconds: float, seed: int) -> None:
    for name, v, low in (("candidates", candidates, 1), ("refine", refine, 0), ("seeds", seeds, 1)):
        if isinstance(v, bool) or not isinstance(v, int) or v < low:
            raise ToolkitInputError(f"--{name} must be an integer >= {low}, got {v!r}")
    if seeds > TRAIN_SEED_LIMIT:
        raise ToolkitInputError(f"--seeds must be <= {TRAIN_SEED_LIMIT}, got {seeds}")
    if not (isinstance(seconds, int | float) and math.isfinite(seconds) and seconds > 0):
        raise ToolkitInputError(f"--seconds must be > 0, got {seconds!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ToolkitInputError(f"--seed must be an integer >= 0, got {seed!r}")


def _make(config: SACConfig, base: Any, gains: Any, steps: int) -> Any:
    """The training env with fixed gains: delta mode (zero actions), projection, no fallback."""
    import gymnasium as gym

    import toolkit.envs  # noqa: F401  (registers the id)

    cfg = base.replace(initial_gains=gains, action_mode="delta", project_gains=True, fallback=False)
    return gym.make(config.env.id, config=cfg, max_episode_steps=steps)


def _score(
    config: SACConfig,
    base: Any,
    gains: np.ndarray,
    steps: int,
    ep_seeds: list[int],
    ep_levels: list[int],
) -> dict[str, Any]:
    env = _make(config, base, _as_tuple(gains), steps)
    returns, power, rmse = [], [], []
    try:
        zero = np.zeros(env.action_space.shape, dtype=np.float32)
        for s, level in zip(ep_seeds, ep_levels, strict=True):
            env.reset(seed=s, options={"terrain_level": level})
            total = 0.0
            while True:
                _, r, terminated, truncated, info = env.step(zero)
                total += float(r)
                if terminated or truncated:
                    break
            m = info["episode_metrics"]
            returns.append(total)
            power.append(float(m.get("avg_mech_power_w", math.nan)))
            rmse.append(float(m.get("tracking_rmse_rad", math.nan)))
    finally:
        env.close()
    return {
        "gains": np.asarray(gains, float),
        "score": float(np.mean(returns)),
        "power_w": float(np.mean(power)),
        "tracking_rmse_rad": float(np.mean(rmse)),
    }


def _as_tuple(gains: np.ndarray) -> tuple[tuple[float, float, float], ...]:
    return tuple((float(r[0]), float(r[1]), float(r[2])) for r in np.asarray(gains, float))
