"""Gain crossovers hidden inside a grid interval: touches and narrow bumps of ``|L| = 1``.

The grid pass (:func:`~toolkit.margins.grid.scan`) brackets a gain crossover where ``|L| - 1``
changes sign between two grid points. A maximum of ``|L|`` that rises to 1 (or a little above)
between two points whose samples are all below 1 (or a minimum that dips to 1 from above) leaves
no sign change on the grid. :func:`hidden_crossovers` takes the grid extrema of ``|L|`` near 1
that the scan records, refines each one by Brent's method, and turns those that reach 1 into
two crossover brackets (or, at exactly 1, a touch), for the Illinois refinement of
:func:`toolkit.margins.margins`.
"""

from __future__ import annotations

import numpy as np

from toolkit.margins.grid import NEAR_FACTOR
from toolkit.margins.protocol import LoopBatch
from toolkit.margins.refine import brent_max, rows_evaluator

__all__ = ["TOUCH_TOL", "hidden_crossovers"]

#: A refined extremum with ``|ln |L|| <= TOUCH_TOL`` is a touch (a double root of
#: ``|L| = 1``): reported as one crossover at the extremum. Evaluating ``L`` rounds at about
#: 1e-15 relative; Brent's peak location (1.5e-8 in ``ln w``) changes ``ln |L|`` there only by
#: curvature x 1e-16. 1e-12 leaves a wide margin over both.
TOUCH_TOL = 1e-12


def hidden_crossovers(
    loops: LoopBatch, u: np.ndarray, extrema: tuple[np.ndarray, np.ndarray, np.ndarray]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Brackets of gain crossovers inside grid intervals, and touches of ``|L| = 1``.

    Parameters
    ----------
    loops : LoopBatch
        The loops of the grid pass.
    u : ndarray
        The grid, ``ln w``.
    extrema : tuple of ndarray
        ``(loop, j, is_max)``: interior grid extrema of ``|L|`` (``0 < j < u.size - 1``) on the
        near side of 1, as the scan returns them
        (:attr:`toolkit.margins.grid.GridScan.extrema`).

    Returns
    -------
    bracket_loop, ua, ub : ndarray
        Brackets ``[ua, ub]`` in ``ln w`` with a sign change of ``ln |L|``: two per extremum
        whose refined value crosses 1, ``[u[j-1], u*]`` and ``[u*, u[j+1]]``.
    touch_loop, touch_u, touch_l : ndarray
        Refined extrema at ``|L| = 1`` to ``TOUCH_TOL``: the loop, ``ln w`` and ``L`` there.

    Notes
    -----
    With ``g = ln |L|`` (``-ln |L|`` at a minimum) sampled at ``u[j-1], u[j], u[j+1]``
    (spacings ``h1``, ``h2``, ``h = max(h1, h2)``), the interpolating parabola has curvature
    ``c = 2 (d2 - d1) / (h1 + h2)`` (``d1``, ``d2`` the two divided differences), and as
    ``g[j]`` is the largest sample its peak lies within ``h / 2`` of ``u[j]``, at most
    ``|c| h^2 / 8`` above ``g[j]``. An extremum is refined when

        ``g[j] >= -min(max(|c|, 1) h^2 / 2, ln NEAR_FACTOR)``,

    four times that bound: a peak whose curvature the second difference underestimates up to
    fourfold (a resonance sharper than the grid, its top between two points) is still caught.
    The floor, curvature 1, is that of a double real pole or zero at its corner (a single
    first-order factor bends ``ln |L|`` by at most 1/2): a maximum that the samples show as flat
    is refined if it is within ``h^2 / 2`` of 1 (0.17% at 40 points per decade, 10% in the
    5-per-decade padding). Features narrower still are missed.
    """
    idx, j, is_max = (np.asarray(a) for a in extrema)
    empty = np.zeros(0)
    none = (idx[:0], empty, empty, idx[:0], empty, empty.astype(complex))
    if idx.size == 0:
        return none
    sign = np.where(is_max, 1.0, -1.0)
    ua, uc, ub = u[j - 1], u[j], u[j + 1]
    ev = loops.frequency_response_at
    n = idx.size
    with np.errstate(all="ignore"):
        lv = ev(np.tile(idx, 3), np.exp(np.concatenate([ua, uc, ub])))
        g = sign * np.log(np.abs(lv)).reshape(3, n)
    h1, h2 = uc - ua, ub - uc
    with np.errstate(invalid="ignore"):
        curv = 2.0 * ((g[2] - g[1]) / h2 - (g[1] - g[0]) / h1) / (h1 + h2)
        tol = np.minimum(
            np.maximum(np.abs(curv), 1.0) * np.maximum(h1, h2) ** 2 / 2.0, np.log(NEAR_FACTOR)
        )
        cand = np.flatnonzero((g[1] >= -tol) & (g[1] >= g[0]) & (g[1] >= g[2]))
    if cand.size == 0:
        return none
    idx, sign, ua, uc, ub = idx[cand], sign[cand], ua[cand], uc[cand], ub[cand]
    bound = rows_evaluator(loops, idx)
    flip = sign < 0

    def toward_max(rows: np.ndarray, omega: np.ndarray) -> np.ndarray:
        lv = bound(rows, omega)
        return np.where(flip[rows], 1.0 / lv, lv)  # a minimum of |L| is a maximum of |1/L|

    u_x, v = brent_max(toward_max, _abs_sq, ua, uc, ub)
    with np.errstate(divide="ignore"):
        s = 0.5 * np.log(v)  # the refined extremum's ln |L| (minima: -ln |L|)
    cross = s > TOUCH_TOL
    touch = np.abs(s) <= TOUCH_TOL
    bi = np.concatenate([idx[cross], idx[cross]])
    b_lo = np.concatenate([ua[cross], u_x[cross]])
    b_hi = np.concatenate([u_x[cross], ub[cross]])
    t_i, t_u = idx[touch], u_x[touch]
    with np.errstate(all="ignore"):
        t_l = ev(t_i, np.exp(t_u)) if t_i.size else empty.astype(complex)
    return bi, b_lo, b_hi, t_i, t_u, t_l


def _abs_sq(lv: np.ndarray) -> np.ndarray:
    return lv.real * lv.real + lv.imag * lv.imag
