"""One PyBullet world holding one torque-controlled robot on a terrain.

:class:`SimWorld` owns a private PyBullet ``DIRECT`` client (so several worlds coexist in one
process), loads the robot's URDF in place with ``URDF_USE_INERTIA_FROM_FILE`` (so the link
inertias are the ones Pinocchio reads), maps the robot's ``joint_names`` to PyBullet joint
indices *by name*, switches the default velocity motors off and applies joint torques clipped
to :meth:`toolkit.robots.Robot.torque_limits`. Rotor inertia is not modelled by PyBullet here
(the URDF has no armature), as in the energy prototype.

Positions and orientations are those of the URDF base *link* frame (the frame Pinocchio's
free-flyer uses), not PyBullet's base inertial frame; the two coincide for Solo12.

Examples
--------
>>> from toolkit.robots import load_robot
>>> with SimWorld(load_robot("solo12"), seed=0) as world:
...     world.reset(world.robot.q_standing)
...     q, qdot = world.joint_states()
>>> q.shape, bool(abs(q[1] - 0.8) < 1e-9)
((12,), True)
"""

from __future__ import annotations

__all__ = ["SimWorld"]

import functools
import math
from typing import Any

import numpy as np
import pybullet as p
from pybullet_utils import bullet_client

from toolkit.errors import ToolkitInputError
from toolkit.robots import Robot
from toolkit.sim.terrain import Terrain, TerrainConfig, make_terrain

#: Coulomb friction coefficient of the ground and of every robot link.
FRICTION = 1.0


class SimWorld:
    """A PyBullet world with one torque-controlled robot.

    Parameters
    ----------
    robot : Robot
        The robot to load (its URDF, joint names and torque limits).
    terrain : TerrainConfig or None
        Ground; ``None`` means flat (level 0).
    dt : float or None
        Physics time step, s; default ``robot.control_period`` (1 ms for Solo12).
    seed : int
        Seed of the terrain generator.
    clearance : float
        Gap left between the lowest robot point and the ground by :meth:`reset`, m.

    Attributes
    ----------
    client : pybullet_utils.bullet_client.BulletClient
        The private PyBullet client.
    body : int
        PyBullet id of the robot.
    joint_ids : tuple of int
        PyBullet joint index of each of ``robot.joint_names``, in that order.
    terrain : Terrain
        The ground that was built.
    """

    def __init__(
        self,
        robot: Robot,
        terrain: TerrainConfig | None = None,
        *,
        dt: float | None = None,
        seed: int = 0,
        clearance: float = 1e-3,
    ) -> None:
        self.client: Any = None
        self.robot = robot
        self.dt = float(robot.control_period if dt is None else dt)
        if not (math.isfinite(self.dt) and 0 < self.dt <= 0.05):
            raise ToolkitInputError(f"time step dt must be in (0, 0.05] s, got {dt}")
        self.clearance = float(clearance)
        self.client = bullet_client.BulletClient(connection_mode=p.DIRECT)
        c = self.client
        c.setGravity(0.0, 0.0, -9.81)
        c.setTimeStep(self.dt)
        c.setPhysicsEngineParameter(numSolverIterations=50)
        self.terrain: Terrain = make_terrain(c, terrain or TerrainConfig(), seed)
        c.setAdditionalSearchPath(str(robot.package_root))
        self.body: int = c.loadURDF(
            str(robot.urdf_path),
            [0.0, 0.0, 1.0],
            flags=p.URDF_USE_INERTIA_FROM_FILE,
        )
        names = {
            c.getJointInfo(self.body, j)[1].decode(): j for j in range(c.getNumJoints(self.body))
        }
        missing = [n for n in robot.joint_names if n not in names]
        if missing:
            raise ToolkitInputError(f"URDF of '{robot.name}' lacks joint(s) {missing}")
        self.joint_ids: tuple[int, ...] = tuple(names[n] for n in robot.joint_names)
        self._ids = list(self.joint_ids)
        self.torque_limit = robot.torque_limits()
        # Default velocity motors would hold every joint: switch them off.
        c.setJointMotorControlArray(
            self.body, self._ids, p.VELOCITY_CONTROL, forces=[0.0] * len(self._ids)
        )
        for link in range(-1, c.getNumJoints(self.body)):
            c.changeDynamics(self.body, link, lateralFriction=FRICTION, linearDamping=0.0,
                             angularDamping=0.0, jointDamping=0.0)  # fmt: skip
        dyn = c.getDynamicsInfo(self.body, -1)
        # Base inertial frame expressed in the URDF base link frame.
        self._inertial = (tuple(dyn[3]), tuple(dyn[4]))
        self._inertial_inv = c.invertTransform(*self._inertial)
        self._offset = self._inertial != ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
        # Bound per-client calls: skip BulletClient.__getattr__ in the hot loop.
        cid = c._client
        self._get_states = functools.partial(p.getJointStates, physicsClientId=cid)
        self._set_torques = functools.partial(p.setJointMotorControlArray, physicsClientId=cid)
        self._step_sim = functools.partial(p.stepSimulation, physicsClientId=cid)
        self._get_base = functools.partial(p.getBasePositionAndOrientation, physicsClientId=cid)
        self._get_vel = functools.partial(p.getBaseVelocity, physicsClientId=cid)
        self.time = 0.0
        self.steps = 0

    # -- state -------------------------------------------------------------------------------
    def reset(self, q: np.ndarray, *, on_ground: bool = True) -> None:
        """Put the robot at configuration ``q`` (Pinocchio layout, nq) with zero velocities.

        Parameters
        ----------
        q : ndarray, shape (nq,)
            Base position, quaternion (x, y, z, w), then joint angles in ``joint_names`` order.
        on_ground : bool
            Shift the base vertically so that the lowest robot point is ``clearance`` above
            the terrain under it (the terrain is flat under the start).
        """
        q = np.asarray(q, dtype=float)
        if q.shape != (self.robot.model.nq,) or not np.all(np.isfinite(q)):
            raise ToolkitInputError(f"reset needs a finite q of shape ({self.robot.model.nq},)")
        c = self.client
        joints = [q[self.robot.q_index(j)] for j in range(len(self._ids))]
        for jid, angle in zip(self._ids, joints, strict=True):
            c.resetJointState(self.body, jid, float(angle), 0.0)
        self._set_base(q[:3], q[3:7])
        if on_ground:
            lowest = min(
                c.getAABB(self.body, link)[0][2] for link in range(-1, c.getNumJoints(self.body))
            )
            ground = self.terrain.height_at(float(q[0]), float(q[1]))
            pos = np.array(q[:3])
            pos[2] += ground + self.clearance - lowest
            self._set_base(pos, q[3:7])
        c.resetBaseVelocity(self.body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        self.time = 0.0
        self.steps = 0

    def _set_base(self, position: np.ndarray, quaternion: np.ndarray) -> None:
        pos, orn = self.client.multiplyTransforms(
            [float(x) for x in position], [float(x) for x in quaternion], *self._inertial
        )
        self.client.resetBasePositionAndOrientation(self.body, pos, orn)

    def joint_states(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint angles and velocities, each shape (12,), in ``robot.joint_names`` order."""
        states = self._get_states(self.body, self._ids)
        q = np.fromiter((s[0] for s in states), float, len(states))
        qdot = np.fromiter((s[1] for s in states), float, len(states))
        return q, qdot

    def base_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Base link position, quaternion (x, y, z, w), linear and angular velocity (world).

        The linear velocity is PyBullet's, of the base centre of mass.
        """
        pos, orn = self._get_base(self.body)
        if self._offset:
            pos, orn = self.client.multiplyTransforms(pos, orn, *self._inertial_inv)
        lin, ang = self._get_vel(self.body)
        return np.array(pos), np.array(orn), np.array(lin), np.array(ang)

    def base_rpy(self) -> np.ndarray:
        """Base roll, pitch, yaw, rad."""
        return np.array(self.client.getEulerFromQuaternion(self.base_state()[1]))

    # -- actuation ---------------------------------------------------------------------------
    def apply_torques(self, tau: np.ndarray) -> np.ndarray:
        """Command joint torques for the next :meth:`step`, clipped to the torque limits.

        Returns
        -------
        ndarray, shape (12,)
            The torques actually applied.

        Raises
        ------
        ToolkitInputError
            If ``tau`` has the wrong shape or is not finite.
        """
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (len(self._ids),) or not np.all(np.isfinite(tau)):
            raise ToolkitInputError(f"torques must be finite, shape ({len(self._ids)},)")
        tau = np.clip(tau, -self.torque_limit, self.torque_limit)
        self._set_torques(self.body, self._ids, p.TORQUE_CONTROL, forces=tau.tolist())
        return tau

    def step(self) -> None:
        """Advance the physics by one time step ``dt``."""
        self._step_sim()
        self.time += self.dt
        self.steps += 1

    # -- lifetime ----------------------------------------------------------------------------
    def close(self) -> None:
        """Disconnect the PyBullet client (idempotent)."""
        client, self.client = self.client, None
        if client is not None:
            try:
                client.disconnect()
            except Exception:  # already gone at interpreter exit
                pass

    def __enter__(self) -> SimWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        self.close()
