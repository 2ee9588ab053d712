"""Model-based joint torques of the trot reference, tabulated over one gait period.

Two feedforwards and one floor, all computed with Pinocchio on the robot's floating-base model
at the gait's reference configurations (base level at the nominal height; a constant forward
base velocity changes no joint torque, so the base is taken at rest):

- ``"static"``: ``tau = g_j(q) - sum_i J_i^T f_i`` with ``g_j`` the joint rows of the
  generalised gravity (leg gravity) and ``f_i = (0, 0, m g / n_stance)`` an equal share of the
  robot's weight pushed up through each stance foot ``i`` (``J_i``: joint columns of the
  foot's translation Jacobian, world-aligned).
- ``"id"``: inverse dynamics of the reference. ``pin.rnea(q, v, a)`` with the joint velocities
  and accelerations of the reference (central differences of the tabulated IK) gives the joint
  torques and the base wrench a fixed base would need; the base *force* is shared equally
  among the stance feet (``f_i = F_base / n_stance``; the base moment is not balanced) and
  mapped back through the feet's Jacobians. Swing legs carry only their own dynamics.
- :func:`id_floor_power` is the period average of ``sum |tau_id qdot_ref|``: the mechanical
  power the reference trajectory itself costs with that load sharing, a floor no tracking
  controller of this gait can beat by much.

Examples
--------
>>> from toolkit.gait import TrotGait
>>> from toolkit.robots import load_robot
>>> table = GaitTorqueTable(TrotGait(load_robot("solo12")), "static")
>>> table(0.0).shape
(12,)
"""

from __future__ import annotations

__all__ = [
    "FEEDFORWARDS",
    "GaitTorqueTable",
    "id_floor_battery_power",
    "id_floor_power",
    "stance_torques",
]

from typing import Literal

import numpy as np
import pinocchio as pin

from toolkit.errors import ToolkitInputError
from toolkit.gait import TrotGait
from toolkit.robots import Robot
from toolkit.sim.energy import loss_coefficients

#: Names accepted by :class:`GaitTorqueTable` (and ``simulate(feedforward=...)``).
FEEDFORWARDS: tuple[str, ...] = ("static", "id")

GRAVITY = 9.81


def stance_torques(
    robot: Robot,
    q: np.ndarray,
    contacts: np.ndarray,
    v_joints: np.ndarray | None = None,
    a_joints: np.ndarray | None = None,
    *,
    data: pin.Data | None = None,
) -> np.ndarray:
    """Joint torques (12,) holding the robot at ``q`` with the load shared among stance feet.

    Without velocities and accelerations this is the static feedforward (the stance feet carry
    equal shares of the weight); with them, the inverse dynamics of the motion (the stance feet
    carry equal shares of the base force).

    Examples
    --------
    >>> from toolkit.robots import load_robot
    >>> robot = load_robot("solo12")
    >>> tau = stance_torques(robot, robot.q_standing, np.ones(4, bool))
    >>> bool(np.allclose(tau[[2, 5]], tau[[5, 2]], atol=1e-3))  # FL/FR knees alike
    True
    """
    chains = _StanceChains(robot)
    return chains.torques(data or robot.model.createData(), q, contacts, v_joints, a_joints)


class _StanceChains:
    """What :func:`stance_torques` reads of a robot, looked up once (a gait's torque table
    calls it at every sample): velocity indices of the joints, foot frames, total mass."""

    def __init__(self, robot: Robot) -> None:
        self.model = model = robot.model
        n = len(robot.joint_names)
        self.vi = np.array([robot.v_index(j) for j in range(n)])
        self.frames = [model.getFrameId(f) for f in robot.foot_frames]
        self.weight = robot.total_mass * GRAVITY

    def torques(
        self,
        data: pin.Data,
        q: np.ndarray,
        contacts: np.ndarray,
        v_joints: np.ndarray | None = None,
        a_joints: np.ndarray | None = None,
    ) -> np.ndarray:
        """:func:`stance_torques` on ``data``."""
        model, vi = self.model, self.vi
        v = np.zeros(model.nv)
        a = np.zeros(model.nv)
        if v_joints is not None:
            v[vi] = v_joints
        if a_joints is not None:
            a[vi] = a_joints
        tau_full = pin.rnea(model, data, np.asarray(q, float), v, a)
        stance = [i for i, c in enumerate(contacts) if c]
        if not stance:
            return np.array(tau_full[vi])
        if v_joints is None and a_joints is None:
            force = np.array([0.0, 0.0, self.weight])
        else:
            # Base force in the base frame = world frame (the reference base is level).
            force = np.array(tau_full[:3])
        share = force / len(stance)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        tau = np.array(tau_full[vi])
        for i in stance:
            jac = pin.getFrameJacobian(model, data, self.frames[i], pin.LOCAL_WORLD_ALIGNED)
            tau -= jac[:3, vi].T @ share
        return tau


class GaitTorqueTable:
    """Feedforward torques of a gait, tabulated over one period and interpolated in phase.

    Parameters
    ----------
    gait : TrotGait
        The reference.
    kind : {"static", "id"}
        Which torques (see the module docstring).

    Attributes
    ----------
    torques, rates : ndarray, shape (n + 1, 12)
        Torques and joint reference velocities at the table's samples (last row = first).
    """

    def __init__(self, gait: TrotGait, kind: Literal["static", "id"] | str) -> None:
        if kind not in FEEDFORWARDS:
            raise ToolkitInputError(
                f"unknown feedforward {kind!r}; known: {', '.join(FEEDFORWARDS)} (or None)"
            )
        self.gait, self.kind = gait, kind
        robot = gait.robot
        n = gait.samples_per_period
        self.period = gait.config.period
        h = self.period / n
        data = robot.model.createData()
        chains = _StanceChains(robot)
        torques = np.empty((n + 1, len(robot.joint_names)))
        rates = np.empty_like(torques)
        for k in range(n):
            t = k * h
            q = gait.configuration(t)
            qd = gait.joint_reference_rate(t)
            rates[k] = qd
            contacts = gait.contacts(t + 1e-9)
            if kind == "static":
                torques[k] = chains.torques(data, q, contacts)
            else:
                qdd = (
                    gait.joint_reference(t + h)
                    - 2 * gait.joint_reference(t)
                    + gait.joint_reference(t - h)
                ) / h**2
                torques[k] = chains.torques(data, q, contacts, qd, qdd)
        torques[n], rates[n] = torques[0], rates[0]
        self.torques, self.rates = torques, rates
        self._n = n

    def __call__(self, t: float) -> np.ndarray:
        """Torques (12,) at time ``t``, linear interpolation in phase."""
        x = (t / self.period) % 1.0 * self._n
        k = min(int(x), self._n - 1)
        f = x - k
        return (1 - f) * self.torques[k] + f * self.torques[k + 1]

    def at(self, times: np.ndarray) -> np.ndarray:
        """Torques ``(m, 12)`` at many times: the same floats as calling the table at each.

        Examples
        --------
        >>> from toolkit.gait import TrotGait
        >>> from toolkit.robots import load_robot
        >>> table = GaitTorqueTable(TrotGait(load_robot("solo12")), "static")
        >>> bool((table.at(np.array([0.0, 0.3]))[1] == table(0.3)).all())
        True
        """
        x = (np.asarray(times, dtype=float) / self.period) % 1.0 * self._n
        k = np.minimum(x.astype(np.intp), self._n - 1)
        f = (x - k)[:, None]
        return (1 - f) * self.torques[k] + f * self.torques[k + 1]


def id_floor_power(gait: TrotGait, table: GaitTorqueTable | None = None) -> float:
    """Period average of ``sum |tau_id qdot_ref|`` of the gait's inverse dynamics, W.

    Examples
    --------
    >>> from toolkit.robots import load_robot
    >>> floor = id_floor_power(TrotGait(load_robot("solo12")))
    >>> 0.5 < floor < 5.0
    True
    """
    table = table if table is not None and table.kind == "id" else GaitTorqueTable(gait, "id")
    power = np.abs(table.torques[:-1] * table.rates[:-1]).sum(axis=1)
    return float(power.mean())


def id_floor_battery_power(gait: TrotGait, table: GaitTorqueTable | None = None) -> float:
    """Period average of the battery power that the gait's inverse-dynamics torques cost, W.

    The energy model of :mod:`toolkit.envs.metrics` (no regeneration) applied to the reference
    gait followed exactly: ``sum max(tau qdot + (3/2)(R + R_drv) i^2, 0)``. The copper loss is
    set by the torques that carry the body in the reference posture, which no choice of gains
    changes while the gait is tracked: this is the part of the battery power that gain
    adaptation cannot reach at equal tracking.

    Examples
    --------
    >>> from toolkit.robots import load_robot
    >>> gait = TrotGait(load_robot("solo12"))
    >>> id_floor_battery_power(gait) > 10 * id_floor_power(gait)
    True
    """
    table = table if table is not None and table.kind == "id" else GaitTorqueTable(gait, "id")
    copper, driver = loss_coefficients(gait.robot)
    tau, rates = table.torques[:-1], table.rates[:-1]
    bus = tau * rates + tau * tau * (copper + driver)
    return float(np.maximum(bus, 0.0).sum(axis=1).mean())
