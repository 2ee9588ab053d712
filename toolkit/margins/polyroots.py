"""Vectorised polynomial helpers for :mod:`toolkit.margins` (private).

Every function works on a batch of real coefficient rows ``(K, m)``, highest power first, where
rows may carry leading zeros (lower degree). Python loops run only over the distinct degrees
present in the batch or over the steps of a recursion, never over the rows.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

__all__ = [
    "batched_roots",
    "complex_ratio",
    "deflate_origin",
    "horner_complex",
    "horner_jw",
    "hurwitz_stable",
    "modulus_bounds",
    "origin_order",
    "row_degrees",
    "schur_stable",
]

# A Routh first-column entry (or 1 - |reflection coefficient| in Schur-Cohn) smaller than this,
# relative to its row, is treated as numerically degenerate and decided by eigenvalues instead.
_DEGENERATE_TOL = 1e-9


def row_degrees(coef: np.ndarray) -> np.ndarray:
    """Degree of every row of ``coef`` (``-1`` for an all-zero row).

    >>> row_degrees(np.array([[0.0, 1.0, 2.0], [3.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    array([ 1,  2, -1])
    """
    nonzero = coef != 0
    deg = coef.shape[1] - 1 - np.argmax(nonzero, axis=1)
    deg[~nonzero.any(axis=1)] = -1
    return deg


def batched_roots(coef: np.ndarray) -> np.ndarray:
    """Roots of every row, ``(K, m - 1)`` complex, nan-padded for lower-degree rows.

    One stacked companion-matrix eigenvalue call per distinct degree (LAPACK ``geev`` balances).

    >>> np.sort_complex(batched_roots(np.array([[1.0, 3.0, 2.0]]))[0])
    array([-2.+0.j, -1.+0.j])
    """
    k_rows, m = coef.shape
    out = np.full((k_rows, max(m - 1, 0)), np.nan + 0j)
    deg = row_degrees(coef)
    for d in np.unique(deg):
        if d <= 0:
            continue
        rows = np.flatnonzero(deg == d)
        c = coef[rows, m - 1 - d :]
        comp = np.zeros((rows.size, d, d))
        comp[:, 0, :] = -c[:, 1:] / c[:, :1]
        if d > 1:
            comp[:, np.arange(1, d), np.arange(d - 1)] = 1.0
        out[rows, :d] = np.linalg.eigvals(comp)
    return out


def _eig_decide(coef: np.ndarray, discrete: bool) -> np.ndarray:
    roots = batched_roots(coef)
    with np.errstate(invalid="ignore"):
        inside = np.abs(roots) < 1.0 if discrete else roots.real < 0.0
    return np.asarray(np.where(np.isnan(roots), True, inside).all(axis=1))


def _left_aligned_groups(coef: np.ndarray) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    deg = row_degrees(coef)
    m = coef.shape[1]
    for d in np.unique(deg):
        rows = np.flatnonzero(deg == d)
        yield int(d), rows, coef[rows, m - 1 - d :] if d >= 0 else coef[rows]


def hurwitz_stable(coef: np.ndarray) -> np.ndarray:
    """Routh-Hurwitz test: all roots of every row strictly in the open left half plane.

    Each row is first rescaled (``s -> sigma s`` with ``sigma = |a_n / a_0|^(1/n)``), then the
    Routh array is built for all rows of one degree at once; rows where a first-column entry is
    numerically zero are decided by eigenvalues.

    >>> hurwitz_stable(np.array([[1.0, 3.0, 3.0, 1.0], [1.0, 1.0, 1.0, 2.0]]))
    array([ True, False])
    """
    out = np.zeros(coef.shape[0], dtype=bool)
    for d, rows, a in _left_aligned_groups(coef):
        if d < 0:
            continue  # identically zero: not stable
        if d == 0:
            out[rows] = True
            continue
        a = a * np.sign(a[:, :1])
        ok = (a > 0).all(axis=1)  # necessary condition; decisive when violated
        if d == 1:
            out[rows] = ok
            continue
        with np.errstate(all="ignore"):
            sigma = (a[:, -1] / a[:, 0]) ** (1.0 / d)
            sigma = np.where(ok & np.isfinite(sigma) & (sigma > 0), sigma, 1.0)
            a = a * sigma[:, None] ** -np.arange(d + 1)  # coefficient k scaled by sigma^-k
            a /= np.abs(a).max(axis=1, keepdims=True)
        width = d // 2 + 2
        row_a = np.zeros((rows.size, width))
        row_b = np.zeros((rows.size, width))
        row_a[:, : (d + 2) // 2] = a[:, 0::2]
        row_b[:, : (d + 1) // 2] = a[:, 1::2]
        degenerate = np.zeros(rows.size, dtype=bool)
        for _ in range(d - 1):
            b0 = row_b[:, 0]
            bad = ok & ~degenerate & (b0 <= _DEGENERATE_TOL)
            degenerate |= bad & (b0 > -_DEGENERATE_TOL)
            ok &= ~(bad & ~degenerate)
            b0 = np.where(b0 > _DEGENERATE_TOL, b0, 1.0)
            row_c = np.zeros_like(row_a)
            row_c[:, :-1] = row_a[:, 1:] - (row_a[:, :1] / b0[:, None]) * row_b[:, 1:]
            scale = np.abs(row_c).max(axis=1, keepdims=True)
            row_c /= np.where(scale > 0, scale, 1.0)
            row_a, row_b = row_b, row_c
        last = row_b[:, 0]
        degenerate |= ok & ~degenerate & (np.abs(last) <= _DEGENERATE_TOL)
        ok &= degenerate | (last > 0)
        res = ok & ~degenerate
        if degenerate.any():
            res[degenerate] = _eig_decide(a[degenerate], discrete=False)
        out[rows] = res
    return out


def schur_stable(coef: np.ndarray) -> np.ndarray:
    """Schur-Cohn test: all roots of every row strictly inside the unit circle.

    The reflection-coefficient recursion ``p <- (p - k p*) / z``, ``k = a_n / a_0``, runs for all
    rows of one degree at once; stable iff every ``|k| < 1``. Rows with ``|k|`` within 1e-9 of 1
    are decided by eigenvalues.

    >>> schur_stable(np.array([[0.0, 1.0, -0.5], [1.0, 0.0, 1.5]]))
    array([ True, False])
    """
    out = np.zeros(coef.shape[0], dtype=bool)
    for d, rows, a in _left_aligned_groups(coef):
        if d < 0:
            continue
        c = a / np.abs(a).max(axis=1, keepdims=True)
        ok = np.ones(rows.size, dtype=bool)
        degenerate = np.zeros(rows.size, dtype=bool)
        for _ in range(d):
            k = c[:, -1] / c[:, 0]
            margin = 1.0 - np.abs(k)
            degenerate |= ok & (np.abs(margin) <= _DEGENERATE_TOL)
            ok &= degenerate | (margin > 0)
            k = np.where(ok & ~degenerate, k, 0.0)
            c = (c - k[:, None] * c[:, ::-1])[:, :-1]
            c /= np.abs(c).max(axis=1, keepdims=True)
        res = ok & ~degenerate
        if degenerate.any():
            res[degenerate] = _eig_decide(a[degenerate], discrete=True)
        out[rows] = res
    return out


def origin_order(c: np.ndarray, discrete: bool) -> np.ndarray:
    """Multiplicity of the root ``s = 0`` (or ``z = 1``) of every row, tolerance 1e-10."""
    deg = row_degrees(c)
    m = np.zeros(c.shape[0], dtype=int)
    cur = c.copy()
    for _ in range(c.shape[1] - 1):
        scale = np.abs(cur).sum(axis=1)
        val = cur.sum(axis=1) if discrete else cur[:, -1]
        hit = (deg - m > 0) & (np.abs(val) <= 1e-10 * scale) & (scale > 0)
        if not hit.any():
            break
        m += hit
        cur[hit] = deflate_origin(cur[hit], np.ones(hit.sum(), dtype=int), discrete)
    return m


def deflate_origin(c: np.ndarray, m: np.ndarray, discrete: bool) -> np.ndarray:
    """Divide row ``i`` by ``s^m[i]`` (or ``(z-1)^m[i]``), keeping the width (leading zeros)."""
    out = c.copy()
    for step in range(int(m.max(initial=0))):
        rows = m > step
        q = np.cumsum(out[rows], axis=1) if discrete else out[rows]
        out[rows] = np.concatenate([np.zeros((q.shape[0], 1)), q[:, :-1]], axis=1)
    return out


def modulus_bounds(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row: a lower bound of the smallest and an upper bound of the largest root modulus."""
    deg = row_degrees(c)
    out_lo, out_hi = [], []
    for d in np.unique(deg[deg > 0]):
        a = c[deg == d, c.shape[1] - 1 - d :]
        kk = np.arange(1, d + 1)
        with np.errstate(all="ignore"):
            hi = 2 * (np.abs(a[:, 1:] / a[:, :1]) ** (1.0 / kk)).max(axis=1)
            lo = 0.5 / (np.abs(a[:, -2::-1] / a[:, -1:]) ** (1.0 / kk)).max(axis=1)
        out_lo.append(lo)
        out_hi.append(hi)
    z = [np.zeros(0)]
    return np.concatenate(out_lo or z), np.concatenate(out_hi or z)


def horner_jw(c: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Re and Im of ``p(j w)`` by real Horner in ``x = -w^2``; ``c`` is ``(n, ...)``.

    ``w`` broadcasts against a coefficient row ``c[i]``: ``w[:, None]`` with ``(n, K)``
    coefficients gives ``(G, K)`` values on a grid, ``w`` of shape ``(P,)`` with ``(n, P)``
    coefficients one frequency per polynomial.

    >>> re, im = horner_jw(np.array([[1.0], [2.0], [5.0]]), np.array([[1.0]]))  # s^2 + 2s + 5
    >>> float(re[0, 0]), float(im[0, 0])
    (4.0, 2.0)
    """
    n = c.shape[0]
    x = -(w * w)
    shape = np.broadcast_shapes(np.shape(w), c.shape[1:])
    parts = []
    for parity in (0, 1):  # power n-1-i even -> real part, odd -> imaginary part / w
        rows = [i for i in range(n) if (n - 1 - i) % 2 == parity]
        if not rows:
            parts.append(np.zeros(shape))
            continue
        acc = np.array(np.broadcast_to(c[rows[0]], shape))  # the leading term, no 0 * x
        for i in rows[1:]:
            acc *= x
            acc += c[i]
        parts.append(acc)
    parts[1] *= w
    return parts[0], parts[1]


def complex_ratio(nr: np.ndarray, ni: np.ndarray, dr: np.ndarray, di: np.ndarray) -> np.ndarray:
    """``(nr + j ni) / (dr + j di)`` in real arithmetic (a pole gives inf/nan, silently).

    >>> complex(complex_ratio(np.array(1.0), np.array(1.0), np.array(0.0), np.array(2.0)))
    (0.5-0.5j)
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        d2 = dr * dr
        d2 += di * di
        out = np.empty(np.shape(nr), dtype=complex)
        re = nr * dr
        re += ni * di
        re /= d2
        out.real = re
        im = ni * dr
        im -= nr * di
        im /= d2
        out.imag = im
    return out


def horner_complex(c: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Re and Im of ``p(z)``, ``(G, K)``; ``c`` is ``(n, K)``."""
    acc = np.zeros((z.size, c.shape[1]), dtype=complex)
    zc = z[:, None]
    for i in range(c.shape[0]):
        acc *= zc
        acc += c[i]
    return acc.real.copy(), acc.imag.copy()
