"""Linearised joint plants against Pinocchio's nonlinear dynamics (finite differences)."""

import control
import numpy as np
import pinocchio as pin
import pytest
from numpy.testing import assert_allclose

from toolkit.errors import ToolkitInputError
from toolkit.plants import (
    LinearizationConfig,
    constrained_inverse_inertia,
    linearize,
    static_joint_torque,
    zoh_joint_plant,
)
from toolkit.robots import load_robot


@pytest.fixture(scope="module")
def robot():
    return load_robot("solo12")


@pytest.fixture(scope="module")
def families(robot):
    return linearize(robot)


def _model_with_armature(robot):
    model = pin.Model(robot.model)
    model.armature = robot.armature()
    return model


def test_free_inverse_inertia_matches_aba_response(robot):
    """With no contact, 1 / [M^-1]_ii is the torque-to-acceleration ratio of the ABA."""
    model = _model_with_armature(robot)
    data = model.createData()
    q = robot.q_standing
    v = np.zeros(model.nv)
    minv = constrained_inverse_inertia(robot, q, np.zeros(4, dtype=bool))
    for j in range(12):
        i = robot.v_index(j)
        tau = np.zeros(model.nv)
        tau[i] = 1e-3
        da = pin.aba(model, data, q, v, tau) - pin.aba(model, data, q, v, np.zeros(model.nv))
        assert_allclose(da[i] / 1e-3, minv[i, i], rtol=1e-6)


def test_constrained_inverse_inertia_matches_kkt_dynamics(robot):
    """Contact-constrained response from the KKT system of the full dynamics."""
    model = _model_with_armature(robot)
    data = model.createData()
    q = robot.q_standing
    contacts = np.array([True, False, False, True])
    m = pin.crba(model, data, q)
    m = np.triu(m) + np.triu(m, 1).T
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    jc = np.vstack(
        [
            pin.getFrameJacobian(model, data, model.getFrameId(f), pin.LOCAL_WORLD_ALIGNED)[:3]
            for f, c in zip(robot.foot_frames, contacts, strict=True)
            if c
        ]
    )
    kkt = np.block([[m, jc.T], [jc, np.zeros((jc.shape[0], jc.shape[0]))]])
    minv_c = constrained_inverse_inertia(robot, q, contacts)
    for j in (0, 1, 2, 4, 5):
        i = robot.v_index(j)
        rhs = np.zeros(kkt.shape[0])
        rhs[i] = 1.0
        acc = np.linalg.lstsq(kkt, rhs, rcond=None)[0][: model.nv]
        assert_allclose(acc[i], minv_c[i, i], rtol=1e-6)


def test_gravity_stiffness_matches_pinocchio_derivatives(robot, families):
    """In the air the stiffness is dg_i/dq_i from Pinocchio's analytical derivatives."""
    model = robot.model
    data = robot.data()
    q = robot.q_standing.copy()
    q[:2], q[3:7] = 0, [0, 0, 0, 1]
    dg = pin.computeGeneralizedGravityDerivatives(model, data, q)
    _tau, _ = static_joint_torque(robot, q, np.zeros(4, dtype=bool))
    h = 1e-6
    for j in range(12):
        i = robot.v_index(j)
        dq = np.zeros(model.nv)
        dq[i] = h
        tp, _ = static_joint_torque(robot, pin.integrate(model, q, dq), np.zeros(4, dtype=bool))
        tm, _ = static_joint_torque(robot, pin.integrate(model, q, -dq), np.zeros(4, dtype=bool))
        assert_allclose((tp[i] - tm[i]) / (2 * h), dg[i, i], atol=1e-6)
    swing = [p for p in families["KFE"] if p.operating_point == "swing" and p.joint == "FL_KFE"]
    assert_allclose(swing[0].stiffness, dg[robot.v_index(2), robot.v_index(2)], rtol=1e-5)


def test_linear_model_predicts_nonlinear_swing_response(robot, families):
    """Small torque step on a swing joint: ABA integration vs the linear plant, 20 ms."""
    plant = next(p for p in families["HFE"] if p.joint == "FL_HFE" and p.operating_point == "swing")
    model = _model_with_armature(robot)
    data = model.createData()
    q = robot.q_standing.copy()
    q[:2], q[3:7] = 0, [0, 0, 0, 1]
    v = np.zeros(model.nv)
    i = robot.v_index(1)
    # Hold every dof at rest with its static torque, add a small step on one joint, and
    # integrate that joint's ABA acceleration.
    g = pin.computeGeneralizedGravity(model, data, q)
    dt, steps, step_tau = 1e-4, 200, 1e-3
    qi = q.copy()
    vi = v.copy()
    for _ in range(steps):
        tau = g.copy()
        tau[i] += step_tau
        a = pin.aba(model, data, qi, vi, tau)
        a_joint = np.zeros(model.nv)
        a_joint[i] = a[i]
        vi = vi + dt * a_joint
        qi = pin.integrate(model, qi, vi * dt)
    sys = control.tf([1.0], [plant.inertia, 0.0, plant.stiffness])
    t = np.arange(steps + 1) * dt
    lin = control.forced_response(sys, T=t, U=np.full(t.size, step_tau)).outputs[-1]
    moved = qi[robot.q_index(1)] - q[robot.q_index(1)]
    # ABA lets every other dof respond, so the joint sees the free (swing) inertia; the other
    # feet's contacts in the swing point change it by well under 2%.
    assert_allclose(moved, lin, rtol=2e-2)
    locked = next(
        p for p in families["HFE"] if p.joint == "FL_HFE" and p.operating_point == "swing_locked"
    )
    assert locked.inertia > plant.inertia


def test_family_covers_every_operating_point(families, robot):
    ops = {p.operating_point for p in families["KFE"]}
    assert {"swing", "swing_locked", "stance", "stance+25%", "stance+50%"} <= ops
    assert any(op.startswith("gait") for op in ops)
    for fam in families.values():
        act = robot.actuator_of(fam.plants[0].joint)
        assert np.all(fam.inertia > act.reflected_inertia)  # rotor inertia always included
    stance = [p for p in families["KFE"] if p.operating_point == "stance"]
    heavy = [p for p in families["KFE"] if p.operating_point == "stance+50%"]
    # More body mass on the legs: more load-induced (negative) stiffness and more inertia.
    assert heavy[0].inertia > stance[0].inertia
    assert heavy[0].stiffness < stance[0].stiffness


def test_static_torque_balances_the_body(robot):
    tau, forces = static_joint_torque(robot, robot.q_standing, np.ones(4, dtype=bool))
    assert_allclose(tau[:6], 0.0, atol=1e-9)
    assert_allclose(forces[2::3].sum(), robot.total_mass * 9.81, rtol=1e-3)


def test_zoh_matches_python_control():
    num, den = zoh_joint_plant(2e-3, 1e-3, 0.1, 1e-3)
    ref = control.c2d(control.tf([1.0], [2e-3, 1e-3, 0.1]), 1e-3, "zoh")
    assert_allclose(num[1:], np.squeeze(ref.num[0][0]), rtol=1e-8)
    assert_allclose(den, np.squeeze(ref.den[0][0]), rtol=1e-10)


def test_hash_is_stable_and_sensitive(robot, families):
    again = linearize(robot)
    assert again.hash() == families.hash()
    heavier = linearize(robot, LinearizationConfig(payload_fractions=(0.3,)))
    assert heavier.hash() != families.hash()


def test_bad_config_and_group(families):
    with pytest.raises(ToolkitInputError, match="payload"):
        LinearizationConfig(payload_fractions=(-0.1,))
    with pytest.raises(ToolkitInputError, match="unknown group 'ANKLE'"):
        families["ANKLE"]
