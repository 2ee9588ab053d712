"""The law's one state-space form (toolkit.pid_ss) against DiscretePID, sample by sample.

What the model assumes: no torque saturation. The anti-windup (conditional integration and
the clamp of the integral to the torque limit) is not modelled, so the state-space form is the
law exactly, to rounding, for as long as no joint saturates; every test here checks that it
stays unsaturated. Across a switch of gains or of plant the model keeps the physical state
``[q, qdot, y_prev, v, I, w_1..w_d]`` (nothing is reset), as DiscretePID does; with ``I``
storing ``Ki * integral(e)`` a gain change is bumpless in both.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.linalg import expm

from toolkit.certify.casadi_loop import _symbolic_loop
from toolkit.errors import ToolkitInputError
from toolkit.pid import DiscretePID, PIDConfig, PIDGains, pid_frequency_response
from toolkit.pid_ss import pid_closed_loop, pid_state_space, reference_step
from toolkit.plants import zoh_joint_plant

SWING = (0.002, 2e-3, 0.12)  # Solo12-like: J, b, k
STANCE = (0.012, 2e-3, -3.4)  # open-loop unstable
LIMIT = 1e6  # far above every torque below: the runs stay unsaturated
#: (first sample, gains) of the schedule; Ki goes to 0 and back, Kd changes.
SCHEDULE = [
    (0, (10.0, 3.0, 0.43)),
    (90, (10.0, 0.0, 0.43)),
    (170, (6.0, 0.0, 0.2)),
    (260, (6.0, 8.0, 0.2)),
    (330, (12.0, 8.0, 0.5)),
]
PLANT_SWITCH = 225  # stance until here, swing after (the trot's phase length)
STEPS = 450


def _zoh(inertia: float, damping: float, stiffness: float, dt: float):
    big = np.zeros((3, 3))
    big[0, 1] = 1.0
    big[1] = [-stiffness / inertia, -damping / inertia, 1.0 / inertia]
    e = expm(big * dt)
    return e[:2, :2], e[:2, 2:]


def _signals(steps: int):
    rng = np.random.default_rng(1)
    t = np.arange(steps) * 1e-3
    ref = 0.2 * np.sin(7.0 * t) + 0.05 * np.sign(np.sin(40.0 * t))
    rate = 1.4 * np.cos(7.0 * t)
    ff = 0.05 * rng.normal(size=steps)
    return ref, rate, ff


def _gains_at(k: int) -> np.ndarray:
    return np.array([g for start, g in SCHEDULE if start <= k][-1])


@pytest.mark.parametrize("delay", [0, 1, 2])
@pytest.mark.parametrize("cutoff", [200.0, None])
def test_state_space_is_discrete_pid_through_gain_and_plant_switches(delay, cutoff):
    cfg = PIDConfig(dt=0.001, derivative_cutoff_hz=cutoff, delay_samples=delay)
    plants = {"stance": _zoh(*STANCE, cfg.dt), "swing": _zoh(*SWING, cfg.dt)}
    ref, rate, ff = _signals(STEPS)
    x0 = np.array([0.05, -0.3])
    pid = DiscretePID(PIDGains(*_gains_at(0)), n=1, torque_limit=LIMIT, config=cfg)
    pid.reset(x0[:1])
    x_pid, x_ss = x0.copy(), x0.copy()
    xc = np.zeros(3 + delay)
    xc[0] = x0[0]  # [y_prev, v, I, w_1..w_d] after reset(y0)
    worst = {"torque": 0.0, "plant": 0.0, "integral": 0.0, "filter": 0.0}
    for k in range(STEPS):
        g = _gains_at(k)
        pid.set_gains(PIDGains(*g))  # bumpless: only the gains change, the state is kept
        ac, bc, cc, dc = pid_state_space(g, cfg)
        ad, bd = plants["stance" if k < PLANT_SWITCH else "swing"]
        tau_pid = pid.step(np.array([ref[k]]), x_pid[:1], np.array([rate[k]]), np.array([ff[k]]))
        w = np.array([x_ss[0], ref[k], rate[k], ff[k]])
        tau_ss = cc @ xc + dc @ w
        xc = ac @ xc + bc @ w
        assert not pid.saturated.any()
        x_pid = ad @ x_pid + bd[:, 0] * tau_pid[0]
        x_ss = ad @ x_ss + bd[:, 0] * tau_ss[0]
        worst["torque"] = max(worst["torque"], abs(tau_pid[0] - tau_ss[0]))
        worst["plant"] = max(worst["plant"], np.abs(x_pid - x_ss).max())
        worst["integral"] = max(worst["integral"], abs(pid.integral[0] - xc[2]))
        worst["filter"] = max(worst["filter"], abs(pid._v[0] - xc[1]))
    assert max(worst.values()) <= 1e-12, worst
    assert abs(pid.integral[0]) > 1e-3  # the integral moved, and was held while ki = 0


@pytest.mark.parametrize("delay", [0, 1, 3])
def test_closed_loop_is_discrete_pid_on_the_switched_plant(delay):
    cfg = PIDConfig(dt=0.001, delay_samples=delay)
    plants = {"stance": _zoh(*STANCE, cfg.dt), "swing": _zoh(*SWING, cfg.dt)}
    ref, _, _ = _signals(STEPS)
    x0 = np.array([0.02, 0.4])
    pid = DiscretePID(PIDGains(*_gains_at(0)), n=1, torque_limit=LIMIT, config=cfg)
    pid.reset(x0[:1])
    x_pid = x0.copy()
    z = np.zeros(2 + 3 + delay)
    z[:2], z[2] = x0, x0[0]
    worst = 0.0
    for k in range(STEPS):
        g = _gains_at(k)
        pid.set_gains(PIDGains(*g))
        ad, bd = plants["stance" if k < PLANT_SWITCH else "swing"]
        a, b_r = pid_closed_loop(ad, bd, g, cfg)
        tau = pid.step(np.array([ref[k]]), x_pid[:1])
        assert not pid.saturated.any()
        x_pid = ad @ x_pid + bd[:, 0] * tau[0]
        z = a @ z + b_r[:, 0] * ref[k]
        worst = max(worst, np.abs(z[:2] - x_pid).max(), abs(z[4] - pid.integral[0]))
    assert worst <= 1e-12


def test_reference_step_is_discrete_pid_on_the_zoh_plant():
    cfg = PIDConfig(dt=0.001)
    gains = np.array([[10.0, 3.0, 0.43], [5.0, 0.0, 0.25]])
    plants = [STANCE, SWING]
    pn, pd = (np.array(x) for x in zip(*(zoh_joint_plant(*p, cfg.dt) for p in plants), strict=True))
    angle, torque = reference_step(gains, pn, pd, cfg, 300, 0.1)
    for i, g in enumerate(gains):
        for m, plant in enumerate(plants):
            ad, bd = _zoh(*plant, cfg.dt)
            pid = DiscretePID(PIDGains(*g), 1, LIMIT, cfg)
            x, ys, taus = np.zeros(2), [], []
            for _ in range(300):
                ys.append(x[0])
                taus.append(pid.step(np.array([0.1]), x[:1])[0])
                x = ad @ x + bd[:, 0] * taus[-1]
            # The plant enters through its ZOH polynomials (rounded coefficients), the
            # simulation through expm: agreement to 1e-11 of the peak torque.
            scale = np.abs(taus).max()
            assert np.abs(torque[i, m] - taus).max() <= 1e-11 * scale
            assert np.abs(angle[i, m] - ys).max() <= 1e-11 * np.abs(ys).max()
    assert torque[:, :, 0].tolist() == [[0.0, 0.0], [0.0, 0.0]]  # one sample of delay
    peaks = reference_step(gains, pn, pd, cfg, 300, 0.1, peak=True)
    np.testing.assert_array_equal(peaks[1], np.abs(torque).max(axis=-1))
    np.testing.assert_array_equal(peaks[0], np.abs(angle).max(axis=-1))


def test_state_space_refuses_bad_input():
    with pytest.raises(ToolkitInputError, match="discrete"):
        pid_state_space([1.0, 0.0, 0.0], PIDConfig(dt=0.0))
    with pytest.raises(ToolkitInputError, match="integral=False"):
        pid_state_space([1.0, 2.0, 0.0], PIDConfig(), integral=False)
    with pytest.raises(ToolkitInputError, match="shape"):
        pid_state_space([1.0, 2.0], PIDConfig())
    with pytest.raises(ToolkitInputError, match="strictly proper"):
        reference_step([[1.0, 0.0, 0.0]], [[1.0, 0.0, 0.0]], [[1.0, -2.0, 1.0]], PIDConfig(), 5)


def _casadi_loop(num: np.ndarray, den: np.ndarray, cfg: PIDConfig, gains, omega) -> np.ndarray:
    g_sym, w_sym = ca.SX.sym("g", 3), ca.SX.sym("w")
    re, im = _symbolic_loop(g_sym, w_sym, num, den, cfg)
    fn = ca.Function("loop", [g_sym, w_sym], [re, im]).map(len(omega))
    out = np.empty((len(gains), len(omega)), dtype=complex)
    for i, g in enumerate(gains):
        r, m = fn(ca.repmat(ca.DM(g), 1, len(omega)), ca.DM(omega).T)
        out[i] = np.asarray(r).ravel() + 1j * np.asarray(m).ravel()
    return out


@pytest.mark.parametrize("delay", [0, 1, 2])
def test_casadi_loop_is_the_law_times_the_plant(delay):
    """casadi_loop._symbolic_loop (the adversarial search's CasADi form) against the law."""
    cfg = PIDConfig(dt=0.001, delay_samples=delay)
    rng = np.random.default_rng(3)
    gains = rng.uniform([0.0, 0.0, 0.0], [20.0, 60.0, 1.0], (40, 3))
    gains[:5, 1] = 0.0
    # From 1 rad/s: below, z - 1 itself is ill-conditioned (cos(w dt) - 1 cancels) and
    # either evaluation carries ~1e-16 / (w dt) of rounding.
    omega = np.geomspace(1.0, 0.999 * np.pi / cfg.dt, 60)
    law = pid_frequency_response(gains, omega, cfg)  # (40, 60)
    # The law alone (unit plant): 1e-12 relative at every (gains, frequency) point.
    unit = np.array([0.0, 0.0, 1.0])
    got = _casadi_loop(unit, unit, cfg, gains, omega)
    nonzero = np.abs(law) > 0
    assert np.array_equal(got[~nonzero], law[~nonzero])
    assert (np.abs(got - law)[nonzero] / np.abs(law)[nonzero]).max() <= 1e-12
    # With the plants: the same up to the plant's own evaluation (ill-conditioned near a
    # lightly damped or unstable pole, where the two orders of evaluation part at ~1e-11).
    for plant in (STANCE, SWING, (0.0009, 0.0, 0.35)):
        num, den = zoh_joint_plant(*plant, cfg.dt)
        z = np.exp(1j * omega * cfg.dt)
        want = law * (np.polyval(num, z) / np.polyval(den, z))
        got = _casadi_loop(num, den, cfg, gains, omega)
        assert (np.abs(got - want)[nonzero] / np.abs(want)[nonzero]).max() <= 1e-9, plant
