"""Tests of :mod:`toolkit.margins`: textbook values, python-control agreement, stability tests."""

from __future__ import annotations

import math
import warnings

import control as ct
import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.optimize import brentq

from toolkit.errors import ToolkitInputError
from toolkit.margins import (
    Margins,
    TransferFunctionLoops,
    closed_loop_poles,
    is_stable,
    margins,
)
from toolkit.margins.grid import log_grid

S = ct.tf("s")


def _m(sys: ct.TransferFunction) -> Margins:
    return margins(TransferFunctionLoops.from_control(sys))


def _db(gain: float) -> float:
    return 20.0 * math.log10(gain)


@pytest.mark.parametrize("k", [0.5, 2.0, 5.0])
def test_third_order_integrator(k: float) -> None:
    m = _m(k / (S * (S + 1) * (S + 2)))
    assert_allclose(m.phase_crossover_rad_s, math.sqrt(2), rtol=1e-9)
    assert_allclose(m.gain_margin_db, _db(6.0 / k), rtol=1e-9)
    # |L(j wc)| = 1: wc^2 (wc^2 + 1)(wc^2 + 4) = k^2
    wc = math.sqrt(np.roots([1, 5, 4, -(k**2)]).real.max())
    assert_allclose(m.gain_crossover_rad_s, wc, rtol=1e-9)
    pm = 180 - 90 - math.degrees(math.atan(wc) + math.atan(wc / 2))
    assert_allclose(m.phase_margin_deg, pm, rtol=1e-9)
    assert bool(m.stable) == (k < 6)


def test_triple_lag() -> None:
    m = _m(4.0 / (S + 1) ** 3)  # -180 deg at w = sqrt(3), |L| = 4/8 there
    assert_allclose(m.phase_crossover_rad_s, math.sqrt(3), rtol=1e-9)
    assert_allclose(m.gain_margin_db, _db(2.0), rtol=1e-9)
    wc = math.sqrt(4 ** (2 / 3) - 1)
    assert_allclose(m.phase_margin_deg, 180 - 3 * math.degrees(math.atan(wc)), rtol=1e-9)


def test_second_order_no_phase_crossover() -> None:
    # python-control gh-784: older releases reported gm ~ 1e-16 here instead of inf
    wn, zeta = 2.0, 0.3
    m = _m(wn**2 / (S * (S + 2 * zeta * wn)))
    assert m.gain_margin_db == np.inf
    assert np.isnan(m.phase_crossover_rad_s)
    wc = wn * math.sqrt(math.sqrt(1 + 4 * zeta**4) - 2 * zeta**2)
    assert_allclose(m.gain_crossover_rad_s, wc, rtol=1e-9)
    assert_allclose(m.phase_margin_deg, math.degrees(math.atan(2 * zeta * wn / wc)), rtol=1e-9)


@pytest.mark.parametrize("k", [1e-6, 1.0, 4.0, 1e5])
def test_integrator_and_delay_margin(k: float) -> None:
    m = _m(k / S)
    assert_allclose(m.phase_margin_deg, 90.0)
    assert_allclose(m.gain_crossover_rad_s, k, rtol=1e-9)
    assert_allclose(m.delay_margin_s, (math.pi / 2) / k, rtol=1e-9)
    assert m.gain_margin_db == np.inf
    assert_allclose(m.ms, 1.0, rtol=1e-6)


def test_delay_margin_double_pole() -> None:
    m = _m(1 / (S * (S + 1)))
    wc = math.sqrt((math.sqrt(5) - 1) / 2)
    assert_allclose(m.delay_margin_s, (math.pi / 2 - math.atan(wc)) / wc, rtol=1e-9)


@pytest.mark.parametrize("k", [0.5, 2.0])
def test_open_loop_unstable(k: float) -> None:
    m = _m(k * (S + 1) / (S * (S - 1)))  # char. poly s^2 + (k-1) s + k
    assert bool(m.stable) == (k > 1)
    assert_allclose(m.phase_crossover_rad_s, 1.0, rtol=1e-9)  # L(j) = -k
    assert_allclose(m.gain_margin_db, -_db(k), rtol=1e-9)
    if k < 1:
        assert m.delay_margin_s == 0.0


def test_several_gain_crossovers() -> None:
    sys = 0.8 / (S * (S**2 / 25 + 0.1 * S / 5 + 1))  # |L| = 1 near 0.8 and twice near 5
    gm, pm, sm, _, wgc, _ = ct.stability_margins(sys)
    all_wc = ct.stability_margins(sys, returnall=True)[4]
    assert len(all_wc) == 3
    m = _m(sys)
    assert_allclose([m.phase_margin_deg, m.gain_crossover_rad_s], [pm, wgc], rtol=1e-8)
    assert_allclose([m.gain_margin_db, 1 / m.ms], [_db(gm), sm], rtol=1e-8)
    assert bool(m.stable) == bool(np.all(ct.poles(ct.feedback(sys)).real < 0))


def _resonant(wn: float, zeta_num: float, zeta_den: float) -> ct.TransferFunction:
    """A resonance (``zeta_num > zeta_den``: a bump of ``|L|`` at ``wn``) or a notch (a dip)."""
    return (S**2 + 2 * zeta_num * wn * S + wn**2) / (S**2 + 2 * zeta_den * wn * S + wn**2)


def _grid_abs(sys: ct.TransferFunction, near: float) -> np.ndarray:
    """``|L|`` at the engine's grid points within 10% of ``near``."""
    loops = TransferFunctionLoops.from_control(sys)
    lo, hi = loops.frequency_band()
    w = np.exp(log_grid(lo, hi, hi * 100, 40, False))
    w = w[np.abs(w / near - 1) < 0.1]
    return np.abs(loops.frequency_response(w)[0])


@pytest.mark.parametrize(
    ("loop", "hidden"),
    [
        # |L| peaks at 1.01 between grid points sampled at <= 0.84 (crossovers 5.065, 5.082)
        (
            1.26315 * _resonant(5.075, 0.02, 0.01) * 4 / ((S / 3 + 1) * (S + 0.4) * (S / 200 + 1)),
            "bump",
        ),
        # |L| dips to 0.99 between grid points sampled at >= 1.08 (crossovers 5.044, 5.057)
        (3.0709 * _resonant(5.05, 0.008, 0.02) * (S + 20) / (S * (S + 0.4) * (S / 200 + 1)), "dip"),
    ],
)
def test_gain_crossovers_hidden_between_grid_points(loop: ct.TransferFunction, hidden: str):
    grid = _grid_abs(loop, 5.06)
    assert (grid < 1).all() if hidden == "bump" else (grid > 1).all()  # no sign change
    _, pm, _, _, wgc, _ = ct.stability_margins(loop)
    _, pms, _, _, wcs, _ = ct.stability_margins(loop, returnall=True)
    assert np.sum(np.abs(wcs / 5.06 - 1) < 0.01) == 2  # python-control finds both
    m = _m(loop)
    assert_allclose([m.phase_margin_deg, m.gain_crossover_rad_s], [pm, wgc], rtol=1e-8)
    assert abs(m.gain_crossover_rad_s / 5.06 - 1) < 0.01  # the smallest PM is the hidden one
    dm = np.min(np.deg2rad(np.remainder(pms, 360)) / wcs)
    assert_allclose(m.delay_margin_s, dm if m.stable else 0.0, rtol=1e-8)


def test_touch_of_unit_gain_is_a_crossover() -> None:
    """|L| = 2w / (1 + w^2) <= 1 touches 1 at w = 1 (a double root), where L = -j: PM 90."""
    m = _m(2 * S * (1 - S) / (S + 1) ** 3)
    assert_allclose(m.gain_crossover_rad_s, 1.0, rtol=1e-7)
    assert_allclose(m.phase_margin_deg, 90.0, rtol=1e-7)
    # python-control drops the double root here: np.roots returns it as a complex pair
    assert ct.stability_margins(2 * S * (1 - S) / (S + 1) ** 3)[1] == np.inf


def test_negative_dc_gain_crossover_at_zero() -> None:
    m = _m(-0.5 / (S + 1))  # python-control also reports the w = 0 crossing
    assert m.phase_crossover_rad_s == 0.0
    assert_allclose(m.gain_margin_db, _db(2.0))


def test_solo12_swing_knee_touch_is_python_control_s() -> None:
    """The "touch" of the Solo12 swing knee box: python-control's discrete 'poly' method
    reports |L| = 1 twice at 16.6 rad/s (PM 42-45 deg) for Kp 1.33, Ki 41, Kd 0.136, where its
    own evaluation gives |L| = 6.2-7.6. It keeps the roots of num(z) num(1/z) - den(z) den(1/z)
    within eps**(1/n) (0.027 here) of |z| = 1, and a reciprocal pair at |z| = 1 +- 0.005 passes.
    On its crossovers with |L| = 1 our phase margin agrees with it."""
    from toolkit.loops import family_margins
    from toolkit.pid import PIDConfig, pid_transfer_function
    from toolkit.plants import LinearizationConfig, linearize
    from toolkit.robots import load_robot

    config = LinearizationConfig(gait_samples=1, payload_fractions=())
    fam = linearize(load_robot("solo12"), config)["KFE"].phase("swing")
    gains = np.array([1.33, 41.0, 0.136])
    m = family_margins(gains[None], fam)
    pid = pid_transfer_function(gains, PIDConfig(dt=fam.dt))
    n_spurious = 0
    for j, plant in enumerate(fam):
        loop = pid * plant.discrete_tf()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            _, pm, _, _, wgc, _ = ct.stability_margins(loop, returnall=True)
        mag = np.abs(loop(np.exp(1j * wgc * fam.dt)))
        real = np.abs(mag - 1) < 1e-6
        if not real.all():  # the spurious ones: near 16.6 rad/s, |L| > 5, PM < 45 deg
            assert np.all(np.abs(wgc[~real] / 16.6 - 1) < 0.01) and mag[~real].min() > 5
            assert pm[~real].min() < 45
            n_spurious += 1
        i = np.argmin(np.abs(pm[real]))
        assert_allclose(m.phase_margin_deg[0, j], pm[real][i], rtol=1e-6)
        assert_allclose(m.gain_crossover_rad_s[0, j], wgc[real][i], rtol=1e-8)
        assert m.phase_margin_deg[0, j] > 60
    assert n_spurious >= 5


def _discrete_pd_loop(kp: float, kd: float, dt: float) -> ct.TransferFunction:
    plant = ct.c2d(1 / S**2, dt)  # ZOH of a double integrator
    pd = ct.tf([kp + kd / dt, -kd / dt], [1, 0], dt)
    return plant * pd * ct.tf([1], [1, 0], dt)  # one-sample computation delay


def test_discrete_near_nyquist() -> None:
    dt = 1e-3
    sys = _discrete_pd_loop(4e4, 300.0, dt)
    m = _m(sys)
    # independent reference: bracket Im L = 0 on a dense grid below pi/dt, then brentq
    f = lambda w: complex(sys(np.exp(1j * w * dt))).imag  # noqa: E731
    ws = np.linspace(1.0, math.pi / dt * (1 - 1e-9), 200_001)
    im = np.array([complex(v).imag for v in sys(np.exp(1j * ws * dt))])
    re = np.array([complex(v).real for v in sys(np.exp(1j * ws * dt))])
    i = np.flatnonzero((np.sign(im[1:]) != np.sign(im[:-1])) & (re[1:] < 0))
    w180 = np.array([brentq(f, ws[j], ws[j + 1], xtol=1e-13) for j in i])
    gms = -20 * np.log10(np.abs([complex(sys(np.exp(1j * w * dt))) for w in w180]))
    nyq = complex(sys(-1.0)).real
    if nyq < 0:  # python-control never reports z = -1; we do (module docstring)
        w180, gms = np.append(w180, math.pi / dt), np.append(gms, -_db(-nyq))
    best = np.argmin(np.abs(gms))
    assert_allclose(m.gain_margin_db, gms[best], atol=1e-6)
    assert_allclose(m.phase_crossover_rad_s, w180[best], rtol=1e-8)
    assert bool(m.stable) == bool(np.all(np.abs(ct.poles(ct.feedback(sys))) < 1))


def test_discrete_crossover_exactly_at_nyquist() -> None:
    m = margins(TransferFunctionLoops([0.5], [1.0, 0.5], dt=0.1))  # L(-1) = -1
    assert_allclose(m.phase_crossover_rad_s, math.pi / 0.1)
    assert_allclose(m.gain_margin_db, 0.0, atol=1e-12)


def _random_continuous(rng: np.random.Generator, n: int) -> list[ct.TransferFunction]:
    out = []
    for _ in range(n):
        poles = [
            -rng.uniform(0.1, 20) if rng.random() < 0.7 else complex(-rng.uniform(1.0, 3), 5)
            for _ in range(rng.integers(1, 4))
        ]
        den = np.real(np.poly([p for q in poles for p in ([q, np.conj(q)] if q.imag else [q])]))
        if rng.random() < 0.6:
            den = np.polymul(den, [1, 0])
        num = np.atleast_1d(np.real(np.poly(-rng.uniform(0.05, 10, rng.integers(0, len(den) - 1)))))
        gain = 10 ** rng.uniform(-1, 2) * den[-1 if den[-1] else -2] / num[-1]
        out.append(ct.tf(gain * num, den))
    return out


def _compare(systems: list[ct.TransferFunction], m: Margins) -> int:
    checked = 0
    for sys, rec in zip(systems, m.to_records(), strict=True):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            warnings.simplefilter("ignore", RuntimeWarning)
            gm, pm, sm, wpc, _, _ = ct.stability_margins(sys)
        if np.isfinite(gm) and gm > 0:
            assert abs(rec["gain_margin_db"] - _db(gm)) < 0.05, (sys, rec)
        else:
            assert rec["gain_margin_db"] == np.inf or wpc == 0, (sys, rec)
        if np.isfinite(pm):
            assert abs(rec["phase_margin_deg"] - pm) < 0.1, (sys, rec)
        else:
            assert rec["phase_margin_deg"] == np.inf, (sys, rec)
        # python-control reports interior minima only; lightly damped peaks narrower than the
        # grid spacing (damping < ~0.05) can be missed by the grid, hence damping >= 0.2 above
        if np.isfinite(sm) and sm < 1:
            assert_allclose(1 / rec["ms"], sm, rtol=1e-3, err_msg=str(sys))
        checked += 1
    return checked


def test_agrees_with_python_control_continuous() -> None:
    systems = _random_continuous(np.random.default_rng(1), 1000)
    assert _compare(systems, margins(TransferFunctionLoops.from_control(systems))) == 1000


def _dense_reference(sys: ct.TransferFunction, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Phase margins at all |L| = 1 crossings on a 400,000-point log grid up to pi/dt."""
    w = np.geomspace(1e-4, math.pi / dt, 400_000)
    z = np.exp(1j * w * dt)
    lv = np.polyval(sys.num[0][0], z) / np.polyval(sys.den[0][0], z)
    i = np.flatnonzero(np.diff(np.sign(np.abs(lv) - 1)))
    return w[i], np.remainder(np.angle(lv[i], deg=True), 360) - 180


def test_agrees_with_python_control_discrete() -> None:
    rng = np.random.default_rng(2)
    systems, dts = [], []
    for _ in range(100):
        dt = 10 ** rng.uniform(-3, -1.5)
        systems.append(ct.c2d(_random_continuous(rng, 1)[0], dt, "zoh"))
        dts.append(dt)
    ms = [margins(TransferFunctionLoops.from_control([s])) for s in systems]
    n_pc = 0
    for sys, dt, m in zip(systems, dts, ms, strict=True):
        rec = m.to_records()[0]
        w_c, pms = _dense_reference(sys, dt)
        ref_pm = pms[np.argmin(np.abs(pms))] if w_c.size else np.inf
        if w_c.size <= 4:  # an independent brute-force check of every loop
            assert abs(rec["phase_margin_deg"] - ref_pm) < 0.1 or ref_pm == rec["phase_margin_deg"]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # 'best' falls back to 'frd' with a UserWarning
            try:
                gm, pm, *_ = ct.stability_margins(sys)
            except ValueError:  # ... and that fallback fails on integrators
                continue
        # python-control's discrete 'poly' roots are sometimes wrong (spurious |L| = 1
        # crossings, gh-465 / gh-523): compare only where it agrees with the brute force
        if not (abs(pm - ref_pm) < 0.1 or pm == ref_pm):
            continue
        n_pc += 1
        if np.isfinite(pm):
            assert abs(rec["phase_margin_deg"] - pm) < 0.1, (sys, rec)
        if np.isfinite(gm) and 0 < rec["phase_crossover_rad_s"] < math.pi / dt * (1 - 1e-6):
            assert abs(rec["gain_margin_db"] - _db(gm)) < 0.05, (sys, rec)
    assert n_pc >= 50


@pytest.mark.parametrize("dt", [0.0, 0.1])
def test_is_stable_against_roots(dt: float) -> None:
    rng = np.random.default_rng(3)
    for deg in range(1, 7):
        roots = rng.normal(-0.3 if dt == 0 else 0, 1.0, (400, deg)) * (1 if dt == 0 else 0.8)
        coef = np.array([np.real(np.poly(r)) for r in roots])
        coef *= rng.uniform(0.1, 10, (400, 1))
        ref = np.array(
            [
                np.all(np.roots(c).real < 0) if dt == 0 else np.all(np.abs(np.roots(c)) < 1)
                for c in coef
            ]
        )
        assert (is_stable(coef, dt) == ref).all()
        # leading zeros (lower degree rows) are accepted
        padded = np.concatenate([np.zeros((400, 2)), coef], axis=1)
        assert (is_stable(padded, dt) == ref).all()


def test_closed_loop_poles_and_stable_batch() -> None:
    loops = TransferFunctionLoops([[0, 0, 2.0], [0, 1.0, 0.0]], [[1.0, 3.0, 0.0], [1.0, 1.0, 0.0]])
    poles = closed_loop_poles(loops)
    assert_allclose(np.sort_complex(poles[0]), [-2, -1], atol=1e-12)
    assert np.isnan(poles[1]).sum() == 1  # s/(s(s+1)): the common s is cancelled
    m = margins(loops)
    assert m.stable.tolist() == [True, True]


def test_worst_getitem_records_shape() -> None:
    ks = np.array([[1.0, 2.0, 4.0], [0.5, 1.0, 8.0]])
    den = np.broadcast_to([1.0, 3.0, 2.0, 0.0], (2, 3, 4))
    m = margins(TransferFunctionLoops(ks[..., None], den))
    assert m.gain_margin_db.shape == (2, 3)
    w = m.worst()
    assert w.gain_margin_db.shape == (2,)
    assert_allclose(w.gain_margin_db, [_db(6 / 4), _db(6 / 8)], rtol=1e-9)
    assert w.stable.tolist() == [True, False]
    assert m[1, 2].gain_margin_db == w.gain_margin_db[1]
    recs = m.to_records()
    assert len(recs) == 6 and isinstance(recs[0]["ms"], float)


def test_bad_input() -> None:
    with pytest.raises(ToolkitInputError, match="num"):
        TransferFunctionLoops([np.nan, 1.0], [1.0, 1.0])
    with pytest.raises(ToolkitInputError, match="batch shapes"):
        TransferFunctionLoops(np.ones((3, 2)), np.ones((4, 2)))
    with pytest.raises(ToolkitInputError, match="dt"):
        TransferFunctionLoops([1.0], [1.0, 1.0], dt=-1.0)
    with pytest.raises(ToolkitInputError, match="char_poly"):
        is_stable(np.array([[1.0, np.nan]]), 0.0)
    with pytest.raises(ToolkitInputError, match="dt"):
        is_stable(np.array([[1.0, 1.0]]), -0.1)


@pytest.mark.parametrize("k", [5.9, 5.99, 5.999])
def test_sharp_sensitivity_peak_near_instability(k: float) -> None:
    """Ms in the hundreds to thousands: the peak search must converge, not stop short."""
    sys = k / (S * (S + 1) * (S + 2))  # gain margin 6 / k: unstable at k = 6
    sm = ct.stability_margins(sys)[2]  # python-control: min |1 + L| from polynomial roots
    m = _m(sys)
    assert 1 / m.ms > 0 and m.ms > 50
    assert_allclose(1 / m.ms, sm, rtol=1e-8)
