"""The actuator model of one joint group: FOC motor, gearbox, drive electronics and limits.

:class:`ActuatorParams` is what each ``[robots.<name>.actuators.<group>]`` table of
``robots.toml`` becomes (:mod:`toolkit.robot_spec` reads and validates the file); its methods
give the torque-speed envelope and the electrical powers the energy metrics use.

Examples
--------
>>> a = ActuatorParams(9.0, 0.025, 4.5e-6, 2.7, 80.0, 0.3, 2e-3, "notes")
>>> a.gear_ratio, a.bus_voltage is None
(9.0, True)
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from toolkit.errors import ToolkitInputError

__all__ = ["ActuatorParams"]

#: Actuator fields that may be left out of the constructor (``None``: derived or absent).
_OPTIONAL = frozenset({"current_limit", "bus_voltage"})
#: Actuator fields that may be 0.
_MAY_BE_ZERO = frozenset({"viscous_friction", "driver_resistance"})


@dataclass(frozen=True)
class ActuatorParams:
    """Actuator of one joint group: motor, gearbox, drive electronics and limits.

    The motor is a three-phase permanent-magnet machine under field-oriented control (FOC)
    with ``i_d = 0``, written in the amplitude-invariant ``dq`` frame the ODRI/TI firmware uses:
    ``i`` is the q-axis current (the phase-current amplitude), ``kt`` the torque per amp of it.
    With the phase resistance ``R`` and the driver's on-resistance ``R_drv`` in series with it:

    - joint torque ``tau = N kt i``, so ``i = tau / (N kt)``;
    - back-EMF on the q axis ``e = ke N qdot`` with ``ke = (2/3) kt`` (the power-balance
      identity ``(3/2) e i = tau qdot`` of the amplitude-invariant frame);
    - copper loss of the three phases ``(3/2) R i^2`` (each phase carries ``i`` peak, so
      ``i^2/2`` mean square), driver conduction loss ``(3/2) R_drv i^2``;
    - voltage limit ``|(R + R_drv) i + e| <= V_max = voltage_fraction * bus_voltage``
      (steady state, inductance neglected: at 1 kHz the electrical time constant ``L/R`` of
      ~0.6 ms is the order of the step, and the limit only binds near the no-load speed);
    - current limit ``|i| <= current_limit``, hence the torque-speed envelope
      :meth:`torque_bounds`.

    Attributes
    ----------
    gear_ratio : float
        Reduction N (motor turns per joint turn).
    torque_constant : float
        Motor-side torque constant kt, N m/A (per q-axis amp).
    rotor_inertia : float
        Motor-side rotor inertia, kg m^2.
    torque_limit, velocity_limit : float
        Joint-side limits, N m and rad/s; ``torque_limit`` may not exceed the current limit's
        torque ``N kt current_limit``.
    winding_resistance : float
        Phase (line-to-neutral) resistance R, ohm.
    viscous_friction : float
        Joint-side viscous friction, N m s/rad (may be 0).
    source : str
        Where each number comes from, assumptions marked.
    current_limit : float or None
        Largest q-axis current, A (``None``: the current giving ``torque_limit``).
    bus_voltage : float or None
        DC bus (battery) voltage, V (``None``: no voltage limit).
    voltage_fraction : float
        Largest phase-voltage amplitude as a fraction of the bus voltage (the FOC's voltage
        vector limit; 1/sqrt(3) is the most a sine space-vector modulator gives), in (0, 2/3].
    driver_resistance : float
        On-resistance per phase of the drive (MOSFET and shunt), ohm (may be 0).

    Examples
    --------
    >>> a = ActuatorParams(9.0, 0.025, 4.5e-6, 2.7, 80.0, 0.3, 2e-3, "notes")
    >>> round(a.reflected_inertia, 7), a.joint_torque_constant
    (0.0003645, 0.225)
    >>> round(a.current_limit, 6), a.torque_bounds(np.array([0.0]))[1].tolist()
    (12.0, [2.7])
    """

    gear_ratio: float
    torque_constant: float
    rotor_inertia: float
    torque_limit: float
    velocity_limit: float
    winding_resistance: float
    viscous_friction: float
    source: str
    current_limit: float | None = None
    bus_voltage: float | None = None
    voltage_fraction: float = 0.5
    driver_resistance: float = 0.0

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if field.name == "source":
                if not isinstance(value, str):
                    raise ToolkitInputError(f"source must be a string, got {value!r}")
                continue
            if value is None and field.name in _OPTIONAL:
                continue
            if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
                raise ToolkitInputError(f"{field.name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ToolkitInputError(f"{field.name} must be finite, got {value!r}")
            if field.name in _MAY_BE_ZERO and value < 0:
                raise ToolkitInputError(f"{field.name} must be >= 0, got {value!r}")
            if field.name not in _MAY_BE_ZERO and value <= 0:
                raise ToolkitInputError(f"{field.name} must be > 0, got {value!r}")
            object.__setattr__(self, field.name, float(value))
        if self.voltage_fraction > 2.0 / 3.0:
            raise ToolkitInputError(
                f"voltage_fraction must be <= 2/3 (trapezoidal limit), got {self.voltage_fraction}"
            )
        current = self.current_limit
        if current is None:
            current = self.torque_limit / self.joint_torque_constant
            object.__setattr__(self, "current_limit", current)
        # A relative 1e-9 lets a torque limit written as the product itself through.
        peak = self.joint_torque_constant * current
        if self.torque_limit > peak * (1.0 + 1e-9):
            raise ToolkitInputError(
                f"torque_limit {self.torque_limit:g} N m exceeds the current limit's torque "
                f"N kt current_limit = {peak:g} N m"
            )
        if self.bus_voltage is not None:
            stall = self.resistance * self.torque_limit / self.joint_torque_constant
            if stall > self.max_voltage:
                raise ToolkitInputError(
                    f"bus_voltage {self.bus_voltage:g} V: the torque limit needs "
                    f"{stall:g} V at stall, more than voltage_fraction x bus_voltage = "
                    f"{self.max_voltage:g} V"
                )

    @property
    def reflected_inertia(self) -> float:
        """Rotor inertia seen at the joint, N^2 J (kg m^2)."""
        return self.gear_ratio**2 * self.rotor_inertia

    @property
    def joint_torque_constant(self) -> float:
        """Joint-side torque per phase current, N kt (N m/A)."""
        return self.gear_ratio * self.torque_constant

    @property
    def back_emf_constant(self) -> float:
        """Motor-side q-axis back-EMF per motor speed, ``ke = (2/3) kt`` (V s/rad)."""
        return 2.0 * self.torque_constant / 3.0

    @property
    def resistance(self) -> float:
        """Phase resistance in the current's path: winding plus driver, ohm."""
        return self.winding_resistance + self.driver_resistance

    @property
    def max_voltage(self) -> float:
        """Largest phase-voltage amplitude, ``voltage_fraction * bus_voltage`` (inf if none)."""
        if self.bus_voltage is None:
            return math.inf
        return self.voltage_fraction * self.bus_voltage

    @property
    def no_load_speed(self) -> float:
        """Joint speed at which the back-EMF takes the whole voltage, rad/s (inf if none).

        Examples
        --------
        >>> a = ActuatorParams(9.0, 0.025, 4.5e-6, 2.7, 80.0, 0.3, 2e-3, "n", 12.0, 24.0)
        >>> round(a.no_load_speed, 3)
        80.0
        """
        return self.max_voltage / (self.back_emf_constant * self.gear_ratio)

    @property
    def knee_speed(self) -> float:
        """Joint speed up to which the full torque limit is available, rad/s (inf if none).

        Above it the voltage limit, not the current limit, bounds the motoring torque.
        """
        current = self.torque_limit / self.joint_torque_constant
        free = self.max_voltage - self.resistance * current
        return free / (self.back_emf_constant * self.gear_ratio)

    def phase_current(self, tau: np.ndarray) -> np.ndarray:
        """q-axis (phase amplitude) current of joint torque ``tau``, ``tau / (N kt)`` (A)."""
        return np.asarray(tau, dtype=float) / self.joint_torque_constant

    def torque_bounds(self, qdot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(lowest, highest)`` joint torque the drive can apply at joint speed ``qdot``.

        The current limit (through ``torque_limit``) and the voltage limit
        ``|R i + ke N qdot| <= V_max``, elementwise.

        Examples
        --------
        >>> a = ActuatorParams(9.0, 0.025, 4.5e-6, 2.7, 80.0, 0.3, 2e-3, "n", 12.0, 24.0)
        >>> lo, hi = a.torque_bounds(np.array([0.0, 75.0, 90.0]))
        >>> np.round(hi, 4).tolist(), lo.tolist()
        ([2.7, 0.5625, -1.125], [-2.7, -2.7, -2.7])
        """
        w = np.asarray(qdot, dtype=float)
        limit = self.torque_limit
        if self.bus_voltage is None:
            full = np.full(w.shape, limit)
            return -full, full
        emf = self.back_emf_constant * self.gear_ratio * w
        scale = self.joint_torque_constant / self.resistance
        hi = np.minimum(limit, scale * (self.max_voltage - emf))
        lo = np.maximum(-limit, scale * (-self.max_voltage - emf))
        return lo, hi

    def joule_power(self, tau: np.ndarray) -> np.ndarray:
        """Copper loss of the three windings producing joint torque ``tau``: ``(3/2) R i^2``
        elementwise (W).

        Examples
        --------
        >>> a = ActuatorParams(9.0, 0.025, 4.5e-6, 2.7, 80.0, 0.3, 2e-3, "notes")
        >>> np.round(a.joule_power(np.array([0.0, 2.25])), 9).tolist()
        [0.0, 45.0]
        """
        current = self.phase_current(tau)
        return 1.5 * self.winding_resistance * current**2

    def driver_power(self, tau: np.ndarray) -> np.ndarray:
        """Conduction loss of the drive, ``(3/2) R_drv i^2`` elementwise (W)."""
        current = self.phase_current(tau)
        return 1.5 * self.driver_resistance * current**2

    def electrical_power(self, tau: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """Power the drive draws from the DC bus, ``tau qdot + (3/2)(R + R_drv) i^2``
        elementwise (W); negative when the joint is braked harder than its losses.

        Examples
        --------
        >>> a = ActuatorParams(9.0, 0.025, 4.5e-6, 2.7, 80.0, 0.3, 2e-3, "notes")
        >>> np.round(a.electrical_power(np.array([2.25, -2.25]), np.array([2.0, 30.0])), 9)
        array([ 49.5, -22.5])
        """
        tau = np.asarray(tau, dtype=float)
        current = self.phase_current(tau)
        return tau * np.asarray(qdot, dtype=float) + 1.5 * self.resistance * current**2
