"""Evaluation statistics: means with Student-t intervals, per seed, terrain and controller.

Each metric is the mean over episodes (all terrains together) with a 95% Student-t interval.
Policies trained with several seeds are evaluated seed by seed (each ``name/seedN``) and
aggregated over the seeds' means (t-interval over seeds). Relative changes are ``100 (mean -
baseline mean) / |baseline mean|``. :mod:`toolkit.rl.evaluate` runs the episodes and re-exports
these functions.

Examples
--------
>>> summarize([1.0, 2.0, 3.0])["mean"]
2.0
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from toolkit.sim.runner import SIMULATE_KEYS

if TYPE_CHECKING:
    from toolkit.rl.controllers import Controller
    from toolkit.rl.evaluate import EpisodeResult

__all__ = ["METRICS", "aggregate", "relative_change", "relative_change_over_seeds", "summarize"]


#: Metric keys: those of ``sacpid simulate`` plus ``falls``, ``fallbacks``,
#: ``gain_violations``, ``torque_var``, then the energy and speed-tracking keys: ``cot_mech``
#: (the paper's ``E_mech / (m g d)``), ``cot_elec`` (battery energy over ``m g d``; ``cot`` is
#: its alias, kept for the shipped results), ``battery_j_per_m``, ``pos_mech_work_j``,
#: ``speed_mps``, ``speed_ratio`` (achieved over commanded forward speed) and
#: ``short_distance`` (1 for an episode under 70% of the commanded distance).
METRICS = (
    *SIMULATE_KEYS, "falls", "fallbacks", "gain_violations", "torque_var",
    "cot_mech", "cot_elec", "battery_j_per_m", "pos_mech_work_j", "speed_mps", "speed_ratio",
    "short_distance",
)  # fmt: skip


def summarize(values: Sequence[float | None], confidence: float = 0.95) -> dict[str, Any]:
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
        fallbacks, gain_violations, short_distance}}}`` (``short_distance`` counts the
        episodes under 70% of the commanded distance, where the episodes report it). A name
        with several seed labels is aggregated over the seeds' means.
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
        if any("short_distance" in e.metrics for e in eps):  # episodes that say it
            out["totals"][name]["short_distance"] = int(
                sum(e.metrics.get("short_distance", 0) for e in eps)
            )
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
                row[k] = _percent_change(v["mean"], ctrl[base].get(k, {}).get("mean", math.nan))
            out.setdefault(name, {})[f"vs_{base}"] = row
    return out


def relative_change_over_seeds(summary: dict[str, Any], baselines: Sequence[str]) -> dict[str, Any]:
    """The relative change of each training seed against each baseline, summarised over the
    seeds (mean and 95% t-interval): whether a change holds across seeds, not only on the mean.

    Only names evaluated with several seeds (``per_seed`` labels ``name/seedN``) appear:
    ``{name: {"vs_<baseline>": {metric: {mean, ci_low, ci_high, n}}}}``.

    Examples
    --------
    >>> s = {"controllers": {"hand": {"p": {"mean": 2.0}}, "sac": {"p": {"mean": 1.5}}},
    ...      "per_seed": {"sac/seed0": {"p": {"mean": 1.0}}, "sac/seed1": {"p": {"mean": 2.0}}}}
    >>> r = relative_change_over_seeds(s, ["hand"])["sac"]["vs_hand"]["p"]
    >>> r["mean"], r["n"]
    (-25.0, 2)
    """
    ctrl, seeds = summary["controllers"], summary.get("per_seed", {})
    out: dict[str, Any] = {}
    for name in ctrl:
        labels = [lb for lb in seeds if lb.startswith(f"{name}/")]
        if len(labels) < 2:
            continue
        for base in baselines:
            if base == name or base not in ctrl:
                continue
            row = {}
            for k in seeds[labels[0]]:
                b = ctrl[base].get(k, {}).get("mean", math.nan)
                if not (math.isfinite(b) and abs(b) > 1e-12):  # nothing to compare with
                    continue
                row[k] = summarize([_percent_change(seeds[lb][k]["mean"], b) for lb in labels])
            out.setdefault(name, {})[f"vs_{base}"] = row
    return out


def _percent_change(value: float, baseline: float) -> float | None:
    """``100 (value - baseline) / |baseline|``; None where either is not finite or the
    baseline is 0."""
    ok = math.isfinite(value) and math.isfinite(baseline) and abs(baseline) > 1e-12
    return 100.0 * (value - baseline) / abs(baseline) if ok else None
