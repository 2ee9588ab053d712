"""The stance validation's plot: predicted against measured onsets, per group, by payload.

:func:`stance_response` gathers the rows of a :func:`toolkit.sim.stance_validation.
stance_validate` result (or of :func:`toolkit.sim.stance_scoring.stance_rescore`) and
:func:`stance_plot` draws them, one panel per onset, with the run's provenance in the PNG.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["stance_plot", "stance_response"]


def stance_response(result: dict[str, Any]) -> dict[str, Any]:
    """Plot data of a :func:`stance_validate` result: per onset and group, by payload.

    Examples
    --------
    >>> row = {"group": "KFE", "payload": 0.0, "onset": "kd_high", "predicted": 5.8,
    ...        "measured": 4.1}
    >>> stance_response({"rows": [row]})["kd_high"]["KFE"]["measured"]
    [4.1]
    """
    out: dict[str, Any] = {}
    for r in result["rows"]:
        d = out.setdefault(r["onset"], {}).setdefault(
            r["group"], {"payload": [], "predicted": [], "measured": []}
        )
        for key in d:
            d[key].append(r[key])
    return out


def stance_plot(result: dict[str, Any], path: str | Path, provenance: dict[str, Any]) -> Path:
    """Draw :func:`stance_response` (one panel per onset) to a PNG carrying ``provenance``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from toolkit._io import atomic_write_figure

    data = stance_response(result)
    model = str(result["rows"][0].get("stance_model", "dead-load")) if result["rows"] else ""
    fig, axes = plt.subplots(1, len(data), figsize=(4.2 * len(data), 3.6), squeeze=False)
    for ax, (onset, groups) in zip(axes[0], data.items(), strict=True):
        for k, (group, d) in enumerate(groups.items()):
            colour = f"C{k}"
            pay = [100 * f for f in d["payload"]]
            ax.plot(pay, d["predicted"], "--", color=colour, label=f"{group} {model} model")
            ax.plot(pay, [m if m else np.nan for m in d["measured"]], "o-", color=colour,
                    label=f"{group} PyBullet")  # fmt: skip
        ax.set_yscale("log")
        ax.set_xlabel("base payload, % of base mass")
        ax.set_ylabel({"kp_low": "lowest stable Kp", "kp_high": "highest stable Kp",
                       "kd_high": "highest stable Kd"}[onset])  # fmt: skip
        ax.set_title(onset)
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].legend(fontsize=6)
    footer = " | ".join(str(provenance.get(k)) for k in ("command", "toolkit_version", "date"))
    fig.text(0.01, 0.005, footer, fontsize=6, color="0.35")
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    return atomic_write_figure(path, fig, provenance)
