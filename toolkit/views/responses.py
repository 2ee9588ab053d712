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

The worst-case margins on a Kp x Kd grid (:func:`margin_map_response`, :class:`MarginMapData`)
are in :mod:`toolkit.views.margin_map`, re-exported here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import control
import numpy as np

from toolkit._poly import polymul
from toolkit.errors import ToolkitInputError
from toolkit.loops import family_margins, pid_loops
from toolkit.margins import Margins, is_stable
from toolkit.pid import PIDConfig, pid_polynomials, pid_transfer_function, validate_gains
from toolkit.pid_ss import reference_step
from toolkit.plants import PlantFamily, joint_plant_arrays
from toolkit.views.margin_map import MarginMapData, margin_map_response

__all__ = [
    "BodeData",
    "MarginMapData",
    "NyquistData",
    "SensitivityData",
    "StepData",
    "bode_response",
    "family_loop_margins",
    "gain_margin_pair",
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
    #: Per plant (M,): the gain-increase margin (dB, > 0) and the gain-reduction margin (dB,
    #: < 0) of :func:`gain_margin_pair`; ``None`` for a continuous-time PID.
    upper_gm_db: np.ndarray | None = None
    lower_gm_db: np.ndarray | None = None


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
    #: The limit line of the ``|T|`` panel (its own legend entry); ``None``: no line.
    mt_limit: float | None = None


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


# ----------------------------------------------------------------------------- compute


def family_loop_margins(
    gains: np.ndarray, family: PlantFamily, config: PIDConfig | None = None
) -> Margins:
    """Margins of candidate gains (N, 3) over every plant: :class:`Margins` of shape (N, M).

    The name of :func:`toolkit.loops.family_margins` (the one copy) that ``toolkit.plots``
    users import; it only forwards.

    Examples
    --------
    >>> from toolkit.plants import JointPlant
    >>> fam = PlantFamily("g", (JointPlant("g", "j", "op", 1e-3, 0.0, 1e-3, 3.6e-4, 1e-3),), 1e-3)
    >>> family_loop_margins(np.array([[3.0, 0.0, 0.3]]), fam).ms.shape
    (1, 1)
    """
    return family_margins(gains, family, config)


def gain_margin_pair(
    gains: np.ndarray,
    family: PlantFamily,
    config: PIDConfig | None = None,
    *,
    max_db: float = 60.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Both gain margins of every loop: ``(upper_db, lower_db)``, each of shape (M,).

    The engine reports one gain margin per loop, the crossing nearest 0 dB: for the
    open-loop-unstable stance plants that is a gain-*reduction* margin (negative dB), so a
    worst case of "-7 dB" reads like a failure when it says the loop tolerates 7 dB less gain.
    Here both sides are found from the closed loop itself: the characteristic polynomial
    ``D + k N`` is tested for stability on a 0.25 dB grid of the loop-gain factor ``k`` within
    ``±max_db`` and each boundary is refined by bisection (to about 1e-9 dB). ``upper_db`` is the
    gain increase that destabilises the loop (``+inf``: none within ``max_db``), ``lower_db``
    the gain reduction (``-inf``: none, the loop stays stable down to ``k`` near 0); both are
    ``nan`` for a loop unstable as it stands. Discrete PIDs only (``config.dt > 0``).

    Examples
    --------
    >>> from toolkit.plants import JointPlant
    >>> fam = PlantFamily("g", (JointPlant("g", "j", "op", 1e-3, 0.0, 1e-3, 3.6e-4, 1e-3),), 1e-3)
    >>> up, lo = gain_margin_pair([3.0, 0.0, 0.3], fam)
    >>> bool(up[0] > 0), float(lo[0])      # open-loop stable plant: no reduction margin
    (True, -inf)
    """
    g, cfg, _ = _prepare(gains, family, config, None)
    if not cfg.discrete:
        raise ToolkitInputError("gain_margin_pair needs a discrete PID (dt > 0)")
    if not (math.isfinite(max_db) and max_db > 0):
        raise ToolkitInputError(f"max_db must be finite and > 0, got {max_db}")
    cn, cd = pid_polynomials(g[None, :], cfg)
    pn, pd = joint_plant_arrays(family)
    num = polymul(cn[:, None, :], pn[None, :, :])[0]  # (M, n)
    den = polymul(cd[:, None, :], pd[None, :, :])[0]
    m, width = num.shape
    step = 0.25
    half = math.ceil(max_db / step)
    dbs = np.arange(-half, half + 1) * step  # index `half` is k = 1

    def stable(db: np.ndarray, rows: np.ndarray) -> np.ndarray:
        k = 10.0 ** (np.asarray(db, float) / 20.0)
        poly = den[rows] + k[..., None] * num[rows]
        return is_stable(poly.reshape(-1, width), cfg.dt).reshape(np.shape(k))

    grid = stable(np.repeat(dbs[:, None], m, 1), np.broadcast_to(np.arange(m), (dbs.size, m)))
    ok = grid[half]
    upper = np.full(m, np.inf)
    lower = np.full(m, -np.inf)
    upper[~ok] = lower[~ok] = np.nan
    for sign, out in ((1, upper), (-1, lower)):
        side = grid[half:] if sign > 0 else grid[half::-1]
        rows = np.flatnonzero(ok & ~side.all(axis=0))
        if not rows.size:
            continue
        j = np.argmin(side[:, rows], axis=0)  # first unstable grid point going outward
        a, b = sign * (j - 1) * step, sign * j * step  # stable at a, unstable at b
        for _ in range(40):  # all boundaries at once
            mid = 0.5 * (a + b)
            st = stable(mid, rows)
            a, b = np.where(st, mid, a), np.where(st, b, mid)
        out[rows] = 0.5 * (a + b)
    return upper, lower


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
    resp = pid_loops(g[None, :], family, cfg).frequency_response(w)
    m = family_margins(g[None, :], family, cfg)[0]
    phase = np.unwrap(np.angle(resp), axis=-1) * 180.0 / np.pi
    wc = np.asarray(m.gain_crossover_rad_s, float)
    for i in range(phase.shape[0]):
        ref_w = wc[i] if np.isfinite(wc[i]) and wc[i] > 0 else w[0]
        ref = np.interp(np.log(ref_w), np.log(w), phase[i])
        phase[i] -= 360.0 * np.floor(ref / 360.0 + 1.0)
    with np.errstate(divide="ignore"):
        mag = 20.0 * np.log10(np.abs(resp))
    up, lo = gain_margin_pair(g, family, cfg) if cfg.discrete else (None, None)
    return BodeData(w, mag, phase, family.labels, representative_plants(family, m), m, g, up, lo)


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
    resp = pid_loops(g[None, :], family, cfg).frequency_response(w)
    m = family_margins(g[None, :], family, cfg)[0]
    ms = float(np.nanmax(m.ms)) if m.ms.size else math.nan
    return NyquistData(w, resp, family.labels, representative_plants(family, m), ms, ms_limit, g)


def sensitivity_response(
    gains: np.ndarray,
    family: PlantFamily,
    config: PIDConfig | None = None,
    omega: np.ndarray | None = None,
    ms_limit: float | None = 2.0,
    mt_limit: float | None = None,
) -> SensitivityData:
    """Sensitivity ``|S|`` and complementary sensitivity ``|T|`` (dB) over the family.

    ``ms_limit`` is drawn on the ``|S|`` panel, ``mt_limit`` on the ``|T|`` panel, each with its
    own legend entry.

    Examples
    --------
    >>> from toolkit.plants import JointPlant
    >>> fam = PlantFamily("g", (JointPlant("g", "j", "op", 1e-3, 0.0, 1e-3, 3.6e-4, 1e-3),), 1e-3)
    >>> s = sensitivity_response([3.0, 0.0, 0.3], fam, omega=np.array([1.0]))
    >>> bool(s.s_db[0, 0] < 0 < s.t_db[0, 0] + 1)   # |S| small, |T| ~ 1 at low frequency
    True
    """
    g, cfg, w = _prepare(gains, family, config, omega)
    resp = pid_loops(g[None, :], family, cfg).frequency_response(w)
    m = family_margins(g[None, :], family, cfg)[0]
    with np.errstate(divide="ignore"):
        s_db = -20.0 * np.log10(np.abs(1.0 + resp))
        t_db = 20.0 * np.log10(np.abs(resp)) + s_db
    return SensitivityData(
        w, s_db, t_db, family.labels, representative_plants(family, m), ms_limit, g, mt_limit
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
    """Closed-loop reference steps of size ``amplitude`` (rad) of the linear loop (no saturation).

    The reference enters through ``C_r(z) = z^-d [Kp + Ki dt z/(z-1)]`` (derivative on the
    measurement, see the module docstring): the law's reference path
    :func:`toolkit.pid_ss.reference_step`, the one the certificate's torque check
    (:func:`toolkit.certify.spec.step_peak_torque`) uses. ``plants`` defaults to
    :func:`representative_plants`; ``stable`` is python-control's verdict on the closed-loop
    poles.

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
    pn, pd = joint_plant_arrays(family)
    # The law's reference path, shared with the certificate's torque check (spec).
    angle, torque = reference_step(g, pn[list(idx)], pd[list(idx)], cfg, t.size, float(amplitude))
    c_fb = pid_transfer_function(g, cfg)
    stable = []
    for i in idx:
        loop = family.plants[i].discrete_tf() * c_fb
        stable.append(bool(np.all(np.abs(control.poles(control.feedback(loop))) < 1.0)))
    angle, torque = angle[0], torque[0]
    labels = tuple(family.labels[i] for i in idx)
    return StepData(t, angle, torque, amplitude, labels, np.array(stable), g)


# ----------------------------------------------------------------------------- helpers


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
