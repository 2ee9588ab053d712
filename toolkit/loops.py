"""Open loops of candidate PID gains around a joint-plant family, in compact numeric form.

:class:`PIDPlantLoops` is the fast path of the margin engine: ``N`` gain candidates by ``M``
plants, whose frequency response factorises as ``L = C(gains) P(plant)`` on a shared grid, so
evaluating it costs one complex multiply per point. It implements the
:class:`toolkit.margins.LoopBatch` protocol and both optional capabilities of the engine's fast
paths, :class:`~toolkit.margins.FactoredLoopBatch` and :class:`~toolkit.margins.RowwiseLoopBatch`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from toolkit._poly import polymul
from toolkit.errors import ToolkitInputError
from toolkit.margins import FactoredLoopBatch, Margins, RowwiseLoopBatch, margins
from toolkit.margins.polyroots import complex_ratio, horner_jw
from toolkit.margins.protocol import Evaluate
from toolkit.pid import (
    PIDConfig,
    pid_frequency_response,
    pid_polynomials,
    pid_response_elementwise,
    validate_gains,
)
from toolkit.plants import PlantFamily, joint_plant_arrays

if TYPE_CHECKING:  # toolkit.margins is imported lazily at run time
    from toolkit.margins import Margins

__all__ = ["PIDPlantLoops", "family_margins", "pid_loops"]

# Loops per margin-engine call: bounds memory to about CHUNK_LOOPS x grid points x 16 bytes.
CHUNK_LOOPS = 16384


def pid_loops(
    gains: np.ndarray, family: PlantFamily, config: PIDConfig | None = None
) -> PIDPlantLoops:
    """Loops of ``N`` gain candidates around every plant of ``family``: shape ``(N, M)``.

    Parameters
    ----------
    gains : ndarray, shape (N, 3) or (3,)
        Rows of ``(kp, ki, kd)``.
    family : PlantFamily
        The plants; its ``dt`` must equal the PID's.
    config : PIDConfig, optional
        Defaults to the family's sample time, a 200 Hz derivative filter and one sample of
        delay. ``dt = 0`` analyses the continuous plants with the continuous PID.

    Examples
    --------
    >>> from toolkit.plants import JointPlant
    >>> fam = PlantFamily("g", (JointPlant("g", "j", "op", 1e-3, 0.0, 1e-3, 0.0, 1e-3),), 1e-3)
    >>> pid_loops(np.array([[3.0, 0.0, 0.3]]), fam).shape
    (1, 1)
    """
    config = config or PIDConfig(dt=family.dt)
    g = np.atleast_2d(np.asarray(gains, dtype=float))
    if g.ndim != 2 or g.shape[1] != 3:
        raise ToolkitInputError(f"gains must have shape (N, 3), got {np.shape(gains)}")
    validate_gains(g)
    if config.discrete and not np.isclose(config.dt, family.dt):
        raise ToolkitInputError(
            f"mismatched sample times: PID dt {config.dt} s, plants dt {family.dt} s"
        )
    if config.discrete:
        plant_num, plant_den = joint_plant_arrays(family)
    else:
        plant_num = np.zeros((len(family), 3))
        plant_num[:, 2] = 1.0
        plant_den = np.stack([family.inertia, family.damping, family.stiffness], axis=-1)
    return PIDPlantLoops(
        g, family.inertia, family.damping, family.stiffness, config, plant_num, plant_den
    )


@dataclass(frozen=True)
class PIDPlantLoops(FactoredLoopBatch, RowwiseLoopBatch):
    """``N`` candidate gains x ``M`` joint plants ``1 / (J s^2 + b s + k)``.

    Use :func:`pid_loops` to build one. Flattened loop ``i`` is candidate ``i // M`` on
    plant ``i % M``. A :class:`~toolkit.margins.LoopBatch` with both fast-path capabilities:
    factored (``L = C P``) and row-wise (bound refinement rows, direct ``|S|^2``/``|T|^2``).
    """

    gains: np.ndarray
    inertia: np.ndarray
    damping: np.ndarray
    stiffness: np.ndarray
    config: PIDConfig
    plant_num: np.ndarray
    plant_den: np.ndarray

    @property
    def dt(self) -> float:
        """Sample time, 0 for continuous loops."""
        return self.config.dt if self.config.discrete else 0.0

    @property
    def shape(self) -> tuple[int, int]:
        """``(N, M)``."""
        return (self.gains.shape[0], self.inertia.shape[0])

    def _plant_polynomials(self) -> tuple[np.ndarray, np.ndarray]:
        """Plant numerators and denominators (M, 3): ZOH in ``z``, or in ``s`` if continuous."""
        return self.plant_num, self.plant_den

    def plant_response(self, omega: np.ndarray) -> np.ndarray:
        """Plant frequency response (M, G)."""
        w = np.asarray(omega, dtype=float)
        if self.config.discrete:
            num, den = self._plant_polynomials()
            z = np.exp(1j * w * self.config.dt)
            powers = z[None, :] ** np.arange(2, -1, -1)[:, None]  # (3, G)
            return (num @ powers) / (den @ powers)
        s = 1j * w
        return 1.0 / (
            self.inertia[:, None] * s**2 + self.damping[:, None] * s + self.stiffness[:, None]
        )

    def frequency_response_factors(self, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The two factors of ``L = C P`` on a shared grid: ``C`` (N, G) and ``P`` (M, G).

        Flattened loop ``n * M + m`` is ``C[n] * P[m]``; the margin engine's grid pass works on
        the factors (:func:`toolkit.margins.grid.scan_factored`).
        """
        return pid_frequency_response(self.gains, omega, self.config), self.plant_response(omega)

    def frequency_response(self, omega: np.ndarray) -> np.ndarray:
        """Loop response on a shared grid: (N*M, G) complex."""
        c = pid_frequency_response(self.gains, omega, self.config)  # (N, G)
        p = self.plant_response(omega)  # (M, G)
        # Frequency-major layout (the transpose of a C-contiguous (G, K) array): the margin
        # engine then scans in small frequency blocks, which is faster and bounds memory.
        loop = c.T[:, :, None] * p.T[:, None, :]  # (G, N, M)
        return loop.reshape(np.size(omega), -1).T

    @cached_property
    def _continuous_loop_polynomials(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-loop numerator and denominator of ``L(s)``: (n, K), highest power first.

        Both have the same length (the PID's numerator and denominator are padded alike).
        """
        cn, cd = pid_polynomials(self.gains, self.config)
        pn, pd = self._plant_polynomials()
        num = polymul(cn[:, None, :], pn[None, :, :]).reshape(-1, cn.shape[1] + 2)
        den = polymul(cd[:, None, :], pd[None, :, :]).reshape(-1, cd.shape[1] + 2)
        return np.ascontiguousarray(num.T), np.ascontiguousarray(den.T)

    def rows_response(self, index: np.ndarray) -> Evaluate:
        """``(rows, omega) -> L`` of loops ``index[rows]``, one frequency each (refinement).

        Continuous loops gather the polynomial coefficients of ``index`` once, so the
        refinement's iterations over shrinking ``rows`` index small arrays; discrete ones
        evaluate :meth:`frequency_response_at`.
        """
        index = np.asarray(index)
        if self.config.discrete:
            return lambda rows, omega: self.frequency_response_at(index[rows], omega)
        num, den = (c[:, index] for c in self._continuous_loop_polynomials)

        def response(rows: np.ndarray, omega: np.ndarray) -> np.ndarray:
            return _response_jw(_columns(num, rows), _columns(den, rows), omega)

        return response

    def rows_peak_objectives(self, index: np.ndarray) -> tuple[Evaluate, Evaluate] | None:
        """``(rows, omega) -> |S|^2`` and ``-> |T|^2`` of loops ``index[rows]`` (peak search).

        Continuous loops only (else None): with ``L = N / D``, ``|S|^2 = |D|^2 / |N + D|^2`` and
        ``|T|^2 = |N|^2 / |N + D|^2``, each a couple of real Horner evaluations.
        """
        if self.config.discrete:
            return None
        num, den = (c[:, np.asarray(index)] for c in self._continuous_loop_polynomials)
        char = num + den

        def ratio(top: np.ndarray) -> Evaluate:
            def objective(rows: np.ndarray, omega: np.ndarray) -> np.ndarray:
                w = np.asarray(omega, dtype=float)
                with np.errstate(all="ignore"):
                    return _squared_jw(_columns(top, rows), w) / _squared_jw(
                        _columns(char, rows), w
                    )

            return objective

        return ratio(den), ratio(num)

    def frequency_response_at(self, index: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """Loop response of loops ``index`` at one frequency each: (P,) complex."""
        index = np.asarray(index)
        w = np.asarray(omega, dtype=float)
        if not self.config.discrete:
            # The refinement's hot path: L = N(jw) / D(jw) from each loop's real polynomials,
            # in real arithmetic (s = jw is imaginary). Continuous coefficients are well
            # scaled; discrete loops keep the factored form below, which stays accurate where
            # the expanded z-polynomials' roots cluster near z = 1.
            num, den = self._continuous_loop_polynomials
            return _response_jw(num[:, index], den[:, index], w)
        _n_cand, m = self.shape
        cand, plant = np.divmod(index, m)
        g = self.gains[cand]
        cfg = self.config
        c = pid_response_elementwise(g[:, 0], g[:, 1], g[:, 2], w, cfg)
        if cfg.discrete:
            z = np.exp(1j * w * cfg.dt)
            num, den = self._plant_polynomials()
            zz = np.stack([z**2, z, np.ones_like(z)], axis=-1)
            p = (num[plant] * zz).sum(-1) / (den[plant] * zz).sum(-1)
        else:
            s = 1j * w
            p = 1.0 / (self.inertia[plant] * s**2 + self.damping[plant] * s + self.stiffness[plant])
        return c * p

    def characteristic_polynomial(self) -> np.ndarray:
        """Closed-loop characteristic polynomials (N*M, n+1), highest power first."""
        if not self.config.discrete:  # N + D from the polynomials the refinement uses
            num, den = self._continuous_loop_polynomials
            return np.ascontiguousarray((num + den).T)
        cn, cd = pid_polynomials(self.gains, self.config)  # (N, nc)
        pn, pd = self._plant_polynomials()  # (M, 3)
        num = polymul(cn[:, None, :], pn[None, :, :])
        den = polymul(cd[:, None, :], pd[None, :, :])
        return (num + den).reshape(-1, num.shape[-1])

    def frequency_band(self) -> tuple[float, float]:
        """(w_lo, w_hi) rad/s spanning every plant and controller break frequency."""
        j = self.inertia
        breaks = [np.sqrt(np.abs(self.stiffness) / j), self.damping / j]
        kp, ki, kd = self.gains[:, 0], self.gains[:, 1], self.gains[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            breaks += [ki / kp, kp / kd, np.sqrt(kp / j.min()), kd / j.min()]
        if self.config.derivative_cutoff_hz is not None:
            breaks.append(np.array([2 * np.pi * self.config.derivative_cutoff_hz]))
        vals = np.concatenate([np.ravel(b) for b in breaks])
        vals = vals[np.isfinite(vals) & (vals > 0)]
        lo, hi = (vals.min(), vals.max()) if vals.size else (1e-2, 1e2)
        if self.config.discrete:
            nyquist = np.pi / self.config.dt
            hi = min(hi, nyquist)
            lo = min(lo, nyquist / 10)
        return float(lo), float(hi)

    def take(self, rows: slice | np.ndarray) -> PIDPlantLoops:
        """The loops of a slice (or an index array) of candidates (used to bound memory)."""
        return PIDPlantLoops(
            self.gains[rows],
            self.inertia,
            self.damping,
            self.stiffness,
            self.config,
            self.plant_num,
            self.plant_den,
        )


def family_margins(
    gains: np.ndarray,
    family: PlantFamily,
    config: PIDConfig | None = None,
    *,
    chunk: int | None = None,
) -> Margins:
    """Margins of ``N`` candidates over a plant family, in bounded memory: shape ``(N, M)``.

    The loops go to the engine (:func:`toolkit.margins.margins`) in chunks of about ``chunk``
    loops (default ``CHUNK_LOOPS``), each of whole candidates; the chunks are formed from the
    candidates sorted by their integral corner ``ki / kp``, so that each chunk's frequency grid
    is narrow, and the results come back in the callers' order.

    Examples
    --------
    >>> from toolkit.plants import JointPlant
    >>> fam = PlantFamily("g", (JointPlant("g", "j", "op", 1e-3, 0.0, 1e-3, 3.6e-4, 1e-3),), 1e-3)
    >>> m = family_margins(np.array([[3.0, 0.0, 0.3]]), fam)
    >>> bool(m.stable[0, 0])
    True
    """
    loops = pid_loops(gains, family, config)
    n, m = loops.shape
    step = max(1, (chunk or CHUNK_LOOPS) // max(m, 1))
    if n <= step:
        return margins(loops)
    # Each chunk's frequency grid spans the break frequencies of its candidates: chunks of
    # candidates with similar integral corners (ki / kp, the lowest candidate break) get
    # narrower grids. The results are put back in the callers' order.
    g = loops.gains
    with np.errstate(divide="ignore", invalid="ignore"):
        corner = np.where(g[:, 1] > 0, g[:, 1] / g[:, 0], np.inf)
    order = np.argsort(corner, kind="stable")
    ordered = loops.take(order)
    # each chunk's rows go straight to their place in preallocated outputs (no concatenation:
    # the peak memory is the result plus one chunk)
    names = [f for f in Margins.__dataclass_fields__ if f != "dt"]
    fields: dict[str, np.ndarray] = {}
    for i in range(0, n, step):
        part = margins(ordered.take(slice(i, i + step)))
        rows = order[i : i + step]
        for name in names:
            value = getattr(part, name)
            if name not in fields:
                fields[name] = np.empty((n, m), dtype=value.dtype)
            fields[name][rows] = value
    return Margins(dt=part.dt, **fields)


def _columns(coef: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Columns ``rows`` of bound coefficients; all of them without a gather."""
    return coef if rows.size == coef.shape[1] else coef[:, rows]


def _response_jw(num: np.ndarray, den: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """``N(jw) / D(jw)`` per column of ``(n, P)`` coefficients, one ``w`` per column."""
    w = np.asarray(omega, dtype=float)
    return complex_ratio(*horner_jw(num, w), *horner_jw(den, w))


def _squared_jw(coef: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``|p(jw)|^2`` per column."""
    re, im = horner_jw(coef, w)
    return re * re + im * im
