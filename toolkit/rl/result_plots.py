"""Evaluation plots: power traces, gain schedules, torque variance, paper claims, learning.

:func:`write_plots` writes every plot of one evaluation into a directory (PNG, Agg backend):

- ``power_traces.png``: mechanical power over the first held-out episode of each controller;
- ``gain_schedule.png``: each policy's Kp and Kd per gain group against the gait phase;
- ``torque_variance.png``: per-controller joint-torque variance (mean and 95% CI);
- ``paper_claims.png``: our relative changes against the hand-tuned PID beside the paper's;
- ``learning_curves.png``: training return and power per policy seed (``<policy>.csv``).

Each PNG carries the evaluation's provenance (``summary["provenance"]``: command, seeds,
policies, version, commit, date) as JSON in its ``Description`` text chunk, as the plots of
:mod:`toolkit.rl.suite_report` and :mod:`toolkit.sim.stance_plot` do; the pixels are the same.

Examples
--------
>>> curve_path("data/policies/sac_paper").as_posix()
'data/policies/sac_paper/sac_paper.csv'
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "agent_steps_axis",
    "curve_path",
    "metadata_path",
    "read_curve",
    "steps_label",
    "write_plots",
]


def steps_label(steps: float) -> str:
    """A tick label for a count of agent steps: thousands as ``k``, so that the ticks of a
    200k-step run stay apart.

    >>> [steps_label(x) for x in (0, 500, 25_000, 200_000, 1_500_000)]
    ['0', '500', '25k', '200k', '1.5M']
    """
    if abs(steps) >= 1e6:
        return f"{steps / 1e6:g}M"
    if abs(steps) >= 1e3:
        return f"{steps / 1e3:g}k"
    return f"{steps:g}"


def agent_steps_axis(ax: Any) -> None:
    """Label ``ax``'s x axis "agent steps" with :func:`steps_label` ticks."""
    from matplotlib.ticker import FuncFormatter

    ax.set_xlabel("agent steps")
    ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _pos: steps_label(x)))


def curve_path(policy: str | Path) -> Path:
    """The learning-curve CSV of a policy: beside a zip (``x.zip -> x.csv``), inside a shipped
    bundle (``NAME/NAME.csv``, :func:`toolkit.deploy.policy.policy_source`).

    >>> curve_path("runs/x/policy.zip").name
    'policy.csv'
    """
    src = _source(policy)
    return src.curve if src is not None else Path(policy).with_suffix(".csv")


def metadata_path(policy: str | Path) -> Path:
    """The metadata of a policy: ``x.json`` beside a zip, ``NAME/NAME.json`` in a bundle.

    >>> metadata_path("data/policies/sac_paper").name
    'sac_paper.json'
    """
    src = _source(policy)
    meta = src.metadata if src is not None else None
    return meta if meta is not None else Path(policy).with_suffix(".json")


def _source(policy: str | Path) -> Any:
    from toolkit.deploy.policy import policy_source
    from toolkit.errors import ToolkitInputError

    try:
        return policy_source(policy)
    except ToolkitInputError:  # nothing there (the caller says so), or not a policy
        return None


def read_curve(policy: str | Path) -> dict[str, np.ndarray] | None:
    """``episodes.csv`` columns of a policy's training run (beside it), or None."""
    p = curve_path(policy)
    if not p.is_file():
        p = Path(policy).parent / "episodes.csv"
    if not p.is_file():
        return None
    with open(p, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return None

    def col(name: str) -> np.ndarray:
        return np.array([float(r[name]) if r.get(name) not in ("", None) else np.nan for r in rows])

    return {k: col(k) for k in ("step", "return", "avg_mech_power_w", "terrain_level")}


def _fig(nrows: int = 1, ncols: int = 1, **kw: Any):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt.subplots(nrows, ncols, **kw)


def _save(fig, path: Path, provenance: dict[str, Any] | None = None) -> Path:
    from toolkit._io import atomic_write_figure

    fig.tight_layout()
    return atomic_write_figure(path, fig, provenance)


def _power_traces(results, out: Path, prov: dict[str, Any]) -> Path:
    fig, ax = _fig(figsize=(8, 4))
    seen = set()
    for r in results:
        if r.trace is None or r.label in seen:
            continue
        seen.add(r.label)
        ax.plot(r.trace["t"], r.trace["power_mech_w"], lw=0.9, label=r.label)
    ax.set_xlabel("time s")
    ax.set_ylabel("mechanical power W (per decision)")
    ax.set_title("Power over the first held-out episode")
    ax.legend(fontsize=8)
    return _save(fig, out / "power_traces.png", prov)


def _gain_schedule(results, controllers, out: Path, prov: dict[str, Any]) -> Path:
    pol = [c for c in controllers if c.is_policy]
    first = {}
    for r in results:
        if r.trace is not None and r.label not in first:
            first[r.label] = r
    rows = max(1, len(pol))
    fig, axes = _fig(rows, 2, figsize=(10, 2.6 * rows), squeeze=False)
    for i, c in enumerate(pol):
        r = first.get(c.label)
        if r is None:
            continue
        g = r.trace["gains"]  # (steps, groups, 3)
        phase = r.trace["gait_phase"]
        names = r.trace.get("group_labels", [f"group {k}" for k in range(g.shape[1])])
        for j, (col, name) in enumerate(((0, "Kp"), (2, "Kd"))):
            ax = axes[i, j]
            for grp in range(g.shape[1]):
                ax.scatter(phase, g[:, grp, col], s=4, label=str(names[grp]))
            ax.set_xlabel("gait phase")
            ax.set_ylabel(name)
            ax.set_title(f"{c.label}: {name} vs gait phase", fontsize=9)
            ax.legend(fontsize=6, markerscale=2)
    if not pol:
        axes[0, 0].text(0.5, 0.5, "no policy evaluated", ha="center")
    return _save(fig, out / "gain_schedule.png", prov)


def _bars(ax, names: Sequence[str], stats: Sequence[dict[str, Any]]) -> None:
    means = [s.get("mean", math.nan) for s in stats]
    lo = [m - s.get("ci_low", m) for m, s in zip(means, stats, strict=True)]
    hi = [s.get("ci_high", m) - m for m, s in zip(means, stats, strict=True)]
    ax.bar(names, means, yerr=[lo, hi], capsize=4, color="tab:blue")
    ax.tick_params(axis="x", labelsize=8)


def _torque_variance(summary, out: Path, prov: dict[str, Any]) -> Path:
    fig, ax = _fig(figsize=(6, 3.5))
    ctrl = summary["controllers"]
    names = [n for n in ctrl if "torque_var" in ctrl[n]]
    _bars(ax, names, [ctrl[n]["torque_var"] for n in names])
    ax.set_ylabel("joint torque variance (N m)^2")
    ax.set_title("Torque variance (mean, 95% CI)")
    return _save(fig, out / "torque_variance.png", prov)


def _paper_claims(summary, out: Path, prov: dict[str, Any]) -> Path:
    from toolkit.rl.evaluate import PAPER_CLAIMS

    rel = summary.get("relative_change", {})
    metrics = list(PAPER_CLAIMS)
    ours = [n for n in rel if "vs_hand" in rel[n]]
    fig, ax = _fig(figsize=(8, 4))
    width = 0.8 / (len(ours) + 1)
    x = np.arange(len(metrics))
    claim = [np.mean(PAPER_CLAIMS[m]) for m in metrics]
    err = [(PAPER_CLAIMS[m][1] - PAPER_CLAIMS[m][0]) / 2 for m in metrics]
    ax.bar(x, claim, width, yerr=err, capsize=3, color="grey", label="paper (vs fixed PID)")
    for i, n in enumerate(ours):
        vals = [rel[n]["vs_hand"].get(m) for m in metrics]
        vals = [np.nan if v is None else v for v in vals]
        ax.bar(x + (i + 1) * width, vals, width, label=f"{n} vs hand (ours)")
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xticks(x + width * len(ours) / 2, ["mech power", "tracking RMSE", "CoT_mech (paper)"])
    ax.set_ylabel("relative change %  (negative = better)")
    ax.set_title("Our measured changes beside the paper's claims")
    ax.legend(fontsize=8)
    return _save(fig, out / "paper_claims.png", prov)


def _learning_curves(controllers, out: Path, prov: dict[str, Any]) -> Path:
    fig, axes = _fig(1, 2, figsize=(10, 3.5), squeeze=False)
    any_curve = False
    for c in controllers:
        if not c.is_policy:
            continue
        cur = read_curve(c.policy_path)
        if cur is None:
            continue
        any_curve = True
        axes[0, 0].plot(cur["step"], cur["return"], lw=0.9, label=c.label)
        axes[0, 1].plot(cur["step"], cur["avg_mech_power_w"], lw=0.9, label=c.label)
    axes[0, 0].set_ylabel("episode return")
    axes[0, 1].set_ylabel("episode mean mechanical power W")
    for ax in axes[0]:
        agent_steps_axis(ax)
        if any_curve:
            ax.legend(fontsize=7)
    if not any_curve:
        axes[0, 0].text(0.5, 0.5, "no training curve found", ha="center")
    return _save(fig, out / "learning_curves.png", prov)


def write_plots(summary, results, controllers, out_dir: str | Path) -> list[Path]:
    """Write all evaluation plots into ``out_dir``; returns their paths.

    Each PNG's ``Description`` text chunk holds ``summary["provenance"]`` as JSON (none
    when the summary has no provenance).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    prov = summary.get("provenance") or {}
    return [
        _power_traces(results, out, prov),
        _gain_schedule(results, controllers, out, prov),
        _torque_variance(summary, out, prov),
        _paper_claims(summary, out, prov),
        _learning_curves(controllers, out, prov),
    ]
