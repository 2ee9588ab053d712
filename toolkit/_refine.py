"""Vectorised bracketed root finding and peak search for :mod:`toolkit.margins` (private).

All brackets of all loops are refined at once: every iteration is one call of
``loops.frequency_response_at`` on the still-active brackets, so Python loops run only over
iterations. The variable is ``u = ln(omega)``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["golden_max", "illinois"]

#: Absolute tolerance in ``u = ln(omega)``, i.e. ~1e-10 relative in omega.
U_TOL = 1e-10
_GOLD = (np.sqrt(5.0) - 1.0) / 2.0

Evaluate = Callable[[np.ndarray, np.ndarray], np.ndarray]


def illinois(
    evaluate: Evaluate,
    f_of_l: Callable[[np.ndarray], np.ndarray],
    idx: np.ndarray,
    ua: np.ndarray,
    ub: np.ndarray,
    max_iter: int = 60,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Roots of ``f(L(idx, e^u))`` in every bracket ``[ua, ub]`` (Illinois, then bisection).

    Returns ``(idx, u, L)`` restricted to the brackets with a confirmed sign change, plus the
    boolean mask of those brackets.

    >>> ev = lambda i, w: w.astype(complex)          # "L(w) = w": |L| = 1 at w = 1
    >>> f = lambda lv: np.log(np.abs(lv))
    >>> i, u, lv, ok = illinois(ev, f, np.array([0]), np.array([-1.0]), np.array([2.0]))
    >>> bool(abs(u[0]) < 1e-10)
    True
    """
    with np.errstate(all="ignore"):
        la, lb = evaluate(idx, np.exp(ua)), evaluate(idx, np.exp(ub))
        fa, fb = f_of_l(la), f_of_l(lb)
    ok = np.isfinite(fa) & np.isfinite(fb) & (np.sign(fa) != np.sign(fb))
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
            lu = evaluate(idx[act], np.exp(u))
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


def golden_max(
    evaluate: Evaluate,
    objective: Callable[[np.ndarray], np.ndarray],
    idx: np.ndarray,
    ua: np.ndarray,
    ub: np.ndarray,
    iters: int = 14,
) -> tuple[np.ndarray, np.ndarray]:
    """Maximise ``objective(L(idx, e^u))`` on every interval ``[ua, ub]``.

    Golden-section search (``iters`` evaluations) followed by one parabolic step through the
    best three points. Returns ``(u, value)``; the ends of the intervals are candidates too.

    >>> ev = lambda i, w: np.log(w) + 0j               # objective peaks at u = 0.3
    >>> u, v = golden_max(ev, lambda lv: -(lv.real - 0.3) ** 2, np.array([0]),
    ...                   np.array([-1.0]), np.array([1.0]))
    >>> bool(abs(u[0] - 0.3) < 1e-8)
    True
    """

    def obj(u: np.ndarray) -> np.ndarray:
        with np.errstate(all="ignore"):
            v = objective(evaluate(idx, np.exp(u)))
        return np.where(np.isnan(v), -np.inf, v)

    a, b = ua.copy(), ub.copy()
    fa_end, fb_end = obj(a), obj(b)
    c, d = b - _GOLD * (b - a), a + _GOLD * (b - a)
    fc, fd = obj(c), obj(d)
    for _ in range(iters):
        left = fc >= fd  # the maximum lies in [a, d]
        a, b = np.where(left, a, c), np.where(left, d, b)
        c_new = np.where(left, b - _GOLD * (b - a), d)
        d_new = np.where(left, c, a + _GOLD * (b - a))
        probe = np.where(left, c_new, d_new)
        fp = obj(probe)
        fc, fd = np.where(left, fp, fd), np.where(left, fc, fp)
        c, d = c_new, d_new
    # one parabolic step through c, d and their midpoint, kept inside [a, b]
    m = 0.5 * (c + d)
    fm = obj(m)
    h = 0.5 * (d - c)
    with np.errstate(all="ignore"):
        den = fc - 2.0 * fm + fd
        step = np.where(den < 0, 0.5 * h * (fc - fd) / den, 0.0)
    up = np.clip(m + np.nan_to_num(step), a, b)
    fup = obj(up)
    cand_u = np.stack([a, b, c, d, m, up, ua, ub])
    cand_f = np.stack([fc * 0 - np.inf, fc * 0 - np.inf, fc, fd, fm, fup, fa_end, fb_end])
    best = np.argmax(cand_f, axis=0)
    cols = np.arange(idx.size)
    return cand_u[best, cols], cand_f[best, cols]
