"""Dwell-time certificate for switching PID closed loops (toolkit.certify.switching)."""

from __future__ import annotations

import control
import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.signal import cont2discrete

from toolkit.certify.switching import (
    common_norm,
    dwell_certificate,
    joint_closed_loops,
    min_dwell_samples,
)
from toolkit.errors import ToolkitInputError
from toolkit.pid import DiscretePID, PIDConfig, PIDGains, pid_transfer_function
from toolkit.plants import JointPlant

CFG = PIDConfig(dt=0.001, derivative_cutoff_hz=200.0, delay_samples=1)
SWING = (0.002, 2e-3, 0.12)  # Solo12-like: J, b, k
STANCE = (0.012, 2e-3, -3.4)  # open-loop unstable
#: Two stable modes whose product is unstable: A1 A2 has spectral radius about 4.5.
A1 = np.array([[0.5, 2.0], [0.0, 0.5]])
A2 = A1.T


def _plant(inertia: float, damping: float, stiffness: float, dt: float) -> JointPlant:
    return JointPlant("KFE", "FL_KFE", "x", inertia, stiffness, damping, 0.0, dt)


def _rho(a: np.ndarray) -> np.ndarray:
    return np.abs(np.linalg.eigvals(a)).max(axis=-1)


@pytest.mark.parametrize(
    ("plant", "gains", "config"),
    [
        (SWING, (3.0, 0.0, 0.3), CFG),
        (SWING, (10.0, 4.0, 0.43), CFG),
        (STANCE, (10.0, 2.0, 0.43), PIDConfig(dt=0.001, delay_samples=2)),
        (STANCE, (5.0, 0.0, 0.25), PIDConfig(dt=0.002, derivative_cutoff_hz=None)),
        (STANCE, (5.0, 1.0, 0.25), PIDConfig(dt=0.001, delay_samples=0)),
    ],
)
def test_eigenvalues_are_the_python_control_closed_loop_poles(plant, gains, config):
    a = joint_closed_loops(*plant, [gains], config)[0]
    assert a.shape == (5 + config.delay_samples,) * 2
    g = _plant(*plant, config.dt).discrete_tf()
    c = pid_transfer_function(np.array(gains), config)
    # The plant input is -C(z) y: negative feedback of G by C.
    den = np.asarray(control.feedback(g, c).den[0][0], dtype=float)
    # Extra eigenvalues of the physical state: 0 (y_prev, non-minimal derivative), and 1 for
    # the frozen integral state when ki = 0 (cancelled in the transfer function).
    extra = [0.0] + ([1.0] if gains[1] == 0 else [])
    assert_allclose(np.poly(a), np.polymul(den / den[0], np.poly(extra)), atol=1e-9)
    wrong = np.asarray(control.feedback(g, c, sign=1).den[0][0], dtype=float)
    assert not np.allclose(np.poly(a), np.polymul(wrong / wrong[0], np.poly(extra)), atol=1e-6)


def test_state_is_the_physical_state_of_discrete_pid():
    j, b, k = STANCE
    a = joint_closed_loops(j, b, k, [[10.0, 3.0, 0.43]], CFG)[0]
    ac, bc = np.array([[0.0, 1.0], [-k / j, -b / j]]), np.array([[0.0], [1.0 / j]])
    ad, bd, *_ = cont2discrete((ac, bc, np.eye(2), np.zeros((2, 1))), CFG.dt, method="zoh")
    pid = DiscretePID(PIDGains(10.0, 3.0, 0.43), n=1, torque_limit=1e6, config=CFG)
    q0, qd0 = 0.1, -0.5
    pid.reset(np.array([q0]))
    x = np.array([q0, qd0, q0, 0.0, 0.0, 0.0])  # [q, qdot, y_prev, v, I, w_1]
    state, traj = np.array([q0, qd0]), []
    for _ in range(60):
        tau = pid.step(np.zeros(1), state[:1])
        state = ad @ state + bd[:, 0] * tau[0]
        x = a @ x
        traj.append((state.copy(), x[:2].copy(), pid.integral[0], x[4]))
    sim, lin, integ, lin_i = (np.array(t) for t in zip(*traj, strict=True))
    assert_allclose(lin, sim, rtol=1e-10, atol=1e-12)
    assert_allclose(lin_i, integ, rtol=1e-10, atol=1e-12)
    assert abs(integ[-1]) > 1e-4  # the integral state did move


def test_spectral_radius_of_known_loops():
    stable = joint_closed_loops(*SWING, [[3.0, 0.0, 0.3]], CFG, integral=False)
    assert _rho(stable)[0] < 1
    with_integral = joint_closed_loops(*SWING, [[3.0, 0.0, 0.3]], CFG)
    assert_allclose(_rho(with_integral), 1.0, atol=1e-12)  # frozen integral state
    # Stance plant, kp 3 below the negative stiffness 3.4: unstable.
    assert _rho(joint_closed_loops(0.012, 2e-3, -3.4, [[3.0, 0.0, 0.0]], CFG))[0] > 1
    assert _rho(joint_closed_loops(0.012, 0.0, -3.4, [[3.0, 0.0, 0.3]], CFG))[0] > 1


def test_joint_closed_loops_broadcasts_and_refuses():
    a = joint_closed_loops([0.002, 0.012], 2e-3, [0.12, -3.4], [[5.0, 0.0, 0.25]], CFG)
    b = joint_closed_loops(0.012, 2e-3, -3.4, [[5.0, 0.0, 0.25]], CFG)
    assert a.shape == (2, 6, 6)
    assert_allclose(a[1], b[0])
    with pytest.raises(ToolkitInputError, match="discrete"):
        joint_closed_loops(*SWING, [[1.0, 0.0, 0.1]], PIDConfig(dt=0.0))
    with pytest.raises(ToolkitInputError, match="ki = 0"):
        joint_closed_loops(*SWING, [[1.0, 1.0, 0.1]], CFG, integral=False)
    with pytest.raises(ToolkitInputError, match=">= 0"):
        joint_closed_loops(*SWING, [[-1.0, 0.0, 0.1]], CFG)
    with pytest.raises(ToolkitInputError, match="inertia"):
        joint_closed_loops(0.0, 0.0, 0.0, [[1.0, 0.0, 0.1]], CFG)


def test_dwell_of_a_contraction_is_one():
    a = np.array([[[0.6, 0.3], [-0.2, 0.5]]])
    assert np.linalg.norm(a[0], 2) < 1
    assert min_dwell_samples(a, np.eye(2)).tolist() == [1]
    # With its own Lyapunov weight every stable mode contracts in one sample.
    loop = joint_closed_loops(*STANCE, [[10.0, 0.0, 0.43]], CFG, integral=False)
    assert min_dwell_samples(loop, np.eye(5))[0] > 1
    assert min_dwell_samples(loop, common_norm(loop)).tolist() == [1]


def test_switching_pair_needs_dwell_and_is_stable_at_it():
    assert _rho(np.stack([A1, A2])).max() < 1
    assert _rho(A2 @ A1) > 4  # switching every sample diverges
    dwell = min_dwell_samples(np.stack([A1, A2]), np.eye(2))
    # ||A1^k|| = 0.5^k ||[[1, 4k], [0, 1]]||: 1.004 at k = 4, 0.627 at k = 5, then falling.
    assert dwell.tolist() == [5, 5]
    norms = [np.linalg.norm(np.linalg.matrix_power(A1, k), 2) for k in (4, 5)]
    # The 2-norm of [[1, c], [0, 1]] is (c + sqrt(c^2 + 4)) / 2.
    assert_allclose(norms, [0.5**k * (4 * k + np.sqrt(16 * k**2 + 4)) / 2 for k in (4, 5)])
    assert_allclose(norms, [1.00389, 0.62656], rtol=1e-5)
    n = int(dwell.max())
    p1, p2 = np.linalg.matrix_power(A1, n), np.linalg.matrix_power(A2, n)
    assert _rho(p2 @ p1) < 1
    assert _rho(np.linalg.matrix_power(A2, 2) @ np.linalg.matrix_power(A1, 2)) > 1
    assert min_dwell_samples(A1, np.eye(2), max_samples=4).tolist() == [5]  # gave up


def test_dwell_matches_brute_force_definition():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(12, 3, 3))
    a *= (rng.uniform(0.3, 0.97, 12) / _rho(a))[:, None, None]
    weight = np.diag([1.0, 4.0, 0.5])
    dwell = min_dwell_samples(a, weight, max_samples=300)
    low = np.linalg.cholesky(weight)

    def norm(m: np.ndarray, k: int) -> float:
        return np.linalg.norm(low.T @ np.linalg.matrix_power(m, k) @ np.linalg.inv(low.T), 2)

    for m, got in zip(a, dwell, strict=True):
        want = next(
            n for n in range(1, 302) if n == 301 or all(norm(m, k) < 1 for k in range(n, 2 * n))
        )
        assert got == want
        assert all(norm(m, k) < 1 for k in range(got, 4 * got + 5))
    assert dwell.max() > 1


def test_unstable_mode_never_contracts():
    a = np.stack([np.diag([1.01, 0.2]), np.diag([1.0, 0.5]), np.diag([0.5, 0.2])])
    assert min_dwell_samples(a, np.eye(2), max_samples=40).tolist() == [41, 41, 1]
    loop = joint_closed_loops(0.012, 2e-3, -3.4, [[3.0, 0.0, 0.0]], CFG, integral=False)
    assert min_dwell_samples(loop, np.eye(5)).tolist() == [2001]


def test_common_norm_is_spd_and_refuses_unstable():
    loops = joint_closed_loops(
        [0.002, 0.012],
        2e-3,
        [0.12, -3.4],
        [[10.0, 0.0, 0.43], [5.0, 0.0, 0.25]],
        CFG,
        integral=False,
    )
    p = common_norm(loops)
    assert_allclose(p, p.T)
    assert np.linalg.eigvalsh(p).min() > 0
    assert_allclose(np.trace(p), 5.0)
    bad = np.stack([A1, np.diag([1.2, 0.1])])
    with pytest.raises(ToolkitInputError, match="mode 1 is not Schur stable"):
        common_norm(bad)
    with pytest.raises(ToolkitInputError, match="positive definite"):
        min_dwell_samples(A1, -np.eye(2))


def test_dwell_certificate_solo12_like():
    gains = np.array([[10.0, 0.0, 0.43], [5.0, 0.0, 0.25]])
    modes = {
        "stance": (np.full(2, 0.012), np.full(2, 2e-3), np.full(2, -3.4), gains),
        "swing": (np.full(2, 0.002), np.full(2, 2e-3), np.full(2, 0.12), gains),
    }
    cert = dwell_certificate(modes, CFG, phase_samples=225, decision_samples=20)
    # The same numbers by hand: all four matrices, one weight, the dwell of each.
    loops = np.concatenate([joint_closed_loops(*m, CFG, integral=False) for m in modes.values()])
    dwell = min_dwell_samples(loops, common_norm(loops))
    assert dwell.tolist() == [3, 99, 18, 21]
    assert cert == {
        "weight": "lyapunov-average",
        "max_dwell_samples": 99,
        "worst_phase": "stance",
        "worst_gains": [5.0, 0.0, 0.25],
        "modes": 4,
        "phase_samples": 225,
        "decision_samples": 20,
        "switching_certified": True,
        "decision_updates_certified": False,
        "per_phase": {
            "stance": {"max_dwell_samples": 99, "modes": 2},
            "swing": {"max_dwell_samples": 21, "modes": 2},
        },
    }
    # Each dwell in the common norm really is followed by contraction.
    low = np.linalg.cholesky(common_norm(loops))
    b = np.linalg.solve(low, (low.T @ loops).transpose(0, 2, 1)).transpose(0, 2, 1)
    for m, n in zip(b, dwell, strict=True):
        assert np.linalg.norm(np.linalg.matrix_power(m, int(n) - 1), 2) >= 1 or n == 1
        assert np.linalg.norm(np.linalg.matrix_power(m, 3 * int(n)), 2) < 1


def test_dwell_certificate_unstable_and_integral():
    gains = np.array([[3.0, 0.0, 0.0]])
    cert = dwell_certificate(
        {"stance": (0.012, 2e-3, -3.4, gains), "swing": (0.002, 2e-3, 0.12, [[5, 0, 0.25]])},
        CFG,
        phase_samples=225,
        decision_samples=20,
    )
    assert cert["max_dwell_samples"] == 2001
    assert (cert["worst_phase"], cert["switching_certified"]) == ("stance", False)
    # With some ki > 0 the integral state is kept; a ki = 0 mode then holds it: not certified.
    cert = dwell_certificate(
        {"swing": (0.002, 2e-3, 0.12, [[5.0, 2.0, 0.25], [5.0, 0.0, 0.25]])},
        CFG,
        phase_samples=225,
        decision_samples=20,
    )
    assert cert["per_phase"]["swing"] == {"max_dwell_samples": 2001, "modes": 2}
    assert cert["worst_gains"] == [5.0, 0.0, 0.25]
    with pytest.raises(ToolkitInputError):
        dwell_certificate({}, CFG, phase_samples=1, decision_samples=1)
