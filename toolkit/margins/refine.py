"""Vectorised bracketed root finding and peak search for :mod:`toolkit.margins` (private).

All brackets of all loops are refined at once: every iteration is one call of
``loops.frequency_response_at`` on the still-active brackets, so Python loops run only over
iterations. The variable is ``u = ln(omega)``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from toolkit.margins.protocol import Evaluate, LoopBatch, RowwiseLoopBatch

__all__ = ["brent_max", "illinois", "rows_evaluator"]

#: Absolute tolerance in ``u = ln(omega)``, i.e. ~1e-10 relative in omega.
U_TOL = 1e-10
#: The shorter golden-section fraction, 1 - 0.618...
_GOLD_SHORT = (3.0 - np.sqrt(5.0)) / 2.0
#: Relative tolerance in ``u`` of peak locations, about sqrt(machine epsilon): closer than
#: that, a smooth peak's objective differs from its maximum only by rounding.
U_PEAK_TOL = 1.5e-8


def rows_evaluator(loops: LoopBatch, idx: np.ndarray) -> Evaluate:
    """``(rows, omega) -> L`` of loops ``idx[rows]``: the refinement's evaluations.

    A :class:`~toolkit.margins.protocol.RowwiseLoopBatch` (as
    :class:`~toolkit.loops.PIDPlantLoops`) binds the rows once and gathers its data once for
    all iterations; any other batch evaluates ``loops.frequency_response_at(idx[rows], omega)``.

    >>> from toolkit.margins import TransferFunctionLoops
    >>> ev = rows_evaluator(TransferFunctionLoops([[1.0], [2.0]], [[1.0, 0.0]] * 2), np.array([1]))
    >>> complex(ev(np.array([0]), np.array([4.0]))[0])                  # 2/s at w = 4
    -0.5j
    """
    if isinstance(loops, RowwiseLoopBatch):
        return loops.rows_response(idx)
    ev = loops.frequency_response_at
    return lambda rows, omega: ev(idx[rows], omega)


def illinois(
    evaluate_rows: Evaluate,
    f_of_l: Callable[[np.ndarray], np.ndarray],
    idx: np.ndarray,
    ua: np.ndarray,
    ub: np.ndarray,
    max_iter: int = 60,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Roots of ``f(L(idx, e^u))`` in every bracket ``[ua, ub]`` (Illinois, then bisection).

    ``evaluate_rows(rows, omega)`` gives ``L`` of loops ``idx[rows]`` (``rows`` are positions
    ``0..P-1`` in ``idx``), one frequency each. Returns ``(idx, u, L)`` restricted to the
    brackets with a confirmed sign change, plus the boolean mask of those brackets.

    >>> ev = lambda rows, w: w.astype(complex)       # "L(w) = w": |L| = 1 at w = 1
    >>> f = lambda lv: np.log(np.abs(lv))
    >>> i, u, lv, ok = illinois(ev, f, np.array([0]), np.array([-1.0]), np.array([2.0]))
    >>> bool(abs(u[0]) < 1e-10)
    True
    """
    every = np.arange(idx.size)
    with np.errstate(all="ignore"):
        la, lb = evaluate_rows(every, np.exp(ua)), evaluate_rows(every, np.exp(ub))
        fa, fb = f_of_l(la), f_of_l(lb)
    ok = np.isfinite(fa) & np.isfinite(fb) & (np.sign(fa) != np.sign(fb))
    pos = np.flatnonzero(ok)
    idx, a, b, fa, fb, lb = idx[ok], ua[ok], ub[ok], fa[ok], fb[ok], lb[ok]
    u_best, l_best, f_best = b.copy(), lb.copy(), np.abs(fb)
    act = np.flatnonzero((np.abs(b - a) > U_TOL) & (fb != 0))
    for it in range(max_iter):
        if act.size == 0:
            break
        aa, bb, ffa, ffb = a[act], b[act], fa[act], fb[act]
        with np.errstate(all="ignore"):
            u = bb - ffb * (bb - aa) / (ffb - ffa)
        mid = 0.5 * (aa + bb)
        inside = (u - np.minimum(aa, bb)) * (np.maximum(aa, bb) - u) > 0
        u = np.where(inside & (it < max_iter // 2), u, mid)
        with np.errstate(all="ignore"):
            lu = evaluate_rows(pos[act], np.exp(u))
            fu = f_of_l(lu)
        fu = np.where(np.isfinite(fu), fu, np.sign(ffb))  # a pole: step away from it
        better = np.abs(fu) < f_best[act]
        u_best[act[better]], l_best[act[better]] = u[better], lu[better]
        f_best[act[better]] = np.abs(fu[better])
        same = np.sign(fu) == np.sign(ffb)
        a[act] = np.where(same, aa, bb)
        fa[act] = np.where(same, 0.5 * ffa, ffb)
        b[act], fb[act] = u, fu
        keep = (np.abs(b[act] - a[act]) > U_TOL) & (fu != 0)
        act = act[keep]
    return idx, u_best, l_best, ok


def brent_max(
    evaluate_rows: Evaluate,
    objective: Callable[[np.ndarray], np.ndarray],
    ua: np.ndarray,
    uc: np.ndarray,
    ub: np.ndarray,
    max_iter: int = 100,
) -> tuple[np.ndarray, np.ndarray]:
    """Maximise ``objective(L)`` on every interval ``[ua, ub]``, from its best point ``uc``.

    ``evaluate_rows(rows, omega)`` gives ``L`` of the listed rows (positions ``0..P-1``) at one
    frequency each. Brent's method (parabolic interpolation through the three best points, a
    golden-section step whenever the parabola is not trusted) runs on all rows at once, and
    each row stops when its peak is located to ``U_PEAK_TOL`` relative in ``u = ln w``: a
    smooth peak takes about eight evaluations, a sharp resonance (|S| in the thousands) a few
    dozen, where a fixed number of golden-section steps would stop short. ``uc`` must be the
    best of the three grid points ``ua <= uc <= ub``. Returns ``(u, value)``.

    >>> ev = lambda rows, w: np.log(w) + 0j               # objective peaks at u = 0.3
    >>> u, v = brent_max(ev, lambda lv: -(lv.real - 0.3) ** 2,
    ...                  np.array([-1.0]), np.array([0.0]), np.array([1.0]))
    >>> bool(abs(u[0] - 0.3) < 1e-6)
    True
    """

    def neg(rows: np.ndarray, u: np.ndarray) -> np.ndarray:
        with np.errstate(all="ignore"):
            v = objective(evaluate_rows(rows, np.exp(u)))
        return np.where(np.isnan(v), np.inf, -v)  # Brent minimises

    a, b = np.minimum(ua, ub).astype(float), np.maximum(ua, ub).astype(float)
    x = np.clip(uc, a, b).astype(float)
    act = np.arange(x.size)
    fx = neg(act, x)
    w, v, fw, fv = x.copy(), x.copy(), fx.copy(), fx.copy()
    d, e = np.zeros_like(x), np.zeros_like(x)
    n_rows = x.size
    for _ in range(max_iter):
        # while every row is active, whole-array views instead of gathers and scatters
        sel = slice(None) if act.size == n_rows else act
        xa, wa, va, aa, ba = x[sel], w[sel], v[sel], a[sel], b[sel]
        fxa, fwa, fva = fx[sel], fw[sel], fv[sel]
        xm = 0.5 * (aa + ba)
        tol1 = U_PEAK_TOL * np.abs(xa) + 1e-10
        keep = np.abs(xa - xm) > 2.0 * tol1 - 0.5 * (ba - aa)
        if not keep.all():
            act, xa, wa, va, aa, ba, xm, tol1 = (
                t[keep] for t in (act, xa, wa, va, aa, ba, xm, tol1)
            )
            fxa, fwa, fva = fxa[keep], fwa[keep], fva[keep]
            sel = act
        if act.size == 0:
            break
        da, ea = d[sel], e[sel]
        # the parabola through x, w, v: a step p / q from x (nan where a point sits on a
        # pole, f = inf: every comparison fails and the step is golden)
        with np.errstate(all="ignore"):
            r = (xa - wa) * (fxa - fva)
            q = (xa - va) * (fxa - fwa)
            p = (xa - va) * q - (xa - wa) * r
            q = 2.0 * (q - r)
            p = np.where(q > 0, -p, p)
            q = np.abs(q)
            para = (
                (np.abs(ea) > tol1)
                & (np.abs(p) < np.abs(0.5 * q * ea))
                & (p > q * (aa - xa))
                & (p < q * (ba - xa))
            )
            d_para = np.where(para, p / np.where(para, q, 1.0), 0.0)
        near_end = ((xa + d_para - aa) < 2.0 * tol1) | ((ba - xa - d_para) < 2.0 * tol1)
        d_para = np.where(near_end, np.where(xm >= xa, tol1, -tol1), d_para)
        e_gold = np.where(xa >= xm, aa - xa, ba - xa)
        e[sel] = np.where(para, da, e_gold)
        d_new = np.where(para, d_para, _GOLD_SHORT * e_gold)
        d[sel] = d_new
        un = xa + np.where(np.abs(d_new) >= tol1, d_new, np.where(d_new >= 0, tol1, -tol1))
        fu = neg(act, un)
        better = fu <= fxa
        right = un >= xa
        a[sel] = np.where(better, np.where(right, xa, aa), np.where(right, aa, un))
        b[sel] = np.where(better, np.where(right, ba, xa), np.where(right, un, ba))
        to_w = ~better & ((fu <= fwa) | (wa == xa))
        to_v = ~better & ~to_w & ((fu <= fva) | (va == xa) | (va == wa))
        v[sel] = np.where(better | to_w, wa, np.where(to_v, un, va))
        fv[sel] = np.where(better | to_w, fwa, np.where(to_v, fu, fva))
        w[sel] = np.where(better, xa, np.where(to_w, un, wa))
        fw[sel] = np.where(better, fxa, np.where(to_w, fu, fwa))
        x[sel] = np.where(better, un, xa)
        fx[sel] = np.where(better, fu, fxa)
    return x, -fx
