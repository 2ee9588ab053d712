"""The grid pass of the margin engine: crossing brackets and grid peaks, in bounded memory.

:func:`scan` walks a log-spaced frequency grid in cache-sized blocks and returns, for every
loop of a :class:`~toolkit.margins.LoopBatch`, the grid intervals where ``|L|`` crosses 1
(gain crossovers) and where ``L`` crosses the negative real axis (phase crossovers), the grid
peaks of ``|S|`` and ``|T|`` and the end values; :func:`extension_brackets` predicts gain
crossovers beyond the ends of the grid from the end slopes of ``ln |L|``. The crossings are
then refined by :mod:`toolkit.margins.refine`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, cast

import numpy as np

from toolkit.margins.protocol import FactoredLoopBatch, LoopBatch

__all__ = ["GridScan", "extension_brackets", "log_grid", "scan", "scan_factored"]

#: Grid block size: frequency_response is asked for ``max(b, 2**17 // K)`` frequencies at a
#: time (b = 2 for frequency-major results, else 16), so a block holds ``max(b K, 2**17)``
#: complex values (1.8 MiB, or 15 MiB for loop-major results, at K = 60,000).
_BLOCK_ELEMS = 2**17
_MIN_BLOCK = 16
#: Gain and phase crossings beyond the end of the grid are searched this many times (x e^3).
_EXTEND_STEPS = 6
#: Interior extrema of ``|L|`` are kept for the hidden-crossover search (see
#: :func:`~toolkit.margins.hidden.hidden_crossovers`) when their grid value is within this
#: factor of 1
#: on the near side (a maximum below 1, a minimum above): the cap of its tolerance.
NEAR_FACTOR = 2.0


@dataclass(frozen=True)
class GridScan:
    """The grid pass's result for ``K`` loops on a grid of ``G`` frequencies.

    Brackets are ``(loop, j)`` pairs of index arrays: a change between grid points ``j`` and
    ``j + 1`` of that loop. The arrays are the engine's working data: read them, do not write.

    Attributes
    ----------
    gain_brackets : (ndarray, ndarray)
        ``|L| - 1`` changes sign (a gain crossover).
    phase_brackets : (ndarray, ndarray)
        ``L`` crosses the negative real axis (a phase crossover; discrete loops: not in the
        last interval, whose end ``L(-1)`` is checked apart, see ``l_nyquist``).
    extrema : (ndarray, ndarray, ndarray)
        ``(loop, j, is_max)``: interior grid extrema of ``|L|`` near 1 on the near side (see
        :func:`~toolkit.margins.hidden.hidden_crossovers`).
    s_peak_index, t_peak_index : ndarray of int, shape (K,)
        Grid index of each loop's largest ``|S|`` and ``|T|`` (lowest frequency on ties).
    s_peak_sq, t_peak_sq : ndarray, shape (K,)
        ``|S|^2`` and ``|T|^2`` there.
    edge_log_mag : Mapping[int, ndarray]
        ``ln |L|`` of every loop at the grid points ``0, 1, G - 2, G - 1`` (the end slopes).
    l0 : ndarray, shape (K,)
        ``L`` at ``w = 0`` (inf or nan at a pole).
    l_nyquist : ndarray or None
        Discrete loops: ``L`` at the last grid point, the Nyquist frequency; else None.

    Examples
    --------
    >>> from toolkit.margins import TransferFunctionLoops
    >>> w = np.logspace(-2, 2, 81)
    >>> g = scan(TransferFunctionLoops([4.0], [1.0, 0.0]), w, False)   # L = 4/s
    >>> float(w[g.gain_brackets[1][0]]) <= 4.0 <= float(w[g.gain_brackets[1][0] + 1])
    True
    """

    gain_brackets: tuple[np.ndarray, np.ndarray]
    phase_brackets: tuple[np.ndarray, np.ndarray]
    extrema: tuple[np.ndarray, np.ndarray, np.ndarray]
    s_peak_index: np.ndarray
    t_peak_index: np.ndarray
    s_peak_sq: np.ndarray
    t_peak_sq: np.ndarray
    edge_log_mag: Mapping[int, np.ndarray]
    l0: np.ndarray
    l_nyquist: np.ndarray | None


def log_grid(w_lo: float, w_hi: float, top: float, per_decade: int, discrete: bool) -> np.ndarray:
    """``ln w`` grid: ``per_decade`` points per decade over the band ``[w_lo, w_hi]``.

    The two decades of padding beyond the band (below ``w_lo``; above ``w_hi`` for continuous
    loops) hold no pole or zero, so the response there is a smooth approach to its power-law
    asymptote: an eighth of the density (5 per decade by default) brackets its crossings and
    peaks alike. Discrete loops keep the full density up to Nyquist, where the delay and the
    sampling fold the phase.
    """
    bottom = min(w_lo / 100.0, top / 100.0)
    pad = max(per_decade // 8, 2)
    band_lo = min(max(w_lo, bottom), top)
    band_hi = top if discrete else min(max(w_hi, band_lo), top)
    edges = [bottom, band_lo, band_hi, top]
    dens = [pad, per_decade, pad]
    parts = []
    for (a, b), d in zip(itertools.pairwise(edges), dens, strict=True):
        if b <= a:
            continue
        n = max(math.ceil(math.log10(b / a) * d), 1)
        parts.append(np.linspace(math.log(a), math.log(b), n + 1)[:-1])
    parts.append(np.array([math.log(top)]))
    u = np.concatenate(parts)
    if u.size < 5:  # a degenerate band: a plain grid of at least 5 points
        u = np.linspace(math.log(bottom), math.log(top), 5)
    return u


def scan(loops: LoopBatch, w: np.ndarray, discrete: bool) -> GridScan:
    """One pass over the grid: crossing brackets, grid peaks of |S| and |T|, end values.

    Only ``loops.shape`` and ``loops.frequency_response`` are used. Works on ``h.T``
    (frequency-major); an implementation returning ``(K, G)`` as the transpose of a
    C-contiguous ``(G, K)`` array (as :class:`~toolkit.margins.TransferFunctionLoops` does) is
    fastest. Loops that factorise as ``L = C_n P_m`` (a
    :class:`~toolkit.margins.protocol.FactoredLoopBatch`, as
    :class:`~toolkit.loops.PIDPlantLoops`) take :func:`scan_factored`.

    Examples
    --------
    >>> from toolkit.margins import TransferFunctionLoops
    >>> g = scan(TransferFunctionLoops([2.0], [1.0, 3.0, 2.0, 0.0]), np.logspace(-2, 2, 81), False)
    >>> g.gain_brackets[0].size, g.phase_brackets[0].size   # 2/(s(s+1)(s+2)): one of each
    (1, 1)
    """
    with np.errstate(all="ignore"):
        l0 = loops.frequency_response(np.zeros(1))[:, 0]
    if isinstance(loops, FactoredLoopBatch):
        return scan_factored(*loops.frequency_response_factors(w), discrete, l0)
    n_g = w.size
    k = max(math.prod(loops.shape), 1)
    # frequency-major results (h.T C-contiguous) run fastest in small cache-sized blocks;
    # loop-major ones need longer rows to keep numpy's inner loops long.
    probe = loops.frequency_response(w[:2])
    blk = _BLOCK_ELEMS // k
    blk = max(2 if probe.T.flags.c_contiguous else _MIN_BLOCK, blk)
    brackets = _Brackets()
    prev = prev_m2 = None
    # set by the first block; Any as numpy's stubs cannot follow the None-then-array pattern
    best_s = best_t = arg_s = arg_t = lnyq = cast(Any, None)
    edge: dict[int, np.ndarray] = {}
    for j0 in range(0, n_g, blk):
        ht = loops.frequency_response(w[j0 : j0 + blk]).T  # (c, K)
        hr, hi = ht.real, ht.imag
        m2 = hr * hr
        m2 += hi * hi
        s2 = hr + 1.0
        s2 *= s2
        s2 += hi * hi
        with np.errstate(divide="ignore", invalid="ignore"):
            t2 = m2 / s2
        # one code per point: bit 0 |L| > 1, bit 1 Im L > 0, bit 2 Re L < 0, bit 3 |L| rises
        code = np.empty((ht.shape[0] + 1, k), dtype=np.uint8)
        code[0] = prev if prev is not None else 0
        body = code[1:]
        np.greater(m2, 1.0, out=body.view(bool))
        body |= np.left_shift(np.greater(hi, 0.0).view(np.uint8), 1)
        body |= np.left_shift(np.less(hr, 0.0).view(np.uint8), 2)
        body |= np.left_shift(_rising(m2, prev_m2).view(np.uint8), 3)
        first = 0 if prev is not None else 1
        flip = code[1 + first :] ^ code[first:-1]
        c, r = np.nonzero(flip)
        fc = flip[c, r]
        ca, cb = code[first:-1][c, r], code[1 + first :][c, r]
        g = (fc & 1).astype(bool)
        ph = ((fc & 2) != 0) & (((ca | cb) & 4) != 0)
        brackets.add(r, c + j0 - 1 + first, g, ph, discrete and j0 + blk >= n_g, n_g)
        ext = (fc & 8) != 0
        brackets.add_extrema(r[ext], c[ext], j0, first, (ca[ext] & 8) != 0, m2, prev_m2)
        prev, prev_m2 = code[-1].copy(), m2[-1].copy()
        # grid peaks of |S| (min |1 + L|^2) and |T| within the block, then across blocks;
        # strict comparisons keep the first (lowest-frequency) point on ties.
        cols = np.arange(k)
        i_s = np.argmin(s2, axis=0)
        i_t = np.argmax(np.where(np.isnan(t2), -np.inf, t2), axis=0)
        v_s, v_t = s2[i_s, cols], t2[i_t, cols]
        if best_s is None:
            best_s, best_t, arg_s, arg_t = v_s, v_t, i_s + j0, i_t + j0
        else:
            us, ut = v_s < best_s, v_t > best_t
            np.copyto(best_s, v_s, where=us)
            np.copyto(arg_s, i_s + j0, where=us)
            np.copyto(best_t, v_t, where=ut)
            np.copyto(arg_t, i_t + j0, where=ut)
        _record_edges(edge, m2, j0, j0 + ht.shape[0], n_g)
        if discrete and j0 + blk >= n_g:
            lnyq = ht[-1].copy()
    return brackets.result(arg_s, arg_t, 1.0 / best_s, best_t, edge, l0, lnyq)


def scan_factored(c: np.ndarray, p: np.ndarray, discrete: bool, l0: np.ndarray) -> GridScan:
    """:func:`scan` for loops ``L[n * M + m] = c[n] p[m]`` given on the grid as factors.

    ``c`` is ``(N, G)`` and ``p`` ``(M, G)`` complex, ``l0`` the ``(N*M,)`` loop values at
    ``w = 0``. Each factor's squared magnitude, real and imaginary parts and quadrant angle
    are computed once (``(N + M) G`` work), so that each grid point of each loop costs a few
    real operations: ``|L|^2 = |c|^2 |p|^2``, ``Re L``, and the quadrant of ``L`` from the sum
    of the factors' angles (which carries the signs of ``Re L`` and ``Im L``). The brackets
    and peaks are those of :func:`scan` on ``c[n] p[m]`` up to rounding at exact ties.

    Examples
    --------
    >>> w = np.logspace(-1, 1, 41)
    >>> c, p = np.array([2.0 + 0j]) * np.ones((1, 41)), 1.0 / (1j * w[None, :])   # L = 2/(jw)
    >>> g = scan_factored(c, p, False, np.array([np.inf + 0j]))
    >>> float(w[g.gain_brackets[1][0]]) <= 2.0 <= float(w[g.gain_brackets[1][0] + 1])
    True
    """
    n_c, n_g = c.shape
    n_p = p.shape[0]
    k = n_c * n_p
    # frequency-major factor tables, (G, N) and (G, M)
    ct, pt = np.ascontiguousarray(c.T), np.ascontiguousarray(p.T)
    with np.errstate(all="ignore"):
        mc, mp = np.abs(ct) ** 2, np.abs(pt) ** 2
        cr, ci, pr, pi_ = ct.real.copy(), ct.imag.copy(), pt.real.copy(), pt.imag.copy()
        cr2, ci2 = 2.0 * cr, 2.0 * ci
        # 2 angle / pi + 4 lies in (2, 6]: the integer part of a sum of two is 0..8 (mod 4
        # the quadrant of L), found by truncation without a floor.
        qc = np.angle(ct) * (2.0 / math.pi) + 4.0
        qp = np.angle(pt) * (2.0 / math.pi)
    blk = max(2, _BLOCK_ELEMS // max(k, 1))
    brackets = _Brackets()
    prev = prev_m2 = None
    edge: dict[int, np.ndarray] = {}
    starts = range(0, n_g, blk)
    blk_s, blk_t = np.empty((len(starts), k)), np.empty((len(starts), k))
    for b, j0 in enumerate(starts):
        j1 = min(j0 + blk, n_g)
        g = j1 - j0
        with np.errstate(all="ignore"):
            m2 = (mc[j0:j1, :, None] * mp[j0:j1, None, :]).reshape(g, k)
            # |1 + L|^2 = 1 + 2 Re L + |L|^2, with 2 Re L from the doubled C tables
            s2 = (cr2[j0:j1, :, None] * pr[j0:j1, None, :]).reshape(g, k)
            s2 -= (ci2[j0:j1, :, None] * pi_[j0:j1, None, :]).reshape(g, k)
            s2 += m2
            s2 += 1.0
            t2 = m2 / s2
            quad = (qc[j0:j1, :, None] + qp[j0:j1, None, :]).reshape(g, k)
            np.add(quad, 16.0, out=quad, where=m2 > 1.0)  # bit 4: |L| > 1
            np.add(quad, 32.0, out=quad, where=_rising(m2, prev_m2))  # bit 5: |L| rises
        # one code per point: the quadrant index (bits 0-3, 0..8, i.e. the quadrant mod 4),
        # |L| > 1 (bit 4) and |L| rising (bit 5); a change of code is classified sparsely below
        code = np.empty((g + 1, k), dtype=np.uint8)
        code[0] = prev if prev is not None else 0
        body = code[1:]
        np.copyto(body, quad, casting="unsafe")  # truncation = floor: quad > 0
        first = 0 if prev is not None else 1
        # a boolean mask: numpy's nonzero counts and fills bools fastest
        fr, fk = np.nonzero(code[1 + first :] != code[first:-1])
        ca, cb = code[first:-1][fr, fk], code[1 + first :][fr, fk]
        qa, qb = ca & 3, cb & 3
        gm = ((ca ^ cb) & 16) != 0
        # a crossing of the negative real axis: Im L (quadrants 0, 1 positive) changes sign
        # with Re L < 0 (quadrants 1, 2) at either end, as in scan
        ph = ((qa < 2) != (qb < 2)) & ((qa == 1) | (qa == 2) | (qb == 1) | (qb == 2))
        brackets.add(fk, fr + j0 - 1 + first, gm, ph, discrete and j1 >= n_g, n_g)
        ext = ((ca ^ cb) & 32) != 0
        brackets.add_extrema(fk[ext], fr[ext], j0, first, (ca[ext] & 32) != 0, m2, prev_m2)
        prev, prev_m2 = code[-1].copy(), m2[-1].copy()
        # per-block peak values only (contiguous reductions); the grid index is recovered
        # below inside each loop's best block
        np.fmin.reduce(s2, axis=0, out=blk_s[b])
        np.fmax.reduce(t2, axis=0, out=blk_t[b])  # fmax: a nan never wins
        _record_edges(edge, m2, j0, j1, n_g)
    arg_s, best_s = _block_peak(blk_s, blk, n_g, n_p, mc, mp, cr, ci, pr, pi_, "s")
    arg_t, best_t = _block_peak(blk_t, blk, n_g, n_p, mc, mp, cr, ci, pr, pi_, "t")
    lnyq = (ct[-1][:, None] * pt[-1][None, :]).ravel() if discrete else None
    return brackets.result(arg_s, arg_t, 1.0 / best_s, best_t, edge, l0, lnyq)


class _Brackets:
    """The crossing brackets of a grid pass, collected block by block."""

    def __init__(self) -> None:
        self.parts: dict[str, list[np.ndarray]] = {
            k: [] for k in ("gr", "gc", "pr", "pc", "er", "ec", "em")
        }

    def add(
        self,
        loop: np.ndarray,
        left: np.ndarray,
        gain: np.ndarray,
        phase: np.ndarray,
        last_discrete_block: bool,
        n_g: int,
    ) -> None:
        """Changes at grid interval ``left`` of ``loop``: gain (``|L| = 1``) or phase ones."""
        if last_discrete_block:
            phase = phase & (left < n_g - 2)  # Im L(-1) = 0: Nyquist is checked explicitly
        for key, mask in (("g", gain), ("p", phase)):
            self.parts[key + "r"].append(loop[mask])
            self.parts[key + "c"].append(left[mask])

    def add_extrema(
        self,
        loop: np.ndarray,
        pair: np.ndarray,
        j0: int,
        first: int,
        is_max: np.ndarray,
        m2: np.ndarray,
        prev_m2: np.ndarray | None,
    ) -> None:
        """Grid extrema of ``|L|^2`` (the left point of a change of the rising bit), near 1.

        ``pair`` indexes the block's pairs of consecutive points as in :meth:`add`; the left
        point is row ``pair + first - 1`` of the block ``m2`` (row -1: ``prev_m2``). Kept: the
        interior maxima with ``1 / NEAR_FACTOR**2 <= |L|^2 <= 1`` and the minima with
        ``1 <= |L|^2 <= NEAR_FACTOR**2``, whose neighbours are all on the same side of 1.
        """
        row = pair + (first - 1)
        with np.errstate(invalid="ignore"):
            v = m2[np.maximum(row, 0), loop]
            if prev_m2 is not None:
                v = np.where(row < 0, prev_m2[loop], v)
            lim = NEAR_FACTOR * NEAR_FACTOR
            near = np.where(is_max, (v <= 1.0) & (v * lim >= 1.0), (v >= 1.0) & (v <= lim))
        keep = near & (row + j0 >= 1)
        self.parts["er"].append(loop[keep])
        self.parts["ec"].append(row[keep] + j0)
        self.parts["em"].append(is_max[keep])

    def result(
        self,
        arg_s: np.ndarray,
        arg_t: np.ndarray,
        best_s: np.ndarray,
        best_t: np.ndarray,
        edge: dict[int, np.ndarray],
        l0: np.ndarray,
        lnyq: np.ndarray | None,
    ) -> GridScan:
        """The grid pass's output (see :class:`GridScan`)."""
        cat = {k: np.concatenate(v) for k, v in self.parts.items()}
        return GridScan(
            gain_brackets=(cat["gr"], cat["gc"]),
            phase_brackets=(cat["pr"], cat["pc"]),
            extrema=(cat["er"], cat["ec"], cat["em"]),
            s_peak_index=arg_s,
            t_peak_index=arg_t,
            s_peak_sq=best_s,
            t_peak_sq=best_t,
            edge_log_mag=MappingProxyType(edge),
            l0=l0,
            l_nyquist=lnyq,
        )


def _rising(m2: np.ndarray, prev_m2: np.ndarray | None) -> np.ndarray:
    """``|L|^2`` above its value at the previous grid point (the block's first row: the last
    of the previous block; False at the grid's first point). A change of this bit between
    consecutive points marks a grid extremum at the left one."""
    out = np.empty(m2.shape, dtype=bool)
    np.greater(m2[1:], m2[:-1], out=out[1:])
    if prev_m2 is None:
        out[0] = False
    else:
        np.greater(m2[0], prev_m2, out=out[0])
    return out


def _record_edges(edge: dict[int, np.ndarray], m2: np.ndarray, j0: int, j1: int, n_g: int) -> None:
    """``ln |L|`` at the first two and last two grid points (the end slopes), from a block."""
    for e in (0, 1, n_g - 2, n_g - 1):
        if j0 <= e < j1:
            with np.errstate(divide="ignore"):
                edge[e] = 0.5 * np.log(m2[e - j0])


def _block_peak(
    blk_v: np.ndarray,
    blk: int,
    n_g: int,
    n_p: int,
    mc: np.ndarray,
    mp: np.ndarray,
    cr: np.ndarray,
    ci: np.ndarray,
    pr: np.ndarray,
    pi_: np.ndarray,
    which: str,
) -> tuple[np.ndarray, np.ndarray]:
    """Grid index and value of each loop's minimum |1 + L|^2 (``"s"``) or maximum |T|^2 (``"t"``).

    ``blk_v`` holds the per-block extreme of every loop; the first best block is searched again
    point by point (first point on ties), which is :func:`scan`'s lowest-frequency tie rule.
    """
    k = blk_v.shape[1]
    if which == "s":
        b = np.argmin(np.where(np.isnan(blk_v), np.inf, blk_v), axis=0)
    else:
        b = np.argmax(np.where(np.isnan(blk_v), -np.inf, blk_v), axis=0)
    j = b[:, None] * blk + np.arange(blk)[None, :]  # (K, blk) grid points of the best block
    inside = j < n_g
    j = np.minimum(j, n_g - 1)
    n, m = np.divmod(np.arange(k), n_p)
    # flat indices into the (G, N) and (G, M) factor tables
    jc, jp = j * mc.shape[1] + n[:, None], j * n_p + m[:, None]
    with np.errstate(all="ignore"):
        m2 = mc.take(jc) * mp.take(jp)
        hr = cr.take(jc) * pr.take(jp) - ci.take(jc) * pi_.take(jp)
        s2 = hr * 2.0 + m2 + 1.0
        v = s2 if which == "s" else m2 / s2
    if which == "s":
        v = np.where(inside & ~np.isnan(v), v, np.inf)
        i = np.argmin(v, axis=1)
    else:
        v = np.where(inside & ~np.isnan(v), v, -np.inf)
        i = np.argmax(v, axis=1)
    rows = np.arange(k)
    return j[rows, i], v[rows, i]


def extension_brackets(
    ev: Callable[[np.ndarray, np.ndarray], np.ndarray],
    u: np.ndarray,
    edge: Mapping[int, np.ndarray],
    discrete: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Brackets for gain crossovers beyond the grid, predicted from the end slopes of ln|L|.

    ``ev`` is ``loops.frequency_response_at``, ``edge`` the scan's
    :attr:`GridScan.edge_log_mag`; each predicted crossover is pushed outwards (in steps of
    ``e^3``, up to ``_EXTEND_STEPS`` times) until ``|L| - 1`` changes sign. Returns the loop
    and the bracket ``[ua, ub]`` in ``ln w`` of each.

    Examples
    --------
    >>> from toolkit.margins import TransferFunctionLoops
    >>> tf = TransferFunctionLoops([400.0], [1.0, 0.0])             # L = 400/s: w_c = 400
    >>> u = np.log(np.logspace(-1, 1, 41))
    >>> g = scan(tf, np.exp(u), False)
    >>> i, ua, ub = extension_brackets(tf.frequency_response_at, u, g.edge_log_mag, False)
    >>> bool(np.exp(ua[0]) <= 400.0 <= np.exp(ub[0]))
    True
    """
    n_g = u.size
    out_i, out_a, out_b = [], [], []
    ends = [(0, 1, -1.0)] + ([] if discrete else [(n_g - 1, n_g - 2, 1.0)])
    for e, e2, direction in ends:
        l_e, l_2 = edge[e], edge[e2]
        with np.errstate(all="ignore"):
            slope = (l_e - l_2) / (u[e] - u[e2])  # d ln|L| / d ln w at that end
            cross = -l_e / slope  # predicted distance (in u) to |L| = 1
        idx = np.flatnonzero(np.isfinite(cross) & (np.abs(slope) > 0.5) & (cross * direction > 0))
        if idx.size == 0:
            continue
        far = u[e] + cross[idx] + direction * 1.0
        for _ in range(_EXTEND_STEPS):
            with np.errstate(all="ignore"):
                f_far = np.log(np.abs(ev(idx, np.exp(far))))
            fine = np.sign(f_far) != np.sign(l_e[idx])
            if fine.all():
                break
            far = np.where(fine, far, far + direction * 3.0)
        a, b = (far, np.full(idx.size, u[e])) if direction < 0 else (np.full(idx.size, u[e]), far)
        out_i.append(idx)
        out_a.append(a)
        out_b.append(b)
    if not out_i:
        z = np.zeros(0)
        return z.astype(np.intp), z, z
    return np.concatenate(out_i), np.concatenate(out_a), np.concatenate(out_b)
