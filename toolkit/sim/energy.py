"""Power, energy and cost of transport of a walking robot, accumulated step by step.

Per step, with joint torques ``tau`` and velocities ``qdot``:

- mechanical power ``P_mech = sum |tau qdot|`` (the energy prototype's measure: negative work
  is paid for too);
- positive mechanical power ``P_pos = sum max(tau qdot, 0)``;
- electrical power ``P_elec = P_pos + sum R (tau / (N kt))^2``: positive work plus the copper
  losses of each actuator (:meth:`toolkit.robots.ActuatorParams.joule_power`); negative work is
  assumed dissipated, not regenerated;
- cost of transport ``CoT = E_elec / (m g d)`` over the distance ``d`` travelled along ``x``
  (``inf`` when energy was spent for no distance, ``nan`` when neither).

Examples
--------
>>> from toolkit.robots import load_robot
>>> meter = EnergyMeter(load_robot("solo12"))
>>> snap = meter.update(np.full(12, 1.0), np.full(12, 0.5), dt=0.1, base_x=0.0)
>>> snap.mech_power, round(snap.joule_power, 4)
(6.0, 71.1111)
"""

from __future__ import annotations

__all__ = ["EnergyMeter", "EnergySnapshot", "EnergySummary", "cost_of_transport"]

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from toolkit.robots import Robot

GRAVITY = 9.81


def cost_of_transport(energy: float, mass: float, distance: float, *, tol: float = 1e-6) -> float:
    """Dimensionless cost of transport ``E / (m g |d|)``.

    Returns ``inf`` when ``|d| <= tol`` but energy was spent, ``nan`` when neither moved nor
    spent.

    Examples
    --------
    >>> round(cost_of_transport(9.81, 1.0, 2.0), 3), cost_of_transport(1.0, 1.0, 0.0)
    (0.5, inf)
    """
    d = abs(distance)
    if not (math.isfinite(energy) and math.isfinite(d)):
        return math.nan
    if d <= tol:
        return math.inf if energy > 0 else math.nan
    return energy / (mass * GRAVITY * d)


@dataclass(frozen=True)
class EnergySnapshot:
    """Powers of one step (W) and totals so far (J, m, s)."""

    mech_power: float
    pos_mech_power: float
    joule_power: float
    elec_power: float
    mech_energy: float
    elec_energy: float
    distance: float
    time: float
    cot: float


@dataclass(frozen=True)
class EnergySummary:
    """Averages and totals over everything the meter has seen.

    Attributes
    ----------
    avg_mech_power, avg_pos_mech_power, avg_joule_power, avg_elec_power : float
        Time averages, W (``nan`` before any time has passed).
    mech_energy, elec_energy : float
        Totals, J.
    distance : float
        Base displacement along ``x`` since the first update, m.
    duration : float
        Time integrated, s.
    cot, cot_mech : float
        Cost of transport from the electrical and the mechanical energy.
    """

    avg_mech_power: float
    avg_pos_mech_power: float
    avg_joule_power: float
    avg_elec_power: float
    mech_energy: float
    elec_energy: float
    distance: float
    duration: float
    cot: float
    cot_mech: float

    def as_dict(self) -> dict[str, Any]:
        """The fields as a plain dict."""
        return asdict(self)


class EnergyMeter:
    """Integrates joint power over time (rectangle rule, one sample per step).

    Parameters
    ----------
    robot : Robot
        Gives the actuators (Joule losses) and the total mass (CoT).
    mass : float or None
        Mass for the cost of transport; default ``robot.total_mass``.
    """

    def __init__(self, robot: Robot, mass: float | None = None) -> None:
        self.robot = robot
        self.mass = float(robot.total_mass if mass is None else mass)
        acts = [robot.actuator_of(i) for i in range(len(robot.joint_names))]
        # R / (N kt)^2 per joint: joule power = coeff * tau^2.
        self._joule = np.array([a.joule_power(np.array(1.0)) for a in acts], dtype=float)
        self.reset()

    def reset(self) -> None:
        """Forget everything accumulated."""
        self.mech_energy = 0.0
        self.pos_mech_energy = 0.0
        self.joule_energy = 0.0
        self.time = 0.0
        self._x0: float | None = None
        self._x = 0.0

    @property
    def elec_energy(self) -> float:
        """Electrical energy so far, J."""
        return self.pos_mech_energy + self.joule_energy

    @property
    def distance(self) -> float:
        """Base displacement along ``x`` since the first update, m."""
        return 0.0 if self._x0 is None else self._x - self._x0

    def update(self, tau: np.ndarray, qdot: np.ndarray, dt: float, base_x: float) -> EnergySnapshot:
        """Account for one step of length ``dt`` with torques ``tau`` at velocities ``qdot``.

        ``base_x`` is the base position along ``x`` at this step; the first update fixes the
        origin of the distance.
        """
        tau = np.asarray(tau, dtype=float)
        qdot = np.asarray(qdot, dtype=float)
        power = tau * qdot
        mech = float(np.abs(power).sum())
        pos = float(np.maximum(power, 0.0).sum())
        joule = float((self._joule * tau**2).sum())
        self.mech_energy += mech * dt
        self.pos_mech_energy += pos * dt
        self.joule_energy += joule * dt
        self.time += dt
        if self._x0 is None:
            self._x0 = float(base_x)
        self._x = float(base_x)
        return EnergySnapshot(
            mech_power=mech,
            pos_mech_power=pos,
            joule_power=joule,
            elec_power=pos + joule,
            mech_energy=self.mech_energy,
            elec_energy=self.elec_energy,
            distance=self.distance,
            time=self.time,
            cot=cost_of_transport(self.elec_energy, self.mass, self.distance),
        )

    def summary(self) -> EnergySummary:
        """Averages and totals so far."""
        t = self.time

        def avg(energy: float) -> float:
            return energy / t if t > 0 else math.nan

        return EnergySummary(
            avg_mech_power=avg(self.mech_energy),
            avg_pos_mech_power=avg(self.pos_mech_energy),
            avg_joule_power=avg(self.joule_energy),
            avg_elec_power=avg(self.elec_energy),
            mech_energy=self.mech_energy,
            elec_energy=self.elec_energy,
            distance=self.distance,
            duration=t,
            cot=cost_of_transport(self.elec_energy, self.mass, self.distance),
            cot_mech=cost_of_transport(self.mech_energy, self.mass, self.distance),
        )
