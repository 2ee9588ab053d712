"""The full MIMO linearisation and the decentralised closed loop against per-joint analysis."""

import numpy as np
import pinocchio as pin
import pytest
from numpy.testing import assert_allclose
from scipy.optimize import brentq

from toolkit.loops import pid_loops
from toolkit.mimo import decentralized_closed_loop, mimo_linearization
from toolkit.pid import PIDConfig
from toolkit.plants import JointPlant, PlantFamily
from toolkit.robots import load_robot

CFG = PIDConfig(dt=0.001)


@pytest.fixture(scope="module")
def robot():
    return load_robot("solo12")


@pytest.fixture(scope="module")
def lin(robot):
    return mimo_linearization(robot)


def test_a_b_match_finite_differences_of_aba(robot, lin):
    model = robot.fixed_base_model()
    data = model.createData()
    q0 = lin.q
    n = model.nv
    tau0 = pin.computeGeneralizedGravity(model, data, q0)
    friction = np.array([robot.actuator_of(j).viscous_friction for j in range(n)])

    def f(x, tau):
        q, v = x[:n], x[n:]
        return np.concatenate([v, pin.aba(model, data, q, v, tau - friction * v)])

    x0 = np.concatenate([q0, np.zeros(n)])
    h = 1e-6
    a_fd = np.column_stack(
        [(f(x0 + h * e, tau0) - f(x0 - h * e, tau0)) / (2 * h) for e in np.eye(2 * n)]
    )
    b_fd = np.column_stack(
        [(f(x0, tau0 + h * e) - f(x0, tau0 - h * e)) / (2 * h) for e in np.eye(n)]
    )
    assert_allclose(lin.a, a_fd, atol=1e-4 * np.abs(a_fd).max())
    assert_allclose(lin.b, b_fd, atol=1e-6 * np.abs(b_fd).max())


def _siso_radius(robot, lin, gains):
    """Largest closed-loop pole radius of the 12 per-joint loops (free-joint inertia)."""
    model = robot.fixed_base_model()
    data = model.createData()
    minv = np.linalg.inv(pin.crba(model, data, lin.q) + 0 * np.eye(model.nv))
    minv = np.triu(minv) + np.triu(minv, 1).T
    dg = pin.computeGeneralizedGravityDerivatives(model, data, lin.q)
    plants = tuple(
        JointPlant(
            "g",
            name,
            "fixed-base",
            1 / minv[i, i],
            dg[i, i],
            robot.actuator_of(i).viscous_friction,
            0.0,
            CFG.dt,
        )
        for i, name in enumerate(lin.joint_names)
    )
    cp = pid_loops(np.array([gains]), PlantFamily("g", plants, CFG.dt), CFG)
    polys = cp.characteristic_polynomial()
    return max(np.abs(np.roots(np.trim_zeros(c, "f"))).max() for c in polys)


def _mimo_radius(lin, gains):
    return np.abs(np.linalg.eigvals(decentralized_closed_loop(lin, np.array(gains), CFG))).max()


def test_closed_loop_with_ki_adds_the_integrator_state(lin):
    without = decentralized_closed_loop(lin, np.array([3.0, 0.0, 0.3]), CFG)
    with_i = decentralized_closed_loop(lin, np.array([3.0, 5.0, 0.3]), CFG)
    assert with_i.shape[0] == without.shape[0] + 12
    assert np.abs(np.linalg.eigvals(with_i)).max() < 1


@pytest.mark.parametrize(
    "gains",
    [
        (3.0, 0.0, 0.3),
        (3.0, 5.0, 0.3),
        (10.0, 0.0, 0.3),
        (1.0, 0.0, 0.05),
        (3.0, 0.0, 0.8),
        (3.0, 0.0, 1.2),
        (120.0, 0.0, 0.3),
    ],
)
def test_mimo_verdict_agrees_with_per_joint_analysis(robot, lin, gains):
    """Away from the stability boundary, both say the same, with close pole radii."""
    r_mimo, r_siso = _mimo_radius(lin, gains), _siso_radius(robot, lin, gains)
    assert (r_mimo < 1) == (r_siso < 1)
    assert r_mimo == pytest.approx(r_siso, abs=0.03)


def test_stability_boundaries_agree_within_eight_percent(robot, lin):
    """Coupling through the mass matrix makes the MIMO loop chatter a little earlier.

    Measured here: Kd boundary 0.587 (MIMO) vs 0.619 (per joint) at Kp 3, and Kp boundary
    81.8 vs 86.9 at Kd 0.3, i.e. the per-joint model is optimistic by about 5-6% at the edge.
    """
    kd_m = brentq(lambda kd: _mimo_radius(lin, (3.0, 0.0, kd)) - 1, 0.35, 1.5)
    kd_s = brentq(lambda kd: _siso_radius(robot, lin, (3.0, 0.0, kd)) - 1, 0.35, 1.5)
    kp_m = brentq(lambda kp: _mimo_radius(lin, (kp, 0.0, 0.3)) - 1, 31, 300)
    kp_s = brentq(lambda kp: _siso_radius(robot, lin, (kp, 0.0, 0.3)) - 1, 31, 300)
    assert kd_m == pytest.approx(kd_s, rel=0.08)
    assert kp_m == pytest.approx(kp_s, rel=0.08)
    assert kd_m <= kd_s and kp_m <= kp_s
