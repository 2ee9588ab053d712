"""The suite's plot draws the document's paired changes (toolkit.rl.suite_report)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
from matplotlib.container import BarContainer
from numpy.testing import assert_allclose

from toolkit.rl.suite import TRACKING_TOLERANCE
from toolkit.rl.suite_report import suite_plot


def _change(mean: float, half: float) -> dict[str, float]:
    return {"mean": mean, "ci_low": mean - half, "ci_high": mean + half, "n": 10}


def _doc() -> dict:
    def row(power: float, tracking: float) -> dict:
        return {"vs_tuned": {"avg_mech_power_w": _change(power, 1.0),
                             "tracking_rmse_rad": _change(tracking, 2.0)}}  # fmt: skip

    return {
        "scenarios": [
            {
                "name": "nominal",
                "controllers": {"tuned": {}, "hand": row(30.0, -4.0), "sac": row(-2.0, 3.0)},
            },
            {
                "name": "payload50",
                "controllers": {"tuned": {}, "hand": row(25.0, -6.0), "sac": row(-5.0, 1.0)},
            },
        ],
        "provenance": {"version": "test", "eval_seeds": [20000, 20009], "command": "sacpid"},
    }


def test_suite_plot_draws_each_controllers_power_and_tracking_change_against_tuned() -> None:
    fig = suite_plot(_doc())
    power, tracking = fig.axes
    # one bar container per controller other than tuned, one bar per scenario
    bars = [c for c in power.containers if isinstance(c, BarContainer)]
    assert [c.get_label() for c in bars] == ["hand", "sac"]
    heights = [[b.get_height() for b in c] for c in bars]
    assert_allclose(heights, [[30.0, 25.0], [-2.0, -5.0]])
    bars = [c for c in tracking.containers if isinstance(c, BarContainer)]
    heights = [[b.get_height() for b in c] for c in bars]
    assert_allclose(heights, [[-4.0, -6.0], [3.0, 1.0]])
    # the tracking condition of the headline, dashed
    dashed = [ln for ln in tracking.lines if ln.get_linestyle() == "--"]
    assert_allclose(dashed[0].get_ydata(), [100 * TRACKING_TOLERANCE] * 2)
    assert [t.get_text() for t in tracking.get_xticklabels()] == ["nominal", "payload50"]
    plt.close(fig)
