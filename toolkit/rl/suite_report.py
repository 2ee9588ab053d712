"""The evaluation suite's table and plot (:mod:`toolkit.rl.suite`'s JSON document drawn).

:func:`print_suite` prints the per-scenario table, what the oracle optimises, the scenarios
where it is still worse than the tuned schedule, and the headline; :func:`suite_plot` draws
each controller's paired power and tracking changes against the tuned schedule per scenario,
its provenance in the footer, and :func:`write_suite_plot` writes it as a PNG with the
provenance in its metadata.

Examples
--------
>>> _pct(0.5), _pct(None)
('50%', 'n/a')
"""

from __future__ import annotations

__all__ = ["print_suite", "suite_plot", "write_suite_plot"]

import math
from pathlib import Path
from typing import Any


def print_suite(doc: dict[str, Any]) -> None:
    """Print the per-scenario table: power, tracking (each with its paired change against the
    tuned schedule and 95% interval), falls and certificate violations; then what the oracle
    maximises, the scenarios where it spends more power than the tuned schedule at equal
    tracking on the held-out seeds (flagged), and the headline."""

    def cell(row: dict[str, Any], key: str) -> str:
        s, ch = row.get(key) or {}, (row.get("vs_tuned") or {}).get(key)
        digits = 3 if key == "avg_mech_power_w" else 4
        text = _num(s.get("mean"), digits)
        if ch and ch.get("mean") is not None and math.isfinite(ch["mean"]):
            text += f" {ch['mean']:+.1f}% [{ch['ci_low']:+.1f},{ch['ci_high']:+.1f}]"
        return text

    head = f"{'scenario':12} {'controller':10} {'P mech W (vs tuned)':>32} "
    print(head + f"{'RMSE rad (vs tuned)':>33} falls cert  label")
    for s in doc["scenarios"]:
        for name, row in s["controllers"].items():
            cv = row.get("certificate_violations")
            print(
                f"{s['name']:12} {name:10} {cell(row, 'avg_mech_power_w'):>32} "
                f"{cell(row, 'tracking_rmse_rad'):>33} {row['falls']:>5} "
                f"{'-' if cv is None else cv:>4}  {row['label']}"
            )
    objective = doc.get("oracle_objective")
    if objective:
        weights = ", ".join(f"{k}={v:g}" for k, v in objective["weights"].items())
        print(f"oracle: fixed gains tuned per scenario, maximising the {objective['maximises']}"
              f" ({weights}; {objective.get('power_source', 'mechanical')} power), with the "
              "tuned schedule as a candidate: never below it on the training seeds")  # fmt: skip
    for s in doc["scenarios"]:
        check = s.get("oracle_check") or {}
        if check.get("worse_than_tuned"):
            p, e = check["power_vs_tuned"] or {}, check["tracking_vs_tuned"] or {}
            print(f"FLAG {s['name']}: the oracle is worse than tuned on the held-out seeds: "
                  f"power {_signed(p.get('mean'))}, tracking {_signed(e.get('mean'))} "
                  "(more power at equal tracking): no gap to close there")  # fmt: skip
    for name, h in (doc.get("headline") or {}).items():
        share = h["overall_share"]
        print(
            f"{name}: closes {_pct(share)} of the tuned-to-oracle power gap overall; tracking "
            f"within +5% of tuned in {h['tracking_within_5pct_in']}/{h['scenarios']} scenarios"
        )
        print("  per scenario: " + ", ".join(
            f"{k} {_pct(v['share'])}{'' if v['tracking_within_5pct'] else ' (tracking worse)'}"
            for k, v in h["per_scenario"].items()))  # fmt: skip
    print("changes are paired over the same held-out seeds: mean difference over the tuned "
          "schedule's mean [95% t-interval]")  # fmt: skip


def suite_plot(doc: dict[str, Any]) -> Any:
    """Each controller's paired change against the tuned schedule per scenario, with its 95%
    interval: mechanical power (top) and joint tracking RMSE (bottom, with the suite's +5%
    tracking condition dashed). Returns the matplotlib figure; the caller shows or saves it
    (:func:`write_suite_plot`)."""
    import matplotlib.pyplot as plt

    from toolkit.rl.suite import TRACKING_TOLERANCE

    scen = doc["scenarios"]
    names = [n for n in scen[0]["controllers"] if n != "tuned"]
    width = 0.8 / max(1, len(names))
    fig, axes = plt.subplots(
        2, 1, sharex=True, figsize=(max(6.0, 0.9 * len(scen) * max(1, len(names)) / 2), 6.4)
    )
    panels = (("avg_mech_power_w", "mechanical power"), ("tracking_rmse_rad", "tracking RMSE"))
    for ax, (key, what) in zip(axes, panels, strict=True):
        for j, name in enumerate(names):
            xs, ys, lo, hi = [], [], [], []
            for i, s in enumerate(scen):
                ch = s["controllers"].get(name, {}).get("vs_tuned", {}).get(key)
                if ch and ch["mean"] is not None and math.isfinite(ch["mean"]):
                    xs.append(i + (j - (len(names) - 1) / 2) * width)
                    ys.append(ch["mean"])
                    lo.append(ch["mean"] - ch["ci_low"])
                    hi.append(ch["ci_high"] - ch["mean"])
            ax.bar(xs, ys, width, yerr=[lo, hi], capsize=2, label=name, color=f"C{j}")
        ax.axhline(0.0, color="black", lw=0.8)
        ax.set_ylabel(f"{what} vs tuned, %\n(paired 95% CI)", fontsize=8)
    axes[1].axhline(100 * TRACKING_TOLERANCE, color="grey", ls="--", lw=0.8)
    axes[1].set_xticks(range(len(scen)), [s["name"] for s in scen], rotation=45, ha="right")
    axes[0].legend(fontsize=7, ncol=min(len(names), 4))
    axes[0].set_title("Evaluation suite: change against the tuned fixed schedule (below 0: less)",
                      fontsize=9)  # fmt: skip
    prov = doc.get("provenance", {})
    foot = (
        f"toolkit {prov.get('version', '?')}, seeds {prov.get('eval_seeds')}, "
        f"{prov.get('date', '')}: {prov.get('command', '')}"
    )
    fig.text(0.01, 0.005, foot[:200], fontsize=4)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    return fig


def write_suite_plot(doc: dict[str, Any], path: str | Path) -> Path:
    """Write :func:`suite_plot` as a PNG (atomically), the document's provenance in its
    Description metadata; returns the path."""
    import matplotlib

    matplotlib.use("Agg")  # a file, never a window

    from toolkit._io import atomic_write_figure

    return atomic_write_figure(path, suite_plot(doc), doc.get("provenance", {}), dpi=120)


def _num(x: Any, digits: int) -> str:
    return "nan" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def _signed(x: float | None) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:+.1f}%"


def _pct(x: float | None) -> str:
    return "n/a" if x is None else f"{100 * x:.0f}%"
