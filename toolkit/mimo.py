"""Full MIMO linearisation of the fixed-base robot and its decentralised PID closed loop.

The per-joint analysis treats each joint as a SISO plant. This module checks that picture: it
linearises the whole fixed-base robot (Pinocchio's ABA derivatives, rotor armature, viscous
friction), closes *every* joint's discrete PID at once (the same law as :mod:`toolkit.pid`,
derivative filter and computation delay included), and returns the closed-loop eigenvalues.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.linalg import expm

from toolkit.errors import ToolkitInputError
from toolkit.pid import PIDConfig, validate_gains
from toolkit.pid_ss import pid_closed_loop
from toolkit.robots import Robot

__all__ = ["MimoModel", "decentralized_closed_loop", "mimo_linearization"]


@dataclass(frozen=True)
class MimoModel:
    """Continuous linear model ``xdot = A x + B tau`` with ``x = [q, qdot]`` of the joints.

    Attributes
    ----------
    a, b : ndarray
        State and input matrices, shapes (2n, 2n) and (2n, n).
    q : ndarray
        Joint configuration of the operating point (n,).
    joint_names : tuple of str
    """

    a: np.ndarray
    b: np.ndarray
    q: np.ndarray
    joint_names: tuple[str, ...]

    def discretize(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """ZOH discretisation ``(Ad, Bd)`` at sample time ``dt``."""
        n, m = self.a.shape[0], self.b.shape[1]
        big = np.zeros((n + m, n + m))
        big[:n, :n], big[:n, n:] = self.a, self.b
        e = expm(big * dt)
        return e[:n, :n], e[:n, n:]


def mimo_linearization(robot: Robot, q_joints: np.ndarray | None = None) -> MimoModel:
    """Linearise the fixed-base robot about a static configuration held by gravity torque.

    Parameters
    ----------
    robot : Robot
        The robot; its base is welded (legs in the air).
    q_joints : ndarray, shape (n,), optional
        Joint angles; defaults to the standing configuration's.

    Examples
    --------
    >>> from toolkit.robots import load_robot
    >>> lin = mimo_linearization(load_robot("solo12"))
    >>> lin.a.shape, lin.b.shape
    ((24, 24), (24, 12))
    """
    model = robot.fixed_base_model()
    data = model.createData()
    n = model.nv
    if q_joints is None:
        q_joints = np.array([robot.q_standing[robot.q_index(j)] for j in range(n)])
    q = np.asarray(q_joints, dtype=float)
    if q.shape != (n,):
        raise ToolkitInputError(f"q_joints must have shape ({n},), got {q.shape}")
    v = np.zeros(n)
    tau = pin.computeGeneralizedGravity(model, data, q)
    pin.computeABADerivatives(model, data, q, v, tau)
    minv = np.array(data.Minv)
    minv = np.triu(minv) + np.triu(minv, 1).T  # Pinocchio fills the upper triangle only
    friction = np.array([robot.actuator_of(j).viscous_friction for j in range(n)])
    a = np.zeros((2 * n, 2 * n))
    a[:n, n:] = np.eye(n)
    a[n:, :n] = data.ddq_dq
    a[n:, n:] = data.ddq_dv - minv * friction[None, :]
    b = np.zeros((2 * n, n))
    b[n:] = minv
    return MimoModel(a, b, q, tuple(robot.joint_names))


def decentralized_closed_loop(model: MimoModel, gains: np.ndarray, config: PIDConfig) -> np.ndarray:
    """Closed-loop state matrix of every joint under its own discrete PID.

    Built by :func:`toolkit.pid_ss.pid_closed_loop`: the state is ``[q (n), qdot (n)]`` then
    the controller states by kind, each over the ``n`` joints: the previous measurement, the
    filtered derivative, the integral (only when some ``ki > 0``; with ``ki = 0`` it is a pure,
    cancelled integrator) and ``delay_samples`` buffered torques.

    Parameters
    ----------
    model : MimoModel
    gains : ndarray, shape (n, 3) or (3,)
        Per-joint (kp, ki, kd).
    config : PIDConfig
        Discrete law.

    Returns
    -------
    ndarray
        The closed-loop matrix; its eigenvalues are the closed-loop poles.

    Examples
    --------
    >>> from toolkit.robots import load_robot
    >>> lin = mimo_linearization(load_robot("solo12"))
    >>> acl = decentralized_closed_loop(lin, np.array([3.0, 0.0, 0.3]), PIDConfig(dt=0.001))
    >>> bool(np.abs(np.linalg.eigvals(acl)).max() < 1)
    True
    """
    if not config.discrete:
        raise ToolkitInputError("decentralized_closed_loop needs a discrete PIDConfig")
    n: int = model.b.shape[1]
    g = np.broadcast_to(np.asarray(gains, dtype=float), (n, 3))
    validate_gains(g)
    ad, bd = model.discretize(config.dt)
    # The law's one state-space form (toolkit.pid_ss); the integral states only where used.
    acl, _ = pid_closed_loop(ad, bd, g, config, integral=bool(np.any(g[:, 1] > 0)))
    return acl
