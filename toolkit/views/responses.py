"""Frequency and time responses of a PID over a plant family, as plain data for plotting.

Every ``*_response`` function returns a frozen dataclass of plain numpy arrays (no matplotlib);
the matching ``*_plot`` function of :mod:`toolkit.views.plots` draws it. Keeping the computing here
and the drawing there lets notebooks and reports reuse the numbers (``*_response`` data can
be tabulated, compared or saved without a figure).

The family is drawn as thin grey lines, with a few representative plants highlighted
(:func:`representative_plants`: the first ``swing`` and ``stance`` plants and the worst one).

Step responses follow the PID law of :mod:`toolkit.pid`: the derivative acts on the measurement
only, so the reference enters through Kp and Ki alone::

    u = C_r(z) r - C(z) y,   C_r(z) = z^-d [Kp + Ki dt z / (z - 1)]

and the reference-to-angle response is ``C_r P / (1 + C P)``, the torque ``C_r / (1 + C P)``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

import control
import numpy as np

from toolkit.errors import ToolkitInputError
from toolkit.loops import PIDPlantLoops, pid_loops
from toolkit.margins import Margins, margins
from toolkit.pid import PIDConfig, pid_transfer_function, validate_gains
from toolkit.plants import PlantFamily, joint_plant_arrays

__all__ = [
    "BodeData",
    "MarginMapData",
    "NyquistData",
    "SensitivityData",
    "StepData",
    "bode_response",
    "family_loop_margins",
    "margin_map_response",
    "nyquist_response",
    "representative_plants",
    "sensitivity_response",
    "step_response",
]


# ----------------------------------------------------------------------------- data


@dataclass(frozen=True)
class BodeData:
    """Loop ``L = C P`` over a family: magnitude (dB) and phase (deg), shape (M, G)."""

    omega: np.ndarray
    magnitude_db: np.ndarray
    phase_deg: np.ndarray
    labels: tuple[str, ...]
    highlight: tuple[int, ...]
    margins: Margins
    gains: np.ndarray


@dataclass(frozen=True)
class NyquistData:
    """Loop response (M, G) on positive frequencies, and the worst Ms circle."""

    omega: np.ndarray
    response: np.ndarray
    labels: tuple[str, ...]
    highlight: tuple[int, ...]
    ms: float
    ms_limit: float | None
    gains: np.ndarray

    @property
    def circle_radius(self) -> float:
        """Radius ``1 / Ms`` of the circle around -1 that every loop keeps out of."""
        return 1.0 / self.ms if self.ms > 0 else math.inf


@dataclass(frozen=True)
class SensitivityData:
    """``|S| = 1/|1 + L|`` and ``|T| = |L/(1 + L)|`` in dB, shape (M, G)."""

    omega: np.ndarray
    s_db: np.ndarray
    t_db: np.ndarray
    labels: tuple[str, ...]
    highlight: tuple[int, ...]
    ms_limit: float | None
    gains: np.ndarray


@dataclass(frozen=True)
class StepData:
    """Reference step responses of representative plants: angle and torque, shape (P, T)."""

    time: np.ndarray
    angle: np.ndarray
    torque: np.ndarray
    amplitude: float
    labels: tuple[str, ...]
    stable: np.ndarray
    gains: np.ndarray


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


# ----------------------------------------------------------------------------- compute


def family_loop_margins(gains: np.ndarray, family: PlantFamily, config: PIDConfig | None = None):
    """Margins of candidate gains (N, 3) over every plant: :class:`Margins` of shape (N, M).

    Like :func:`toolkit.loops.family_margins`, but the ZOH plant polynomials are computed once
    and not per engine call, which makes margin maps several times faster.

    Examples
    --------
    >>> from toolkit.plants import JointPlant
    >>> fam = PlantFamily("g", (JointPlant("g", "j", "op", 1e-3, 0.0, 1e-3, 3.6e-4, 1e-3),), 1e-3)
    >>> family_loop_margins(np.array([[3.0, 0.0, 0.3]]), fam).ms.shape
    (1, 1)
    """
    loops = _loops(gains, family, config)
    n, m = loops.shape
    step = max(1, 16384 // max(m, 1))
    parts = [margins(loops.take(slice(i, i + step))) for i in range(0, n, step)]
    if len(parts) == 1:
        return parts[0]
    names = [f for f in Margins.__dataclass_fields__ if f != "dt"]
    return Margins(
        dt=parts[0].dt, **{k: np.concatenate([getattr(p, k) for p in parts]) for k in names}
    )


def representative_plants(
    family: PlantFamily, margins_: Margins | None = None, max_count: int = 3
) -> tuple[int, ...]:
    """Indices of the first ``swing`` and ``stance`` plants and the worst one (largest Ms).

    ``margins_`` has shape (M,); an unstable loop counts as worst.

    Examples
    --------
    >>> from toolkit.plants import JointPlant
    >>> ps = tuple(JointPlant("g", "j", op, 1e-3, 0.0, 1e-3, 0.0, 1e-3)
    ...            for op in ("stance", "swing"))
    >>> representative_plants(PlantFamily("g", ps, 1e-3))
    (1, 0)
    """
    ops = [p.operating_point for p in family]
    picks: list[int] = []
    for name in ("swing", "stance"):
        if name in ops:
            picks.append(ops.index(name))
    if margins_ is not None and len(family):
        picks.append(_worst_index(margins_))
    out = tuple(dict.fromkeys(picks))
    return out[:max_count] if out else (0,)


def bode_response(
    gains: np.ndarray,
    family: PlantFamily,
    config: PIDConfig | None = None,
    omega: np.ndarray | None = None,
) -> BodeData:
    """Bode data of the loop of one gain triple around every plant of ``family``.

    Phases are unwrapped along frequency and shifted by multiples of 360 deg so that the phase
    at each loop's gain crossover lies in [-360, 0) (the -180 deg line then reads the phase
    margin directly).

    Examples
    --------
    >>> from toolkit.plants import JointPlant
    >>> fam = PlantFamily("g", (JointPlant("g", "j", "op", 1e-3, 0.0, 1e-3, 3.6e-4, 1e-3),), 1e-3)
    >>> b = bode_response([3.0, 0.0, 0.3], fam, omega=np.logspace(0, 3, 50))
    >>> b.magnitude_db.shape
    (1, 50)
    """
    g, cfg, w = _prepare(gains, family, config, omega)
    resp = _loops(g[None, :], family, cfg).frequency_response(w)
    m = family_loop_margins(g[None, :], family, cfg)[0]
    phase = np.unwrap(np.angle(resp), axis=-1) * 180.0 / np.pi
    wc = np.asarray(m.gain_crossover_rad_s, float)
    for i in range(phase.shape[0]):
        ref_w = wc[i] if np.isfinite(wc[i]) and wc[i] > 0 else w[0]
        ref = np.interp(np.log(ref_w), np.log(w), phase[i])
        phase[i] -= 360.0 * np.floor(ref / 360.0 + 1.0)
    with np.errstate(divide="ignore"):
        mag = 20.0 * np.log10(np.abs(resp))
    return BodeData(w, mag, phase, family.labels, representative_plants(family, m), m, g)


def nyquist_response(
    gains: np.ndarray,
    family: PlantFamily,
    config: PIDConfig | None = None,
    omega: np.ndarray | None = None,
    ms_limit: float | None = 2.0,
) -> NyquistData:
    """Nyquist data: ``L(e^{jw dt})`` of every plant and the worst-case Ms of the family.

    Examples
    --------
    >>> from toolkit.plants import JointPlant
    >>> fam = PlantFamily("g", (JointPlant("g", "j", "op", 1e-3, 0.0, 1e-3, 3.6e-4, 1e-3),), 1e-3)
    >>> n = nyquist_response([3.0, 0.0, 0.3], fam)
    >>> bool(abs(n.circle_radius - 1 / n.ms) < 1e-12)
    True
    """
    g, cfg, w = _prepare(gains, family, config, omega)
    resp = _loops(g[None, :], family, cfg).frequency_response(w)
    m = family_loop_margins(g[None, :], family, cfg)[0]
    ms = float(np.nanmax(m.ms)) if m.ms.size else math.nan
    return NyquistData(w, resp, family.labels, representative_plants(family, m), ms, ms_limit, g)


def sensitivity_response(
    gains: np.ndarray,
    family: PlantFamily,
    config: PIDConfig | None = None,
    omega: np.ndarray | None = None,
    ms_limit: float | None = 2.0,
) -> SensitivityData:
    """Sensitivity ``|S|`` and complementary sensitivity ``|T|`` (dB) over the family.

    Examples
    --------
    >>> from toolkit.plants import JointPlant
    >>> fam = PlantFamily("g", (JointPlant("g", "j", "op", 1e-3, 0.0, 1e-3, 3.6e-4, 1e-3),), 1e-3)
    >>> s = sensitivity_response([3.0, 0.0, 0.3], fam, omega=np.array([1.0]))
    >>> bool(s.s_db[0, 0] < 0 < s.t_db[0, 0] + 1)   # |S| small, |T| ~ 1 at low frequency
    True
    """
    g, cfg, w = _prepare(gains, family, config, omega)
    resp = _loops(g[None, :], family, cfg).frequency_response(w)
    m = family_loop_margins(g[None, :], family, cfg)[0]
    with np.errstate(divide="ignore"):
        s_db = -20.0 * np.log10(np.abs(1.0 + resp))
        t_db = 20.0 * np.log10(np.abs(resp)) + s_db
    return SensitivityData(
        w, s_db, t_db, family.labels, representative_plants(family, m), ms_limit, g
    )


def step_response(
    gains: np.ndarray,
    family: PlantFamily,
    config: PIDConfig | None = None,
    *,
    plants: Sequence[int] | None = None,
    amplitude: float = 0.1,
    duration: float = 0.5,
) -> StepData:
    """Closed-loop reference steps of size ``amplitude`` (rad), simulated with python-control.

    The reference enters through ``C_r(z) = z^-d [Kp + Ki dt z/(z-1)]`` (derivative on the
    measurement, see the module docstring); ``plants`` defaults to
    :func:`representative_plants`.

    Examples
    --------
    >>> from toolkit.plants import JointPlant
    >>> fam = PlantFamily("g", (JointPlant("g", "j", "op", 1e-3, 0.0, 1e-3, 3.6e-4, 1e-3),), 1e-3)
    >>> s = step_response([3.0, 0.0, 0.3], fam, amplitude=1.0, duration=1.0)
    >>> round(float(s.angle[0, -1]), 2)   # k = 0: no steady-state error without Ki
    1.0
    """
    g, cfg, _ = _prepare(gains, family, config, None)
    if not cfg.discrete:
        raise ToolkitInputError("step responses need a discrete PID (dt > 0)")
    if not (math.isfinite(amplitude) and math.isfinite(duration) and duration > 0):
        raise ToolkitInputError(f"bad step: amplitude {amplitude}, duration {duration}")
    if plants is None:
        plants = representative_plants(family, family_loop_margins(g[None, :], family, cfg)[0])
    idx = tuple(int(i) for i in plants)
    t = np.arange(0.0, duration + cfg.dt / 2, cfg.dt)
    c_fb = pid_transfer_function(g, cfg)
    z = control.tf([1.0, 0.0], [1.0], cfg.dt)
    c_r = (g[0] + g[1] * cfg.dt * z / (z - 1)) * z ** (-cfg.delay_samples)
    if g[1] == 0:
        c_r = control.tf([g[0]], [1.0] + [0.0] * cfg.delay_samples, cfg.dt)
    angle, torque, stable = [], [], []
    for i in idx:
        p = family.plants[i].discrete_tf()
        loop = p * c_fb
        to_angle = control.feedback(p, c_fb) * c_r
        to_torque = control.feedback(control.tf([1.0], [1.0], cfg.dt), loop) * c_r
        r = np.full(t.size, float(amplitude))
        with np.errstate(all="ignore"):
            y = control.forced_response(to_angle, t, r).outputs
            u = control.forced_response(to_torque, t, r).outputs
        angle.append(np.asarray(y, float).ravel())
        torque.append(np.asarray(u, float).ravel())
        stable.append(bool(np.all(np.abs(control.poles(control.feedback(loop))) < 1.0)))
    labels = tuple(family.labels[i] for i in idx)
    return StepData(t, np.array(angle), np.array(torque), amplitude, labels, np.array(stable), g)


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
) -> MarginMapData:
    """Worst-case gain and phase margins over the family on an ``n x n`` Kp-Kd grid.

    Grid points are cell centres of ``kp_range x kd_range``, so the zero gain is never
    evaluated. ``box`` is ``(lower (3,), upper (3,))`` for (kp, ki, kd), drawn by
    :func:`margin_map_plot` with the ``nominal`` and ``hand_tuned`` gains.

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
    worst = family_loop_margins(grid, family, config).worst(axis=-1)

    def shaped(a: np.ndarray) -> np.ndarray:
        return np.asarray(a).reshape(n, n)

    def arr(x):
        return None if x is None else np.asarray(x, float)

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
    )


# ----------------------------------------------------------------------------- helpers


def _loops(gains, family: PlantFamily, config: PIDConfig | None) -> PIDPlantLoops:
    """``pid_loops``, with the ZOH plant polynomials computed once per call even where
    :class:`PIDPlantLoops` does not store them (it recomputed them per engine call)."""
    base = pid_loops(np.atleast_2d(np.asarray(gains, float)), family, config)
    names = [f.name for f in fields(base)]
    if "plant_num" in names or not base.config.discrete:
        return base
    num, den = joint_plant_arrays(family)
    return _cached_loops_class()(**{k: getattr(base, k) for k in names}, _num=num, _den=den)


@functools.cache
def _cached_loops_class() -> type:
    @dataclass(frozen=True)
    class _CachedLoops(PIDPlantLoops):
        _num: np.ndarray | None = None
        _den: np.ndarray | None = None

        def _plant_polynomials(self) -> tuple[np.ndarray, np.ndarray]:
            return self._num, self._den  # type: ignore[return-value]  # set by _loops

        def take(self, rows: slice | np.ndarray) -> PIDPlantLoops:
            base = super().take(rows)
            fixed = {f.name: getattr(base, f.name) for f in fields(PIDPlantLoops)}
            return type(self)(**fixed, _num=self._num, _den=self._den)

    return _CachedLoops


def _prepare(gains, family: PlantFamily, config: PIDConfig | None, omega):
    g = validate_gains(np.asarray(gains, dtype=float).ravel(), "gains")
    if g.shape != (3,):
        raise ToolkitInputError(f"one (kp, ki, kd) triple expected, got {np.shape(gains)}")
    if not len(family):
        raise ToolkitInputError(f"plant family {family.group!r} is empty")
    cfg = config or PIDConfig(dt=family.dt)
    if omega is None:
        top = math.pi / cfg.dt if cfg.discrete else 1e4
        omega = np.logspace(-2, math.log10(top * 0.995), 600)
    w = np.asarray(omega, dtype=float)
    if w.ndim != 1 or not np.all(np.isfinite(w)) or np.any(w <= 0):
        raise ToolkitInputError("omega must be a 1-d array of positive frequencies")
    return g, cfg, w


def _worst_index(m: Margins) -> int:
    ms = np.where(np.asarray(m.stable), np.nan_to_num(m.ms, nan=np.inf), np.inf)
    return int(np.argmax(ms))
