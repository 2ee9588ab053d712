"""Vectorised stability margins of batches of SISO loops (python-control ``margins.py`` style).

A *loop batch* (:class:`~toolkit.margins.protocol.LoopBatch`) supplies frequency responses and
closed-loop characteristic polynomials of ``K`` loops at once; :func:`margins` returns gain,
phase and delay margins, the sensitivity peaks and closed-loop stability for all of them, with
Python loops only over grid blocks and refinement iterations. Conventions follow
:func:`control.stability_margins` (``method='poly'``) except where noted in :func:`margins`.
:class:`TransferFunctionLoops` is the generic batch of rational loops.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, cast

import numpy as np

from toolkit._poly import pad_left
from toolkit.errors import ToolkitInputError
from toolkit.margins.grid import extension_brackets, log_grid
from toolkit.margins.grid import scan as grid_scan
from toolkit.margins.hidden import hidden_crossovers
from toolkit.margins.peaks import sensitivity_peaks
from toolkit.margins.polyroots import (
    batched_roots,
    complex_ratio,
    deflate_origin,
    horner_complex,
    horner_jw,
    hurwitz_stable,
    modulus_bounds,
    origin_order,
    schur_stable,
)
from toolkit.margins.protocol import LoopBatch
from toolkit.margins.refine import illinois, rows_evaluator

__all__ = [
    "Margins",
    "TransferFunctionLoops",
    "closed_loop_poles",
    "is_stable",
    "margins",
]

#: Above this many loops, continuous frequency_band uses Fujiwara root-modulus bounds.
_EXACT_BAND_ROWS = 4096


def margins(loops: LoopBatch, *, points_per_decade: int = 40) -> Margins:
    """Gain, phase and delay margins, Ms, Mt and stability of every loop of a batch.

    The loops are evaluated once on a log grid over ``[w_lo/100, w_hi*100]`` (discrete: up to
    exactly ``pi/dt``), ``(w_lo, w_hi) = loops.frequency_band()``, in blocks of
    ``max(b, 2**17 // K)`` frequencies, b = 2 or 16 (peak memory ~ 8 x ``16 max(b K, 2**17)``
    bytes plus ``O(K)`` per crossing). Crossings of ``|L| = 1`` and of the negative real axis
    are bracketed on the grid, the asymptotic slope of ``|L|`` at each end predicts gain
    crossovers beyond it, and grid maxima of ``|L|`` below 1 and minima above it, when close
    enough to 1 for the grid spacing and their curvature, are refined by Brent's method: one
    that reaches 1 inside its two grid intervals gives two more brackets (a touch, exactly 1
    to 1e-12, one crossover there). All brackets are refined at once (Illinois in ``ln w``,
    ~1e-10 relative). Ms and Mt are grid maxima refined by Brent's method in the neighbouring
    intervals (plus a local grid around gain crossovers found beyond the grid, and ``w -> inf``).

    Conventions (as :func:`control.stability_margins`): the reported gain margin is the crossing
    of the negative real axis with the smallest ``|log GM|``, the phase margin the gain crossover
    with the smallest ``|PM|``, ``PM = remainder(angle L, 360) - 180``. A phase crossover at
    ``w = 0`` (``L(0)`` finite negative real) is included, as python-control does. Differences:
    a discrete phase crossover exactly at the Nyquist frequency (``L(-1) < 0``) is included
    (python-control drops ``z = -1``); a touch of ``|L| = 1`` (a double root) is one crossover
    (python-control's continuous roots often split it into a complex pair and drop it; its
    discrete ones keep roots up to ``eps**(1/n)`` off ``|z| = 1``, which can report ``|L| = 1``
    where it is not); gain crossovers between two grid points on one side of 1 are found only
    when the grid extremum is within ``min(max(|c|, 1) h**2 / 2, ln 2)`` of 1 in ``ln |L|``
    (``h`` the spacing in ``ln w``, ``c`` the sampled curvature; see
    :func:`toolkit.margins.hidden.hidden_crossovers`), so narrower features, and tangencies of the
    negative real axis, are missed; Ms/Mt include ``w = 0`` and both grid ends
    (python-control only reports interior stationary points). ``delay_margin_s`` is 0 for an
    unstable closed loop.

    Parameters
    ----------
    loops : LoopBatch
        The loops; ``loops.shape`` is the shape of every output field.
    points_per_decade : int, optional
        Grid density (default 40).

    Returns
    -------
    Margins

    Examples
    --------
    >>> m = margins(TransferFunctionLoops([2.0], [1.0, 3.0, 2.0, 0.0]))   # 2/(s(s+1)(s+2))
    >>> round(float(m.gain_margin_db), 6), round(float(m.phase_crossover_rad_s), 6)
    (9.542425, 1.414214)
    """
    if isinstance(points_per_decade, bool) or not isinstance(points_per_decade, int | np.integer):
        raise ToolkitInputError(f"points_per_decade must be an integer, got {points_per_decade!r}")
    if points_per_decade < 2:
        raise ToolkitInputError(f"points_per_decade must be >= 2, got {points_per_decade}")
    dt = _check_dt(loops.dt)
    shape = tuple(int(n) for n in loops.shape)
    k = math.prod(shape)
    stable = is_stable(loops.characteristic_polynomial(), dt).reshape(shape)
    if k == 0:
        e = np.zeros(shape)
        return Margins(e, e, e, e, e, e, e, e, stable, dt)
    w_lo, w_hi = (float(v) for v in loops.frequency_band())
    if not (np.isfinite(w_lo) and np.isfinite(w_hi) and 0 < w_lo <= w_hi):
        raise ToolkitInputError(f"frequency_band must be 0 < w_lo <= w_hi, got {(w_lo, w_hi)}")
    top = math.pi / dt if dt else w_hi * 100.0
    u = log_grid(w_lo, w_hi, top, points_per_decade, bool(dt))
    w = np.exp(u)
    w[-1] = top

    scan = grid_scan(loops, w, bool(dt))
    ev = loops.frequency_response_at
    gain_i, gain_j = scan.gain_brackets
    gain_u = [u[gain_j], u[gain_j + 1]]
    ext_i, ext_a, ext_b = extension_brackets(ev, u, scan.edge_log_mag, bool(dt))
    # crossovers inside a grid interval, from the grid extrema of |L| near 1
    hid_i, hid_a, hid_b, touch_i, touch_u, touch_l = hidden_crossovers(loops, u, scan.extrema)
    gain_all = np.concatenate([gain_i, ext_i, hid_i])
    gi, gu, gl, _ = illinois(
        rows_evaluator(loops, gain_all),
        _log_abs,
        gain_all,
        np.concatenate([gain_u[0], ext_a, hid_a]),
        np.concatenate([gain_u[1], ext_b, hid_b]),
    )
    gi, gu, gl = (np.concatenate(p) for p in ((gi, touch_i), (gu, touch_u), (gl, touch_l)))
    phase_i, phase_j = scan.phase_brackets
    pi_, pu, pl, _ = illinois(
        rows_evaluator(loops, phase_i), _sin_phase, phase_i, u[phase_j], u[phase_j + 1]
    )
    keep = pl.real < 0
    pi_, pw, pl = pi_[keep], np.exp(pu[keep]), pl[keep]
    # explicit crossings at w = 0 and (discrete) at the Nyquist frequency
    extra: list[tuple[np.ndarray, float]] = [(scan.l0, 0.0)]
    if dt and scan.l_nyquist is not None:
        extra.append((scan.l_nyquist, top))
    for lv, wx in extra:
        on = np.flatnonzero(np.isfinite(lv) & (lv.real < 0))
        pi_ = np.concatenate([pi_, on])
        pw = np.concatenate([pw, np.full(on.size, wx)])
        pl = np.concatenate([pl, lv[on].real + 0j])

    with np.errstate(divide="ignore"):
        gm_all = -20.0 * np.log10(np.abs(pl))
    gm, wpc = _select(pi_, gm_all, pw, k, np.inf)
    gw = np.exp(gu)
    pm_all = np.remainder(np.angle(gl, deg=True), 360.0) - 180.0
    pm, wgc = _select(gi, pm_all, gw, k, np.inf)
    dm_all = np.deg2rad(np.remainder(pm_all, 360.0)) / gw
    dm = np.full(k, np.inf)
    np.minimum.at(dm, gi, dm_all)
    dm = np.where(stable.ravel(), dm, 0.0)

    outside = (gu < u[0]) | (gu > u[-1])
    ms, wms, mt = sensitivity_peaks(loops, u, scan, gi[outside], gu[outside], bool(dt))
    r = lambda a: np.asarray(a, dtype=float).reshape(shape)  # noqa: E731
    return Margins(r(gm), r(pm), r(dm), r(ms), r(mt), r(wgc), r(wpc), r(wms), stable, dt)


def closed_loop_poles(loops: LoopBatch) -> np.ndarray:
    """Closed-loop poles: roots of every characteristic-polynomial row.

    Returns ``(K, n)`` complex (``n`` = the polynomial width minus one), nan-padded where a row
    has lower degree; computed by batched companion-matrix eigenvalues, one call per degree.

    >>> p = closed_loop_poles(TransferFunctionLoops([2.0], [1.0, 3.0, 0.0]))  # s^2 + 3s + 2
    >>> np.sort_complex(p[0]).real
    array([-2., -1.])
    """
    return batched_roots(_check_poly(loops.characteristic_polynomial()))


def is_stable(char_poly: np.ndarray, dt: float) -> np.ndarray:
    """Exact vectorised stability test of characteristic-polynomial rows.

    Routh-Hurwitz (``dt == 0``: all roots ``Re < 0``) or Schur-Cohn-Jury (``dt > 0``: all roots
    ``|z| < 1``) on every row of ``(K, n+1)`` real coefficients, highest power first (leading
    zeros allowed); numerically degenerate rows (a Routh pivot or ``1 - |k|`` below 1e-9) are
    decided by eigenvalues. An all-zero row is unstable; a nonzero constant row is stable.

    Parameters
    ----------
    char_poly : ndarray, shape (K, n+1) or (n+1,)
    dt : float
        0 for continuous time, else the sample time.

    Returns
    -------
    ndarray of bool, shape (K,) (or a 0-d array for one row)

    Examples
    --------
    >>> is_stable(np.array([[1.0, 2.0, 1.0], [1.0, -1.0, 1.0]]), 0.0)
    array([ True, False])
    >>> is_stable(np.array([1.0, -1.5, 0.56]), 0.01)   # roots 0.7, 0.8
    array(True)
    """
    dt = _check_dt(dt)
    c = _check_poly(char_poly)
    out = schur_stable(c) if dt else hurwitz_stable(c)
    return out.reshape(np.shape(char_poly)[:-1])


@dataclass(frozen=True)
class TransferFunctionLoops(LoopBatch):
    """Generic :class:`LoopBatch` of rational loops ``L = num/den`` (Horner evaluation).

    ``num`` and ``den`` are ``(*shape, n)`` real coefficient arrays, highest power first; the
    shorter one is padded with leading zeros. A 1-D pair is one loop with ``shape == ()``.

    >>> tf = TransferFunctionLoops([[1.0], [2.0]], [[1.0, 1.0], [1.0, 1.0]])
    >>> tf.shape, tf.frequency_response(np.array([0.0]))[:, 0].real
    ((2,), array([1., 2.]))
    """

    num: np.ndarray
    den: np.ndarray
    dt: float = 0.0

    def __post_init__(self) -> None:
        num = _as_coef(self.num, "num")
        den = _as_coef(self.den, "den")
        if num.shape[:-1] != den.shape[:-1]:
            raise ToolkitInputError(
                f"num and den batch shapes differ: {num.shape[:-1]} vs {den.shape[:-1]}"
            )
        n = max(num.shape[-1], den.shape[-1])
        num, den = pad_left(num, n), pad_left(den, n)
        if (den == 0).all(axis=-1).any():
            raise ToolkitInputError("den has an all-zero row")
        object.__setattr__(self, "num", num)
        object.__setattr__(self, "den", den)
        object.__setattr__(self, "dt", _check_dt(self.dt))

    @classmethod
    def from_control(cls, systems: Any) -> TransferFunctionLoops:
        """Build from a python-control ``TransferFunction`` or a list of SISO ones (same dt).

        >>> import control as ct
        >>> TransferFunctionLoops.from_control([ct.tf([1], [1, 1]), ct.tf([2], [1, 2])]).shape
        (2,)
        """
        single = not isinstance(systems, list | tuple)
        syss = [systems] if single else list(systems)
        dts = {float(s.dt or 0.0) if s.dt is not True else None for s in syss}
        if None in dts or len(dts) > 1:
            raise ToolkitInputError(f"systems need one numeric dt, got {sorted(map(str, dts))}")
        if any(s.ninputs != 1 or s.noutputs != 1 for s in syss):
            raise ToolkitInputError("from_control needs SISO systems")
        nums = [np.atleast_1d(np.asarray(s.num[0][0], float)) for s in syss]
        dens = [np.atleast_1d(np.asarray(s.den[0][0], float)) for s in syss]
        n = max(len(c) for c in nums + dens)
        num = np.stack([pad_left(c, n) for c in nums])
        den = np.stack([pad_left(c, n) for c in dens])
        dt = dts.pop() or 0.0  # one numeric dt, checked above
        return cls(num[0] if single else num, den[0] if single else den, dt)

    @property
    def shape(self) -> tuple[int, ...]:
        """Batch shape."""
        return tuple(self.num.shape[:-1])

    def _flat(self) -> tuple[np.ndarray, np.ndarray]:
        n = self.num.shape[-1]
        return self.num.reshape(-1, n), self.den.reshape(-1, n)

    def _flat_t(self) -> tuple[np.ndarray, np.ndarray]:
        """``(n, K)`` C-contiguous coefficient copies (cached): fast column gathers."""
        cache = self.__dict__.get("_coef_t")
        if cache is None:
            num, den = self._flat()
            cache = (np.ascontiguousarray(num.T), np.ascontiguousarray(den.T))
            object.__setattr__(self, "_coef_t", cache)
        return cache

    def frequency_response(self, omega: np.ndarray) -> np.ndarray:
        """``(K, G)`` complex ``L`` on a shared frequency vector (rad/s).

        Computed frequency-major: the result is the transpose of a C-contiguous ``(G, K)``.
        """
        omega = np.asarray(omega, dtype=float).ravel()
        num, den = self._flat_t()
        if self.dt:
            z = np.exp(1j * omega * self.dt)
            nr, ni = horner_complex(num, z)
            dr, di = horner_complex(den, z)
        else:
            nr, ni = horner_jw(num, omega[:, None])
            dr, di = horner_jw(den, omega[:, None])
        out = complex_ratio(nr, ni, dr, di)
        return out.T

    def frequency_response_at(self, index: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """``(P,)`` complex ``L`` of loop ``index[p]`` at ``omega[p]``."""
        index = np.asarray(index, dtype=np.intp)
        omega = np.asarray(omega, dtype=float)
        num, den = self._flat_t()
        x = np.exp(1j * omega * self.dt) if self.dt else 1j * omega
        nv = np.zeros(index.shape, dtype=complex)
        dv = np.zeros(index.shape, dtype=complex)
        for j in range(num.shape[0]):
            nv *= x
            nv += num[j][index]
            dv *= x
            dv += den[j][index]
        with np.errstate(divide="ignore", invalid="ignore"):
            return nv / dv

    def characteristic_polynomial(self) -> np.ndarray:
        """``num + den`` with common ``s`` (or ``z - 1``) factors removed, ``(K, n)``."""
        num, den = self._flat()
        m = np.minimum(origin_order(num, bool(self.dt)), origin_order(den, bool(self.dt)))
        return deflate_origin(num, m, bool(self.dt)) + deflate_origin(den, m, bool(self.dt))

    def frequency_band(self) -> tuple[float, float]:
        """Range of the nonzero pole/zero break frequencies (default decade span if none)."""
        num, den = self._flat()
        disc = bool(self.dt)
        ws = []
        for c in (num, den):
            c = deflate_origin(c, origin_order(c, disc), disc)
            if disc:  # break frequency |ln z| / dt (z = 0, a pure delay, has none)
                with np.errstate(divide="ignore", invalid="ignore"):
                    br = np.abs(np.log(batched_roots(c))) / self.dt
            elif c.shape[0] > _EXACT_BAND_ROWS:  # Fujiwara bounds: within 2n of the extremes
                br = np.concatenate(modulus_bounds(c))
            else:
                br = np.abs(batched_roots(c))
            ws.append(br[np.isfinite(br) & (br > 0)])
        b = np.concatenate(ws)
        nyq = math.pi / self.dt if disc else np.inf
        if b.size == 0:
            return (1e-2, 1e2) if not disc else (nyq * 1e-3, nyq)
        return float(min(b.min(), nyq)), float(min(b.max(), nyq))


@dataclass(frozen=True)
class Margins:
    """Stability margins of a loop batch; every array field has the batch shape.

    ``gain_margin_db`` / ``phase_margin_deg`` / ``delay_margin_s`` are ``+inf`` without a phase /
    gain crossover; the crossover frequencies are then nan. ``ms`` / ``mt`` are the peaks of
    ``|1/(1+L)|`` and ``|L/(1+L)|``; ``stable`` is closed-loop stability.

    >>> m = margins(TransferFunctionLoops([[1.0], [4.0]], [[1.0, 0.0], [1.0, 0.0]]))
    >>> m.worst().phase_margin_deg.item(), m[1].gain_crossover_rad_s.item()
    (90.0, 4.0)
    """

    gain_margin_db: np.ndarray
    phase_margin_deg: np.ndarray
    delay_margin_s: np.ndarray
    ms: np.ndarray
    mt: np.ndarray
    gain_crossover_rad_s: np.ndarray
    phase_crossover_rad_s: np.ndarray
    ms_frequency_rad_s: np.ndarray
    stable: np.ndarray
    dt: float

    def _arrays(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "dt"}

    def __getitem__(self, idx: Any) -> Margins:
        """Index every field alike (numpy indexing of the batch shape)."""
        return Margins(**{k: np.asarray(v[idx]) for k, v in self._arrays().items()}, dt=self.dt)

    def worst(self, axis: int = -1) -> Margins:
        """Worst case over ``axis``: min margins (GM: min ``|dB|``), max peaks, all-stable.

        >>> m = margins(TransferFunctionLoops([[1.0], [4.0]], [[1.0, 0.0], [1.0, 0.0]]))
        >>> float(m.worst().delay_margin_s) == np.pi / 8
        True
        """

        def pick(values: np.ndarray, arg: np.ndarray) -> np.ndarray:
            return np.take_along_axis(values, np.expand_dims(arg, axis), axis).squeeze(axis)

        # The gain margin closest to 0 dB in either direction is the worst: for the open-loop
        # unstable stance plants it is a gain-*reduction* margin (negative dB).
        gm = np.abs(np.nan_to_num(self.gain_margin_db, nan=np.inf))
        pm = np.nan_to_num(self.phase_margin_deg, nan=np.inf)
        ms = np.nan_to_num(self.ms, nan=-np.inf)
        return Margins(
            gain_margin_db=pick(self.gain_margin_db, gm.argmin(axis=axis)),
            phase_margin_deg=self.phase_margin_deg.min(axis=axis),
            delay_margin_s=self.delay_margin_s.min(axis=axis),
            ms=self.ms.max(axis=axis),
            mt=self.mt.max(axis=axis),
            gain_crossover_rad_s=pick(self.gain_crossover_rad_s, pm.argmin(axis=axis)),
            phase_crossover_rad_s=pick(self.phase_crossover_rad_s, gm.argmin(axis=axis)),
            ms_frequency_rad_s=pick(self.ms_frequency_rad_s, ms.argmax(axis=axis)),
            stable=cast(np.ndarray, self.stable.all(axis=axis)),
            dt=self.dt,
        )

    def to_records(self) -> list[dict[str, float | bool]]:
        """One plain-Python dict per loop (C order); floats stay floats (inf/nan included).

        >>> margins(TransferFunctionLoops([1.0], [1.0, 0.0])).to_records()[0]["phase_margin_deg"]
        90.0
        """
        flat = {k: np.asarray(v).ravel() for k, v in self._arrays().items()}
        n = flat["stable"].size
        return [
            {k: (bool(v[i]) if k == "stable" else float(v[i])) for k, v in flat.items()}
            | {"dt": float(self.dt)}
            for i in range(n)
        ]


# ----------------------------------------------------------------------------- helpers


def _check_dt(dt: Any) -> float:
    try:
        v = float(dt)
    except (TypeError, ValueError):
        raise ToolkitInputError(f"dt must be a number, got {dt!r}") from None
    if not np.isfinite(v) or v < 0:
        raise ToolkitInputError(f"dt must be finite and >= 0, got {dt!r}")
    return v


def _as_coef(c: Any, name: str) -> np.ndarray:
    try:
        a = np.asarray(c, dtype=float)
    except (TypeError, ValueError):
        raise ToolkitInputError(f"{name} must be a real numeric array") from None
    if a.ndim == 0 or a.shape[-1] == 0:
        raise ToolkitInputError(f"{name} needs at least one coefficient, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ToolkitInputError(f"{name} has non-finite (NaN/inf) coefficients")
    return a


def _check_poly(c: Any) -> np.ndarray:
    a = _as_coef(c, "char_poly")
    return a.reshape(-1, a.shape[-1])


def _log_abs(lv: np.ndarray) -> np.ndarray:
    return np.log(np.abs(lv))  # the hypot keeps exact crossovers exact (|L| = 4/s: w = 4)


def _sin_phase(lv: np.ndarray) -> np.ndarray:
    return lv.imag / np.abs(lv)


def _select(
    idx: np.ndarray, value: np.ndarray, w: np.ndarray, k: int, empty: float
) -> tuple[np.ndarray, np.ndarray]:
    """Per loop, the value of smallest magnitude (ties: lowest frequency) and its frequency."""
    out_v, out_w = np.full(k, empty), np.full(k, np.nan)
    if idx.size:
        order = np.lexsort((w, np.abs(value), idx))
        first = np.unique(idx[order], return_index=True)[1]
        sel = order[first]
        out_v[idx[sel]], out_w[idx[sel]] = value[sel], w[sel]
    return out_v, out_w
