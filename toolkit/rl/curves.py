"""Sample efficiency from training curves: how fast each algorithm's return rises, seed by seed.

The paper claims its SAC agent learns faster and converges better than DDPG. Each shipped or
seed policy carries its training curve (``x.csv`` beside ``x.zip``: one row per training
episode with its step, return and power). :func:`sample_efficiency` reads the curves of
several algorithms (each a name with one curve per training seed) and measures, per seed:

- ``final_return``: the mean return of the last ``window`` training episodes;
- ``mean_return``: the mean return over the whole run (the normalised area under the curve: it
  rewards learning early);
- ``steps_to_threshold``: the first agent step at which the ``window``-episode moving average
  of the return reaches ``threshold``. The default threshold is the lowest of the names' mean
  final returns, a level that every algorithm reaches on average by the end. A seed that never
  reaches it counts with its whole budget (right-censored), and ``reached`` says how many did;
- ``final_power_w``: the mean mechanical power of the last ``window`` training episodes.

Each is then summarised over the seeds (mean and 95% t-interval). Training returns are
stochastic-policy returns on training terrains: they say how fast learning goes, while held-out
performance is what ``sacpid evaluate`` measures.

Comparisons are refused when they would mislead: curves of different budgets, or of different
rewards or episode lengths (their returns are not on one scale).

:func:`learning_curve_response` returns the curves on a common step grid (mean and seed
range per name); :func:`learning_curve_plot` draws them.

Examples
--------
>>> import numpy as np
>>> c = Curve("sac", "sac/seed0", np.array([250., 500, 750]), np.array([-9., -5, -1]),
...           np.array([3., 2.5, 2.]), {})
>>> per_seed_efficiency(c, window=2, threshold=-3.0)["steps_to_threshold"]
750.0
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.envs.config import TOML_SECTIONS
from toolkit.errors import ToolkitInputError

__all__ = [
    "CURVE_WINDOW",
    "Curve",
    "learning_curve_plot",
    "learning_curve_response",
    "load_curves",
    "per_seed_efficiency",
    "sample_efficiency",
]

#: Training episodes averaged for the final values and the moving average.
CURVE_WINDOW = 5

#: EnvConfig fields that set the scale of a return: the reward's, and the decision rate.
_REWARD_FIELDS = (*TOML_SECTIONS["reward"], "decision_hz")


@dataclass(frozen=True)
class Curve:
    """One training run's curve: per training episode, its last agent step, return and power.

    ``meta`` is the policy's metadata sidecar (algorithm, seed, steps, env config), or empty.
    """

    name: str
    label: str
    step: np.ndarray
    ret: np.ndarray
    power: np.ndarray
    meta: Mapping[str, Any] = field(default_factory=dict)


def load_curves(specs: Sequence[str]) -> list[Curve]:
    """Curves from ``NAME=PATH`` items (a policy zip with its ``.csv``, or the CSV itself).

    Raises
    ------
    ToolkitInputError
        On a missing name, a missing or empty curve, or a CSV without the needed columns or
        with a non-numeric value (``x.csv`` beside ``x.zip``, else the run's ``episodes.csv``,
        as :func:`toolkit.rl.result_plots.read_curve` finds it).
    """
    from toolkit.rl.result_plots import curve_path, metadata_path, read_curve

    curves: list[Curve] = []
    for spec in specs:
        name, eq, path = spec.partition("=")
        if not eq or not name.strip() or not path.strip():
            raise ToolkitInputError(f"--policy needs NAME=PATH, got {spec!r}")
        p = Path(path.strip())
        try:
            cols = read_curve(p)
        except ValueError as exc:  # a non-numeric cell
            raise ToolkitInputError(f"training curve {curve_path(p)} is malformed: {exc}") from None
        if cols is None:
            raise ToolkitInputError(f"no training curve {curve_path(p)} for {spec!r}")
        need = ("step", "return", "avg_mech_power_w")
        if any(np.isnan(cols[k]).any() for k in need):
            raise ToolkitInputError(f"training curve {curve_path(p)} lacks values of {need}")
        meta_path = metadata_path(p)
        meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
        label = f"{name.strip()}/seed{meta.get('seed', len(curves))}"
        curves.append(
            Curve(name.strip(), label, cols["step"], cols["return"], cols["avg_mech_power_w"], meta)
        )
    return curves


def per_seed_efficiency(curve: Curve, *, window: int, threshold: float) -> dict[str, float]:
    """The efficiency measures of one run (see the module docstring)."""
    w = max(1, min(int(window), curve.ret.size))
    moving = np.convolve(curve.ret, np.ones(w) / w, mode="valid")  # ends at episode w-1..
    hit = np.flatnonzero(moving >= threshold)
    budget = float(curve.step[-1])
    return {
        "final_return": float(curve.ret[-w:].mean()),
        "mean_return": float(curve.ret.mean()),
        "steps_to_threshold": float(curve.step[hit[0] + w - 1]) if hit.size else budget,
        "reached": float(bool(hit.size)),
        "final_power_w": float(curve.power[-w:].mean()),
    }


def sample_efficiency(
    curves: Sequence[Curve], *, window: int = CURVE_WINDOW, threshold: float | None = None
) -> dict[str, Any]:
    """Per name, each efficiency measure over its seeds (mean and 95% interval).

    Returns
    -------
    dict
        ``{"sample_efficiency": {name: {measure: {mean, ci_low, ci_high, n}}}, "per_seed":
        {label: {measure: value}}, "threshold": float, "window": int, "budget_steps": {name:
        steps}}`` (``reached`` is summed over the seeds, not averaged).

    Raises
    ------
    ToolkitInputError
        With fewer than one curve, budgets that differ by more than one window of episodes,
        or curves trained on different rewards or episode lengths.
    """
    from toolkit.rl.evaluate import summarize

    if not curves:
        raise ToolkitInputError("no training curve given: use --policy NAME=PATH")
    if int(window) != window or window < 1:
        raise ToolkitInputError(f"--window must be an integer >= 1, got {window}")
    _check_comparable(curves, window)
    names = list(dict.fromkeys(c.name for c in curves))
    if threshold is None:
        finals = {
            n: np.mean([c.ret[-window:].mean() for c in curves if c.name == n]) for n in names
        }
        threshold = float(min(finals.values()))
    elif not math.isfinite(threshold):
        raise ToolkitInputError(f"--threshold must be finite, got {threshold}")
    per_seed = {c.label: per_seed_efficiency(c, window=window, threshold=threshold) for c in curves}
    out: dict[str, Any] = {"sample_efficiency": {}, "per_seed": per_seed}
    for n in names:
        rows = [per_seed[c.label] for c in curves if c.name == n]
        stats = {k: summarize([r[k] for r in rows]) for k in rows[0] if k != "reached"}
        stats["reached"] = {"mean": float(sum(r["reached"] for r in rows)), "n": len(rows)}
        out["sample_efficiency"][n] = stats
    out["threshold"] = float(threshold)
    out["window"] = int(window)
    out["budget_steps"] = {n: max(float(c.step[-1]) for c in curves if c.name == n) for n in names}
    return out


def learning_curve_response(
    curves: Sequence[Curve], *, window: int = CURVE_WINDOW, points: int = 100
) -> dict[str, dict[str, np.ndarray]]:
    """Per name: the moving-average return and power of every seed on a common step grid
    (from the first full window to the shortest run's end), with their mean, min and max."""
    out: dict[str, dict[str, np.ndarray]] = {}
    for n in dict.fromkeys(c.name for c in curves):
        runs = [c for c in curves if c.name == n]
        w = max(1, min(window, *(c.ret.size for c in runs)))
        start = max(float(c.step[w - 1]) for c in runs)
        stop = min(float(c.step[-1]) for c in runs)
        grid = np.linspace(start, stop, points) if stop > start else np.array([stop])
        res: dict[str, np.ndarray] = {"step": grid}
        for key, attr in (("return", "ret"), ("power_w", "power")):
            smooth = np.array(
                [
                    np.interp(
                        grid,
                        c.step[w - 1 :],
                        np.convolve(getattr(c, attr), np.ones(w) / w, mode="valid"),
                    )
                    for c in runs
                ]
            )
            res[f"{key}_mean"] = smooth.mean(axis=0)
            res[f"{key}_min"] = smooth.min(axis=0)
            res[f"{key}_max"] = smooth.max(axis=0)
        out[n] = res
    return out


def learning_curve_plot(
    response: Mapping[str, Mapping[str, np.ndarray]],
    path: str | Path,
    *,
    threshold: float | None = None,
    provenance: Mapping[str, Any] | None = None,
) -> Path:
    """Draw :func:`learning_curve_response` (return and power; seed range shaded) to a PNG,
    written atomically, ``provenance`` in its text chunks (:func:`toolkit._io.
    atomic_write_figure`); returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from toolkit._io import atomic_write_figure
    from toolkit.rl.result_plots import agent_steps_axis

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for name, r in response.items():
        for ax, key in zip(axes, ("return", "power_w"), strict=True):
            (line,) = ax.plot(r["step"], r[f"{key}_mean"], lw=1.4, label=f"{name} (mean)")
            ax.fill_between(
                r["step"], r[f"{key}_min"], r[f"{key}_max"], color=line.get_color(), alpha=0.2
            )
    if threshold is not None:
        axes[0].axhline(threshold, color="k", ls=":", lw=1, label="threshold")
    axes[0].set_ylabel("training return (moving average)")
    axes[1].set_ylabel("training mean mechanical power W")
    for ax in axes:
        agent_steps_axis(ax)
        ax.legend(fontsize=7)
    axes[0].set_title("Learning curves: mean over seeds, seed range shaded", fontsize=9)
    fig.tight_layout()
    return atomic_write_figure(path, fig, provenance)


def _check_comparable(curves: Sequence[Curve], window: int) -> None:
    budgets = {c.label: float(c.step[-1]) for c in curves}
    lo, hi = min(budgets.values()), max(budgets.values())
    per_episode = max(float(np.median(np.diff(c.step))) for c in curves if c.step.size > 1)
    if hi - lo > window * per_episode:
        raise ToolkitInputError(
            "sample efficiency compares equal budgets; the curves end at "
            + ", ".join(f"{k}: {v:.0f}" for k, v in budgets.items())
            + " steps"
        )
    seen: dict[tuple, str] = {}
    for c in curves:
        env = c.meta.get("env_config") or {}
        episode = (c.meta.get("train_config") or {}).get("env", {}).get("max_episode_steps")
        key = (*(env.get(f) for f in _REWARD_FIELDS), episode)
        seen.setdefault(key, c.label)
    if len(seen) > 1:
        first, *others = seen.values()
        raise ToolkitInputError(
            f"training returns are on different rewards or episode lengths ({first} vs "
            f"{', '.join(others)}): compare curves of one reward"
        )
