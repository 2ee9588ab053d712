"""The sensitivity peaks ``Ms = max |S|`` and ``Mt = max |T|`` of the margin engine.

:func:`sensitivity_peaks` starts from the grid peaks that the grid pass
(:func:`~toolkit.margins.grid.scan`) records, adds a local grid around gain crossovers found
beyond the grid, refines each peak by Brent's method (:func:`~toolkit.margins.refine.brent_max`)
in its two neighbouring grid intervals, and compares the result with ``w = 0`` and (continuous
loops) ``w -> inf``. ``S = 1 / (1 + L)`` and ``T = L / (1 + L)``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from toolkit.margins.grid import GridScan
from toolkit.margins.protocol import LoopBatch, RowwiseLoopBatch
from toolkit.margins.refine import brent_max, rows_evaluator

__all__ = ["sensitivity_peaks"]


def sensitivity_peaks(
    loops: LoopBatch,
    u: np.ndarray,
    scan: GridScan,
    ext_i: np.ndarray,
    ext_u: np.ndarray,
    discrete: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Refined Ms (with its frequency) and Mt of every loop, ``w = 0`` and ``w -> inf`` included.

    Loops with a gain crossover beyond the grid also get a local grid (+-3 in ln w) around it.
    A :class:`~toolkit.margins.protocol.RowwiseLoopBatch` that gives the peak objectives
    ``|S|^2`` and ``|T|^2`` directly is refined on those; any other batch on ``L``.

    Parameters
    ----------
    loops : LoopBatch
        The loops of the grid pass.
    u : ndarray
        The grid, ``ln w``.
    scan : GridScan
        The grid pass of ``loops`` on ``exp(u)``.
    ext_i, ext_u : ndarray
        Gain crossovers beyond the grid: loop and ``ln w``.
    discrete : bool
        Discrete loops: the grid ends at the Nyquist frequency (no ``w -> inf`` limit).

    Returns
    -------
    ms, ms_frequency, mt : ndarray, shape (K,)
        ``ms_frequency`` is 0 where the peak is at ``w = 0``, inf where it is the limit.

    Examples
    --------
    >>> from toolkit.margins import TransferFunctionLoops
    >>> from toolkit.margins.grid import scan
    >>> tf = TransferFunctionLoops([2.0], [1.0, 3.0, 2.0, 0.0])     # 2/(s(s+1)(s+2))
    >>> u = np.linspace(np.log(1e-2), np.log(1e2), 161)
    >>> ms, w, mt = sensitivity_peaks(tf, u, scan(tf, np.exp(u), False), np.zeros(0, int),
    ...                               np.zeros(0), False)
    >>> round(float(ms[0]), 4), bool(0.5 < w[0] < 2.0), round(float(mt[0]), 4)  # as margins()
    (2.3123, True, 1.8371)
    """
    k = scan.l0.size
    ev = loops.frequency_response_at
    n_g = u.size
    rows = np.arange(k)
    js, jt = scan.s_peak_index, scan.t_peak_index
    ua_s, uc_s, ub_s = u[np.maximum(js - 1, 0)], u[js], u[np.minimum(js + 1, n_g - 1)]
    ua_t, uc_t, ub_t = u[np.maximum(jt - 1, 0)], u[jt], u[np.minimum(jt + 1, n_g - 1)]
    if ext_i.size:
        loc = np.linspace(-3.0, 3.0, 121)
        ul = ext_u[:, None] + loc
        with np.errstate(all="ignore"):
            lv = ev(np.repeat(ext_i, loc.size), np.exp(ul.ravel())).reshape(ul.shape)
            # near a gain crossover (|L| ~ 1): the refinement's own objectives
            sv = np.nan_to_num(_sensitivity_sq(lv), nan=-np.inf)
            tv = np.nan_to_num(_complementary_sq(lv), nan=-np.inf)
        # the scan's arrays are shared data: the starting points are updated on copies
        for vals, ua, uc, ub, best in (
            (sv, ua_s, uc_s, ub_s, scan.s_peak_sq.copy()),
            (tv, ua_t, uc_t, ub_t, scan.t_peak_sq.copy()),
        ):
            j = vals.argmax(axis=1)
            r = np.arange(ext_i.size)
            win = vals[r, j] > best[ext_i]
            best[ext_i[win]] = vals[r, j][win]
            ua[ext_i[win]] = ul[r, np.maximum(j - 1, 0)][win]
            uc[ext_i[win]] = ul[r, j][win]
            ub[ext_i[win]] = ul[r, np.minimum(j + 1, loc.size - 1)][win]
    fast = loops.rows_peak_objectives(rows) if isinstance(loops, RowwiseLoopBatch) else None
    if fast is not None:  # |S|^2 and |T|^2 straight from the loops' polynomials
        ev_s, ev_t = fast
        obj_s: Callable[[np.ndarray], np.ndarray] = _identity
        obj_t: Callable[[np.ndarray], np.ndarray] = _identity
    else:
        ev_s = ev_t = rows_evaluator(loops, rows)
        obj_s, obj_t = _sensitivity_sq, _complementary_sq
    u_s, s_v = brent_max(ev_s, obj_s, ua_s, uc_s, ub_s)
    _, t_v = brent_max(ev_t, obj_t, ua_t, uc_t, ub_t)
    wms = np.exp(u_s)
    with np.errstate(all="ignore"):
        l0 = scan.l0
        s0 = 1.0 / np.abs(1.0 + l0) ** 2
        t0 = np.abs(l0) ** 2 / np.abs(1.0 + l0) ** 2
        s0 = np.where(np.isfinite(l0), s0, 0.0)
        t0 = np.where(np.isfinite(l0), t0, 1.0)
    cand_s, cand_t, cand_w = [s_v, s0], [t_v, np.nan_to_num(t0)], [wms, np.zeros(k)]
    if not discrete:  # the limit w -> inf, sampled far above the grid
        with np.errstate(all="ignore"):
            lf = ev(rows, np.full(k, np.exp(u[-1]) * 1e6))
            cand_s.append(np.nan_to_num(1.0 / np.abs(1.0 + lf) ** 2))
            cand_t.append(np.nan_to_num(np.abs(lf) ** 2 / np.abs(1.0 + lf) ** 2))
            cand_w.append(np.full(k, np.inf))
    cs = np.stack(cand_s)
    pick = np.argmax(cs, axis=0)
    ms = np.sqrt(cs[pick, rows])
    wms = np.stack(cand_w)[pick, rows]
    return ms, wms, np.sqrt(np.stack(cand_t).max(axis=0))


def _identity(v: np.ndarray) -> np.ndarray:
    return v


# The refinement objectives, on squared magnitudes (no complex abs: it computes a hypot).
def _sensitivity_sq(lv: np.ndarray) -> np.ndarray:
    re, im = lv.real + 1.0, lv.imag
    return 1.0 / (re * re + im * im)


def _complementary_sq(lv: np.ndarray) -> np.ndarray:
    re, im = lv.real, lv.imag
    m2 = re * re + im * im
    return m2 / (m2 + 2.0 * re + 1.0)
