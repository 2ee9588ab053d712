"""Loop analysis plots of a PID over a plant family: ``*_response`` computes, ``*_plot`` draws.

Every ``*_response`` function returns a frozen dataclass of plain numpy arrays (no matplotlib);
every ``*_plot`` function draws one of those on given axes (or a new figure) and returns the
figure. They work in notebooks as well as in :func:`toolkit.report.write_report`. Drawing uses
the non-interactive Agg backend when no backend was chosen; nothing here calls ``plt.show``.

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
    "bode_plot",
    "bode_response",
    "family_loop_margins",
    "margin_map_plot",
    "margin_map_response",
    "nyquist_plot",
    "nyquist_response",
    "representative_plants",
    "sensitivity_plot",
    "sensitivity_response",
    "step_plot",
    "step_response",
]

_GREY = "0.75"
_COLOURS = ("tab:blue", "tab:orange", "tab:red", "tab:green", "tab:purple")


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


# ----------------------------------------------------------------------------- plot


def bode_plot(data: BodeData, ax=None):
    """Magnitude and phase of the family with the crossovers and margins marked.

    ``ax`` is a pair of axes (magnitude, phase) or ``None`` for a new figure.
    """
    fig, (am, ap) = _axes(ax, 2, sharex=True, figsize=(7.5, 6.0))
    hz = data.omega
    for i in range(data.magnitude_db.shape[0]):
        am.semilogx(hz, data.magnitude_db[i], color=_GREY, lw=0.5, zorder=1)
        ap.semilogx(hz, data.phase_deg[i], color=_GREY, lw=0.5, zorder=1)
    for c, i in zip(_COLOURS, data.highlight, strict=False):
        am.semilogx(hz, data.magnitude_db[i], color=c, lw=1.6, label=data.labels[i], zorder=3)
        ap.semilogx(hz, data.phase_deg[i], color=c, lw=1.6, zorder=3)
        wc = float(data.margins.gain_crossover_rad_s[i])
        if np.isfinite(wc) and wc > 0:
            ph = np.interp(np.log(wc), np.log(hz), data.phase_deg[i])
            am.plot(wc, 0.0, "o", color=c, ms=5, zorder=4)
            ap.vlines(wc, -180.0, ph, color=c, lw=1.2, ls=":", zorder=4)
            ap.plot(wc, ph, "o", color=c, ms=5, zorder=4)
        wp = float(data.margins.phase_crossover_rad_s[i])
        if np.isfinite(wp) and wp > 0:
            mag = np.interp(np.log(wp), np.log(hz), data.magnitude_db[i])
            am.vlines(wp, mag, 0.0, color=c, lw=1.2, ls="--", zorder=4)
            am.plot(wp, mag, "s", color=c, ms=5, zorder=4)
    am.axhline(0.0, color="k", lw=0.8)
    ap.axhline(-180.0, color="k", lw=0.8, label="-180 deg")
    worst = data.margins.worst(axis=-1)
    am.set_title(
        f"Loop L = C P, Kp {data.gains[0]:g} Ki {data.gains[1]:g} Kd {data.gains[2]:g}: "
        f"worst GM {_num(worst.gain_margin_db, 'dB')}, PM {_num(worst.phase_margin_deg, 'deg')}",
        fontsize=9,
    )
    finite = data.magnitude_db[np.isfinite(data.magnitude_db)]
    if finite.size:
        am.set_ylim(max(finite.min(), -80.0) - 5, min(finite.max(), 80.0) + 5)
    am.set_ylabel("|L| (dB)")
    ap.set_ylabel("phase of L (deg)")
    ap.set_xlabel("frequency (rad/s)")
    ap.set_ylim(
        max(np.nanmin(data.phase_deg), -540.0) - 10, min(np.nanmax(data.phase_deg), 90) + 10
    )
    am.plot([], [], color=_GREY, lw=0.5, label=f"family ({data.magnitude_db.shape[0]} plants)")
    am.plot([], [], "ko", ms=4, label="gain crossover (PM)")
    am.plot([], [], "ks", ms=4, label="phase crossover (GM)")
    am.legend(fontsize=7, loc="lower left")
    for a in (am, ap):
        a.grid(True, which="both", lw=0.3)
    return fig


def nyquist_plot(data: NyquistData, ax=None, *, zoom: float = 3.0):
    """Nyquist curves zoomed around -1 with the unit circle and the worst-case Ms circle."""
    from matplotlib.patches import Circle

    fig, (a,) = _axes(ax, 1, figsize=(6.0, 6.0))
    for i in range(data.response.shape[0]):
        r = data.response[i]
        a.plot(r.real, r.imag, color=_GREY, lw=0.5, zorder=1)
    for c, i in zip(_COLOURS, data.highlight, strict=False):
        r = data.response[i]
        a.plot(r.real, r.imag, color=c, lw=1.6, label=data.labels[i], zorder=3)
        a.plot(r.real, -r.imag, color=c, lw=0.8, ls=":", zorder=2)
    a.add_patch(Circle((0, 0), 1.0, fill=False, ls="--", color="k", lw=0.8, label="|L| = 1"))
    if np.isfinite(data.circle_radius):
        a.add_patch(
            Circle(
                (-1, 0),
                data.circle_radius,
                fill=True,
                alpha=0.25,
                color="tab:red",
                label=f"worst Ms = {data.ms:.2f} (radius 1/Ms)",
            )
        )
    if data.ms_limit:
        a.add_patch(
            Circle(
                (-1, 0),
                1.0 / data.ms_limit,
                fill=False,
                color="tab:red",
                ls="-.",
                label=f"Ms limit {data.ms_limit:g}",
            )
        )
    a.plot(-1, 0, "k+", ms=10, mew=2)
    a.set_xlim(-1 - zoom / 1.5, -1 + zoom / 1.5)
    a.set_ylim(-zoom / 1.5, zoom / 1.5)
    a.set_aspect("equal")
    a.axhline(0, color="k", lw=0.4)
    a.axvline(0, color="k", lw=0.4)
    a.set_xlabel("Re L")
    a.set_ylabel("Im L")
    a.set_title("Nyquist (solid w > 0, dotted w < 0), zoomed around -1", fontsize=9)
    a.legend(fontsize=7, loc="upper left")
    a.grid(True, lw=0.3)
    return fig


def sensitivity_plot(data: SensitivityData, ax=None):
    """``|S|`` and ``|T|`` over the family, with the Ms limit line."""
    fig, (a_s, a_t) = _axes(ax, 2, sharex=True, figsize=(7.5, 6.0))
    for key, a, name in ((data.s_db, a_s, "|S|"), (data.t_db, a_t, "|T|")):
        for i in range(key.shape[0]):
            a.semilogx(data.omega, key[i], color=_GREY, lw=0.5, zorder=1)
        for c, i in zip(_COLOURS, data.highlight, strict=False):
            a.semilogx(data.omega, key[i], color=c, lw=1.6, label=data.labels[i], zorder=3)
        a.axhline(0.0, color="k", lw=0.6)
        if data.ms_limit:
            lim = 20 * math.log10(data.ms_limit)
            a.axhline(lim, color="tab:red", ls="--", lw=1.0, label=f"Ms limit {data.ms_limit:g}")
        peak = np.nanmax(np.where(np.isfinite(key), key, np.nan))
        a.set_ylabel(f"{name} (dB)")
        a.set_title(f"{name}: worst peak {peak:.1f} dB ({10 ** (peak / 20):.2f})", fontsize=9)
        finite = key[np.isfinite(key)]
        if finite.size:
            a.set_ylim(max(finite.min(), -60) - 3, min(finite.max(), 40) + 3)
        a.grid(True, which="both", lw=0.3)
    a_s.legend(fontsize=7, loc="lower right")
    a_t.set_xlabel("frequency (rad/s)")
    return fig


def step_plot(data: StepData, ax=None):
    """Joint angle and PID torque after a reference step, one line per representative plant."""
    fig, (ay, au) = _axes(ax, 2, sharex=True, figsize=(7.5, 5.5))
    t_ms = data.time * 1e3
    for c, i in zip(_COLOURS * 4, range(data.angle.shape[0]), strict=False):
        tag = "" if data.stable[i] else " (UNSTABLE)"
        y = np.clip(data.angle[i], -10 * abs(data.amplitude), 10 * abs(data.amplitude))
        ay.plot(t_ms, y, color=c, lw=1.4, label=data.labels[i] + tag)
        au.plot(t_ms, data.torque[i], color=c, lw=1.2)
    ay.axhline(data.amplitude, color="k", ls="--", lw=0.8, label="reference")
    ay.set_ylabel("joint angle (rad)")
    ay.set_title(
        f"Reference step of {data.amplitude:g} rad, Kp {data.gains[0]:g} Ki {data.gains[1]:g} "
        f"Kd {data.gains[2]:g} (derivative on measurement)",
        fontsize=9,
    )
    lim = 3 * abs(data.amplitude) if data.amplitude else 1.0
    top = min(np.nanmax(np.abs(data.angle)) * 1.1, lim) if data.angle.size else lim
    ay.set_ylim(-0.2 * top, max(top, abs(data.amplitude) * 1.2))
    au.set_ylabel("PID torque (N m)")
    au.set_xlabel("time (ms)")
    ay.legend(fontsize=7, loc="lower right")
    for a in (ay, au):
        a.grid(True, lw=0.3)
    return fig


def margin_map_plot(data: MarginMapData, ax=None):
    """Heatmaps of worst-case gain margin (dB) and phase margin (deg) over Kp-Kd.

    Unstable cells are left blank over a hatched background; the certified box is drawn as a
    rectangle, the nominal gains as a star and the hand-tuned gains as a cross.
    """
    from matplotlib.patches import Rectangle

    fig, axes = _axes(ax, 2, figsize=(11.0, 4.6), ncols=2)
    specs = (
        (data.gain_margin_db, "worst gain margin (dB)", -20.0, 20.0, "RdBu"),
        (data.phase_margin_deg, "worst phase margin (deg)", 0.0, 90.0, "magma"),
    )
    ext = _edges(data.kp), _edges(data.kd)
    for a, (vals, title, vmin, vmax, cmap) in zip(axes, specs, strict=True):
        a.add_patch(
            Rectangle(
                (ext[0][0], ext[1][0]),
                ext[0][-1] - ext[0][0],
                ext[1][-1] - ext[1][0],
                facecolor="white",
                edgecolor="0.5",
                hatch="///",
                lw=0,
                zorder=0,
                label="unstable",
            )
        )
        shown = np.ma.masked_where(
            ~data.stable | ~np.isfinite(np.nan_to_num(vals, posinf=vmax)), vals
        )
        mesh = a.pcolormesh(
            ext[0], ext[1], np.ma.clip(shown, vmin, vmax), cmap=cmap, vmin=vmin, vmax=vmax, zorder=1
        )
        fig.colorbar(mesh, ax=a, label=title)
        if data.box is not None:
            lo, hi = data.box
            a.add_patch(
                Rectangle(
                    (lo[0], lo[2]),
                    hi[0] - lo[0],
                    hi[2] - lo[2],
                    fill=False,
                    edgecolor="cyan",
                    lw=2.0,
                    zorder=3,
                    label=f"certified box (Ki {lo[1]:g}..{hi[1]:g})",
                )
            )
        if data.nominal is not None:
            a.plot(
                data.nominal[0],
                data.nominal[2],
                "*",
                color="white",
                mec="k",
                ms=14,
                zorder=4,
                label="nominal",
            )
        if data.hand_tuned is not None:
            a.plot(
                data.hand_tuned[0],
                data.hand_tuned[2],
                "X",
                color="tab:red",
                mec="k",
                ms=10,
                zorder=4,
                label="hand-tuned",
            )
        a.set_xlabel("Kp (N m/rad)")
        a.set_ylabel("Kd (N m s/rad)")
        a.set_title(f"{title} at Ki {data.ki:g}", fontsize=9)
        a.legend(fontsize=7, loc="upper right", framealpha=0.85)
    fig.tight_layout()
    return fig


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
            return self._num, self._den

        def take(self, rows: slice) -> PIDPlantLoops:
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


def _axes(ax, count: int, *, sharex: bool = False, figsize=(7, 5), ncols: int = 1):
    if ax is not None:
        axes = list(np.atleast_1d(ax).ravel())
        if len(axes) != count:
            raise ToolkitInputError(f"this plot needs {count} axes, got {len(axes)}")
        return axes[0].figure, axes
    from matplotlib.figure import Figure  # Agg canvas, no pyplot state, no show()

    fig = Figure(figsize=figsize, layout="constrained" if ncols == 1 else None)
    shape = (1, ncols) if ncols > 1 else (count, 1)
    axes = fig.subplots(*shape, sharex=sharex, squeeze=False).ravel()
    return fig, list(axes)


def _edges(centres: np.ndarray) -> np.ndarray:
    step = centres[1] - centres[0] if centres.size > 1 else 1.0
    return np.concatenate([centres - step / 2, centres[-1:] + step / 2])


def _num(x, unit: str) -> str:
    v = float(np.asarray(x))
    if math.isnan(v):
        return "-"
    return "inf" if math.isinf(v) else f"{v:.1f} {unit}"
