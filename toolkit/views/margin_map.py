"""Worst-case margins of a plant family on a Kp x Kd grid, as plain data for plotting.

:func:`margin_map_response` evaluates the margins of every gain of a grid at fixed Ki over the
whole family (the worst plant per point) and returns a frozen :class:`MarginMapData` of numpy
arrays; :func:`toolkit.views.plots.margin_map_plot` draws it. Apart from the responses of one
gain triple (:mod:`toolkit.views.responses`, which re-exports these names) because it sweeps
the gains instead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from toolkit.errors import ToolkitInputError
from toolkit.loops import family_margins
from toolkit.pid import PIDConfig, validate_gains
from toolkit.plants import PlantFamily

if TYPE_CHECKING:  # toolkit.certify is not imported at run time (its package loads CasADi)
    from toolkit.certify.spec import MarginSpec

__all__ = ["MarginMapData", "margin_map_response"]


@dataclass(frozen=True)
class MarginMapData:
    """Worst-case margins over a family on a Kp x Kd grid at fixed Ki: fields (n_kd, n_kp)."""

    kp: np.ndarray
    kd: np.ndarray
    ki: float
    gain_margin_db: np.ndarray
    phase_margin_deg: np.ndarray
    ms: np.ndarray
    stable: np.ndarray
    box: tuple[np.ndarray, np.ndarray] | None = None
    nominal: np.ndarray | None = None
    hand_tuned: np.ndarray | None = None
    #: The spec whose limits are drawn as contours (``|GM|``, PM, Ms); ``None``: no contours.
    spec: MarginSpec | None = None
    #: The same map on a finer grid around ``box`` (drawn as a zoomed inset), or ``None``.
    inset: MarginMapData | None = None


def margin_map_response(
    family: PlantFamily,
    ki: float,
    kp_range: tuple[float, float],
    kd_range: tuple[float, float],
    config: PIDConfig | None = None,
    n: int = 40,
    *,
    box: tuple[np.ndarray, np.ndarray] | None = None,
    nominal: np.ndarray | None = None,
    hand_tuned: np.ndarray | None = None,
    spec: MarginSpec | None = None,
    inset_points: int | None = None,
) -> MarginMapData:
    """Worst-case gain and phase margins over the family on an ``n x n`` Kp-Kd grid.

    Grid points are cell centres of ``kp_range x kd_range``, so the zero gain is never
    evaluated. ``box`` is ``(lower (3,), upper (3,))`` for (kp, ki, kd), drawn by
    :func:`margin_map_plot` with the ``nominal`` and ``hand_tuned`` gains. With a ``box`` and
    ``inset_points``, ``inset`` holds the same map on an ``inset_points`` grid around the box
    (the box padded by half its width on each side), which the plot draws as a zoomed inset;
    ``spec``'s limits are drawn as contours.

    Examples
    --------
    >>> from toolkit.plants import JointPlant
    >>> fam = PlantFamily("g", (JointPlant("g", "j", "op", 1e-3, 0.0, 1e-3, 3.6e-4, 1e-3),), 1e-3)
    >>> mm = margin_map_response(fam, 0.0, (0.0, 10.0), (0.0, 1.0), n=4)
    >>> mm.gain_margin_db.shape, mm.kp.tolist()
    ((4, 4), [1.25, 3.75, 6.25, 8.75])
    """
    if int(n) != n or n < 2:
        raise ToolkitInputError(f"margin map size n must be an integer >= 2, got {n}")
    n = int(n)
    validate_gains([ki], "ki")
    axes = []
    for name, (lo, hi) in (("kp_range", kp_range), ("kd_range", kd_range)):
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi):
            raise ToolkitInputError(f"{name} must satisfy 0 <= lo < hi, got {(lo, hi)}")
        axes.append(lo + (np.arange(n) + 0.5) * (hi - lo) / n)
    kp, kd = axes
    kpg, kdg = np.meshgrid(kp, kd)
    grid = np.stack([kpg.ravel(), np.full(kpg.size, float(ki)), kdg.ravel()], axis=-1)
    worst = family_margins(grid, family, config).worst(axis=-1)

    def shaped(a: np.ndarray) -> np.ndarray:
        return np.asarray(a).reshape(n, n)

    def arr(x):
        return None if x is None else np.asarray(x, float)

    inset = None
    if box is not None and inset_points is not None:
        b_lo, b_hi = np.asarray(box[0], float), np.asarray(box[1], float)
        ranges = []
        for i in (0, 2):
            # pad by half the width, at least 5% of the value (a box can be thin in Kd)
            pad = max(0.5 * (b_hi[i] - b_lo[i]), 0.05 * max(abs(b_hi[i]), 1e-6))
            ranges.append((max(b_lo[i] - pad, 0.0), b_hi[i] + pad))
        inset = margin_map_response(
            family,
            ki,
            ranges[0],
            ranges[1],
            config,
            inset_points,
            box=box,
            nominal=nominal,
            spec=spec,
        )
    return MarginMapData(
        kp,
        kd,
        float(ki),
        shaped(worst.gain_margin_db),
        shaped(worst.phase_margin_deg),
        shaped(worst.ms),
        shaped(worst.stable),
        None if box is None else (np.asarray(box[0], float), np.asarray(box[1], float)),
        arr(nominal),
        arr(hand_tuned),
        spec,
        inset,
    )
