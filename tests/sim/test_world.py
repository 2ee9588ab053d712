"""Tests of toolkit.sim.world: URDF loading, joint mapping by name, torque control."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pybullet as p
import pytest
from numpy.testing import assert_allclose

from toolkit.errors import ToolkitInputError
from toolkit.sim import SimWorld, TerrainConfig


def test_joint_mapping_by_name(solo12) -> None:
    with SimWorld(solo12, rotor_inertia=False) as world:
        # The notes: revolute joints at 0,1,2,4,5,6,... (fixed *_ANKLE joints in between).
        assert world.joint_ids == (0, 1, 2, 4, 5, 6, 8, 9, 10, 12, 13, 14)
    with SimWorld(solo12) as world:  # geared rotor links shift the indices: map by name
        c = world.client
        assert len(world.joint_ids) == 12 and len(world.rotor_ids) == 12
        for name, jid, rotor in zip(solo12.joint_names, world.joint_ids, world.rotor_ids,
                                    strict=True):  # fmt: skip
            assert c.getJointInfo(world.body, jid)[1].decode() == name
            assert c.getJointInfo(world.body, rotor)[1].decode() == name + "_ROTOR_JOINT"
        world.reset(solo12.q_standing)
        q, qdot = world.joint_states()
        assert_allclose(q, solo12.q_standing[7:], atol=1e-12)
        assert_allclose(qdot, 0.0)
        pos, quat, lin, ang = world.base_state()
        assert_allclose(np.concatenate([lin, ang]), 0.0)
        assert_allclose(quat, [0, 0, 0, 1], atol=1e-12)
        assert_allclose(pos[:2], 0.0, atol=1e-12)
        # Placed on the ground: the lowest point 1 mm above z = 0.
        lowest = min(c.getAABB(world.body, k)[0][2] for k in range(-1, 16))
        assert lowest == pytest.approx(world.clearance, abs=1e-6)
        assert world.dt == solo12.control_period


def test_inertias_from_file(solo12) -> None:
    """PyBullet's joint-space mass matrix equals pin.crba (URDF_USE_INERTIA_FROM_FILE)."""
    with SimWorld(solo12, rotor_inertia=False) as world:
        c = world.client
        mass = sum(c.getDynamicsInfo(world.body, k)[0] for k in range(-1, 16))
        assert mass == pytest.approx(solo12.total_mass, rel=1e-9)
        q = solo12.q_standing
        m_bullet = np.array(c.calculateMassMatrix(world.body, list(q[7:])))
        m_pin = pin.crba(solo12.model, solo12.data(), q)
        assert_allclose(m_bullet[6:, 6:], m_pin[6:, 6:], atol=1e-9)


def test_zero_torque_lets_joints_fall(solo12) -> None:
    """Default velocity motors are off: with zero torque the legs fold under gravity."""
    with SimWorld(solo12) as world:
        q0 = solo12.q_standing.copy()
        q0[2] += 0.3
        world.reset(q0, on_ground=False)
        world.client.createConstraint(
            world.body, -1, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0], list(q0[:3])
        )  # hold the base in the air
        for _ in range(200):
            world.apply_torques(np.zeros(12))
            world.step()
        q, _ = world.joint_states()
        assert np.abs(q - q0[7:]).max() > 0.2
        assert world.steps == 200 and world.time == pytest.approx(0.2)


def test_torques_are_clipped_and_checked(solo12) -> None:
    with SimWorld(solo12) as world:
        applied = world.apply_torques(np.full(12, 100.0))
        assert_allclose(applied, solo12.torque_limits())
        with pytest.raises(ToolkitInputError):
            world.apply_torques(np.full(12, np.nan))
        with pytest.raises(ToolkitInputError):
            world.apply_torques(np.zeros(3))


def test_close_is_idempotent(solo12) -> None:
    world = SimWorld(solo12, TerrainConfig(level=1), seed=2)
    world.close()
    world.close()
    assert world.client is None


def _pin_mass_matrix(model: pin.Model, q: np.ndarray) -> np.ndarray:
    m = pin.crba(model, model.createData(), q)  # adds model.armature on the diagonal
    return np.triu(m) + np.triu(m, 1).T


def test_rotor_inertia_matches_pinocchio_armature_diagonal(solo12) -> None:
    """Default (geared rotor links): the joint-space mass matrix PyBullet uses equals
    Pinocchio's with armature N^2 J_r, plus the physical rotor couplings.

    Tolerances: the diagonal within 0.5% (upstream joints also carry the downstream rotors'
    own J_r and 1e-4 kg: a few J_r = 4.5e-6, <= 0.31% measured); HFE-KFE off-diagonal exactly
    + N J_r (the knee rotor rides on the thigh; 1e-3), every other entry within J_r.
    """
    model = solo12.fixed_base_model()
    arm = solo12.actuator_of(0).reflected_inertia
    jr, n = solo12.actuator_of(0).rotor_inertia, solo12.actuator_of(0).gear_ratio
    assert arm == pytest.approx(3.645e-4) and n * n * jr == pytest.approx(arm)
    rng = np.random.default_rng(0)
    poses = [solo12.q_standing[7:], np.zeros(12), *rng.uniform(-1.5, 1.5, (3, 12))]
    with SimWorld(solo12, fixed_base=True) as world:
        assert world.rotor_method == "gear" and world.rotor_increments == {}
        for q in poses:
            m_bullet = world.joint_mass_matrix(q)
            m_pin = _pin_mass_matrix(model, q)
            assert_allclose(np.diag(m_bullet), np.diag(m_pin), rtol=5e-3)
            diff = m_bullet - m_pin
            for leg in range(4):
                hfe, kfe = 3 * leg + 1, 3 * leg + 2
                assert diff[kfe, kfe] == pytest.approx(0.0, abs=1e-3 * arm)  # exact N^2 J_r
                assert diff[hfe, kfe] == pytest.approx(n * jr, rel=1e-3)
                diff[hfe, kfe] = diff[kfe, hfe] = 0.0
            np.fill_diagonal(diff, 0.0)
            assert np.abs(diff).max() < jr


def test_rotor_gears_hold_the_ratio(solo12) -> None:
    """The gear constraints keep q_rotor = N q while the robot moves (1e-4 relative)."""
    with SimWorld(solo12) as world:
        world.reset(solo12.q_standing)
        for _ in range(300):
            world.apply_torques(np.full(12, 0.3))
            world.step()
        q, _ = world.joint_states()
        states = world.client.getJointStates(world.body, list(world.rotor_ids))
        rotor = np.array([s[0] for s in states])
        moved = q - solo12.q_standing[7:]
        assert np.abs(moved).max() > 0.1
        assert_allclose(rotor, 9.0 * q, atol=1e-4 * 9.0 * np.abs(moved).max())


def test_rotor_inertia_links_method(solo12) -> None:
    """``"links"``: the diagonal matches within 3e-4 (the only leak is the lower leg's
    principal axis, tilted 1.5 deg from the knee axis, seen by HAA: below 7e-4 of N^2 J_r,
    2e-4 of M_ii); the HFE-KFE off-diagonal gains exactly N^2 J_r, the HAA rows below 3%."""
    model = solo12.fixed_base_model()
    arm = solo12.actuator_of(0).reflected_inertia
    rng = np.random.default_rng(0)
    poses = [solo12.q_standing[7:], np.zeros(12), *rng.uniform(-1.5, 1.5, (3, 12))]
    with SimWorld(solo12, fixed_base=True, rotor_inertia="links") as world:
        assert set(world.rotor_increments) == set(solo12.joint_names)
        for q in poses:
            m_bullet = np.array(world.client.calculateMassMatrix(world.body, list(q)))
            assert_allclose(world.joint_mass_matrix(q), m_bullet, rtol=1e-12)
            m_pin = _pin_mass_matrix(model, q)
            assert m_bullet.shape == (12, 12)
            assert_allclose(np.diag(m_bullet), np.diag(m_pin), rtol=3e-4)
            diff = m_bullet - m_pin
            for leg in range(4):
                hfe, kfe = 3 * leg + 1, 3 * leg + 2
                assert diff[hfe, kfe] == pytest.approx(arm, rel=1e-3)
                diff[hfe, kfe] = diff[kfe, hfe] = 0.0
            assert np.abs(diff).max() < 0.03 * arm
    # Without rotor inertia the diagonal lacks exactly N^2 J_r (the URDF has no armature).
    with SimWorld(solo12, fixed_base=True, rotor_inertia=False) as world:
        q = solo12.q_standing[7:]
        m_bullet = np.array(world.client.calculateMassMatrix(world.body, list(q)))
        assert world.rotor_increments == {} and world.rotor_ids == ()
        assert_allclose(np.diag(_pin_mass_matrix(model, q)) - np.diag(m_bullet), arm, rtol=1e-9)
    with pytest.raises(ToolkitInputError, match="rotor_inertia"):
        SimWorld(solo12, rotor_inertia="armature")


@pytest.mark.parametrize("method", ["gear", "links"])
def test_rotor_inertia_on_floating_base(solo12, method) -> None:
    """On the floating base the joint block's diagonal also carries N^2 J_r."""
    with SimWorld(solo12, rotor_inertia=method) as world:
        q = solo12.q_standing
        m_bullet = world.joint_mass_matrix(q[7:])
        m_pin = _pin_mass_matrix(solo12.model, q) + np.diag(solo12.armature())
        assert_allclose(np.diag(m_bullet), np.diag(m_pin)[6:], rtol=5e-3)


def test_fixed_base_holds_the_base(solo12) -> None:
    with SimWorld(solo12, fixed_base=True) as world:
        q0 = solo12.q_standing.copy()
        q0[2] = 0.5
        world.reset(q0)
        for _ in range(100):
            world.apply_torques(np.zeros(12))
            world.step()
        pos, quat, _, _ = world.base_state()
        assert_allclose(pos, q0[:3], atol=1e-9)
        assert_allclose(quat, q0[3:7], atol=1e-9)
        q, _ = world.joint_states()
        assert np.abs(q - q0[7:]).max() > 0.05  # the legs still move under gravity


@pytest.mark.parametrize("substeps", [1, 8])
def test_integrator_is_semi_implicit_euler_converging_to_zoh(solo12, substeps) -> None:
    """A held torque on a locked-neighbour joint: PyBullet's step is semi-implicit Euler per
    substep (exact to 1e-3 relative: the lock and the inertia leak), converging to ZOH."""
    j, tau, n, dt = 2, 0.01, 10, solo12.control_period
    q0 = solo12.q_standing.copy()
    q0[2] = 0.5
    model = solo12.fixed_base_model()
    inertia = _pin_mass_matrix(model, q0[7:])[j, j]
    with SimWorld(solo12, fixed_base=True, substeps=substeps) as world:
        c = world.client
        c.setGravity(0.0, 0.0, 0.0)
        world.reset(q0)
        others = [x for i, x in enumerate(world.joint_ids) if i != j]
        c.setJointMotorControlArray(
            world.body, others, p.VELOCITY_CONTROL, targetVelocities=[0.0] * 11, forces=[50.0] * 11
        )
        for _ in range(n):
            c.setJointMotorControl2(world.body, world.joint_ids[j], p.TORQUE_CONTROL, force=tau)
            world.step()
        q, _ = world.joint_states()
    h = dt / substeps
    m = n * substeps
    euler = tau / inertia * h**2 * m * (m + 1) / 2
    zoh = tau / inertia * (n * dt) ** 2 / 2
    assert q[j] - q0[7 + j] == pytest.approx(euler, rel=1e-3)
    assert abs(q[j] - q0[7 + j] - zoh) / zoh < 0.6 / substeps


def test_bad_substeps(solo12) -> None:
    with pytest.raises(ToolkitInputError, match="substeps"):
        SimWorld(solo12, substeps=0)


def test_roll_pitch_is_pybullets_convention() -> None:
    from toolkit.sim.world import roll_pitch, roll_pitch_yaw

    rng = np.random.default_rng(3)
    for rpy in rng.uniform(-1.2, 1.2, (500, 3)):  # away from pitch +-pi/2 (gimbal lock)
        quat = p.getQuaternionFromEuler(rpy.tolist())
        got = roll_pitch_yaw(quat)
        assert_allclose(got, rpy, atol=1e-12)
        assert_allclose(got, p.getEulerFromQuaternion(quat), atol=1e-12)
        assert roll_pitch(quat) == got[:2]  # the same floats: one formula


def test_base_rpy_is_the_records_attitude(solo12) -> None:
    from toolkit.pid import PIDGains
    from toolkit.sim import TrotSimulation

    with TrotSimulation(solo12, PIDGains(3.0, 0.0, 0.3), "rough:2", seed=1) as sim:
        sim.reset()
        for _ in range(50):
            rec = sim.step()
        assert abs(rec.rpy[0]) > 1e-4  # a tilted base, not a trivial zero
        assert rec.rpy.tolist() == sim.world.base_rpy().tolist()
