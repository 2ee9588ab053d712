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

    The controller state per joint is the previous measurement, the filtered derivative, the
    integral (only when some ``ki > 0``; with ``ki = 0`` it is a pure, cancelled integrator)
    and ``delay_samples`` buffered torques.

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
    kp, ki, kd = g[:, 0], g[:, 1], g[:, 2]
    ad, bd = model.discretize(config.dt)
    a_f, c_f = config.filter_pole, (1 - config.filter_pole) / config.dt
    d = config.delay_samples
    use_integral = bool(np.any(ki > 0))
    # State blocks: x (2n), p = y_{k-1} (n), v_{k-1} (n), [I_{k-1} (n)], w_1..w_d (n each).
    nx = 2 * n
    blocks = ["x", "p", "v"] + (["i"] if use_integral else []) + [f"w{k}" for k in range(d)]
    size = {"x": nx}
    offset, pos = {}, 0
    for name in blocks:
        offset[name] = pos
        pos += size.get(name, n)
    acl = np.zeros((pos, pos))

    def sl(name: str) -> slice:
        return slice(offset[name], offset[name] + size.get(name, n))

    cy = np.zeros((n, nx))
    cy[:, :n] = np.eye(n)
    # v_k = a v_{k-1} + c (y_k - p_k);  I_k = I_{k-1} - ki dt y_k;  u_k = -kp y_k + I_k - kd v_k
    v_row = {"x": c_f * cy, "p": -c_f * np.eye(n), "v": a_f * np.eye(n)}
    i_row = {"x": -(ki * config.dt)[:, None] * cy, "i": np.eye(n)} if use_integral else {}
    u_row: dict[str, np.ndarray] = {"x": -kp[:, None] * cy}
    for key, mat in v_row.items():
        u_row[key] = u_row.get(key, 0) - kd[:, None] * mat
    for key, mat in i_row.items():
        u_row[key] = u_row.get(key, 0) + mat
    # Plant input: the torque computed d samples ago (or now when d = 0).
    if d == 0:
        for key, mat in u_row.items():
            acl[sl("x"), sl(key)] += bd @ mat
        acl[sl("x"), sl("x")] += ad
    else:
        acl[sl("x"), sl("x")] = ad
        acl[sl("x"), sl(f"w{d - 1}")] = bd
        for key, mat in u_row.items():
            acl[sl("w0"), sl(key)] += mat
        for k in range(1, d):
            acl[sl(f"w{k}"), sl(f"w{k - 1}")] = np.eye(n)
    acl[sl("p"), sl("x")] = cy
    for key, mat in v_row.items():
        acl[sl("v"), sl(key)] += mat
    for key, mat in i_row.items():
        acl[sl("i"), sl(key)] += mat
    return acl
