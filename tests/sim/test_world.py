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
    with SimWorld(solo12) as world:
        c = world.client
        assert len(world.joint_ids) == 12
        for name, jid in zip(solo12.joint_names, world.joint_ids, strict=True):
            assert c.getJointInfo(world.body, jid)[1].decode() == name
        # The notes: revolute joints at 0,1,2,4,5,6,... (fixed *_ANKLE joints in between).
        assert world.joint_ids == (0, 1, 2, 4, 5, 6, 8, 9, 10, 12, 13, 14)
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
    with SimWorld(solo12) as world:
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
