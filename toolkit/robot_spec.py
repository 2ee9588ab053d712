"""The ``robots.toml`` schema: each robot's entry, validated, and its actuator data.

A robot is data, not code: :mod:`toolkit.robots` builds the Pinocchio model from an entry read
here. Every key is checked (unknown or missing keys, wrong types, one actuator table per joint
group) and a bad entry is refused with one line naming the robot and the key.

Examples
--------
>>> default, specs = load_robot_specs()
>>> default, sorted(specs)
('solo12', ['go1', 'solo12'])
"""

from __future__ import annotations

import dataclasses
import functools
import math
import tomllib
import types
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.errors import ToolkitInputError

__all__ = ["GROUP_ROLES", "ActuatorParams", "load_robot_specs", "robot_spec_path"]

#: Generic roles of the three joint groups of a leg, in order from the body outwards.
GROUP_ROLES: tuple[str, ...] = ("hip_abduction", "hip_flexion", "knee")


def load_robot_specs() -> tuple[str, Mapping[str, _RobotSpec]]:
    """``(default robot name, name -> validated entry)`` of the packaged ``robots.toml``."""
    return _load_spec()


def robot_spec_path() -> Path:
    """Path of the ``robots.toml`` file the robots are read from.

    Examples
    --------
    >>> robot_spec_path().name
    'robots.toml'
    """
    return Path(str(resources.files("toolkit").joinpath("data", "robots.toml")))


@dataclass(frozen=True)
class ActuatorParams:
    """Actuator of one joint group: motor, gearbox and limits.

    Attributes
    ----------
    gear_ratio : float
        Reduction N (motor turns per joint turn).
    torque_constant : float
        Motor-side torque constant kt, N m/A.
    rotor_inertia : float
        Motor-side rotor inertia, kg m^2.
    torque_limit, velocity_limit : float
        Joint-side limits, N m and rad/s.
    winding_resistance : float
        Phase resistance, ohm.
    viscous_friction : float
        Joint-side viscous friction, N m s/rad (may be 0).
    source : str
        Where each number comes from, assumptions marked.

    Examples
    --------
    >>> a = ActuatorParams(9.0, 0.025, 4.5e-6, 2.7, 80.0, 0.3, 2e-3, "notes")
    >>> round(a.reflected_inertia, 7), a.joint_torque_constant
    (0.0003645, 0.225)
    """

    gear_ratio: float
    torque_constant: float
    rotor_inertia: float
    torque_limit: float
    velocity_limit: float
    winding_resistance: float
    viscous_friction: float
    source: str

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if field.name == "source":
                if not isinstance(value, str):
                    raise ToolkitInputError(f"source must be a string, got {value!r}")
                continue
            if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
                raise ToolkitInputError(f"{field.name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ToolkitInputError(f"{field.name} must be finite, got {value!r}")
            if field.name == "viscous_friction" and value < 0:
                raise ToolkitInputError(f"{field.name} must be >= 0, got {value!r}")
            if field.name != "viscous_friction" and value <= 0:
                raise ToolkitInputError(f"{field.name} must be > 0, got {value!r}")
            object.__setattr__(self, field.name, float(value))

    @property
    def reflected_inertia(self) -> float:
        """Rotor inertia seen at the joint, N^2 J (kg m^2)."""
        return self.gear_ratio**2 * self.rotor_inertia

    @property
    def joint_torque_constant(self) -> float:
        """Joint-side torque per phase current, N kt (N m/A)."""
        return self.gear_ratio * self.torque_constant

    def joule_power(self, tau: np.ndarray) -> np.ndarray:
        """Copper loss R i^2 of producing joint torque ``tau``, elementwise (W).

        Examples
        --------
        >>> a = ActuatorParams(9.0, 0.025, 4.5e-6, 2.7, 80.0, 0.3, 2e-3, "notes")
        >>> a.joule_power(np.array([0.0, 2.25])).tolist()
        [0.0, 30.0]
        """
        current = np.asarray(tau, dtype=float) / self.joint_torque_constant
        return self.winding_resistance * current**2


@dataclass(frozen=True)
class _RobotSpec:
    """One validated ``[robots.<name>]`` entry of ``robots.toml``."""

    example_robot_data: str
    reference_configuration: str
    control_period: float
    legs: tuple[str, ...]
    foot_frames: tuple[str, ...]
    group_names: tuple[str, ...]
    group_roles: tuple[str, ...]
    source: str
    leg_joints: Mapping[str, tuple[str, ...]]
    actuators: Mapping[str, ActuatorParams]


_STR_KEYS = ("example_robot_data", "reference_configuration", "source")
_LIST_KEYS = ("legs", "foot_frames", "group_names", "group_roles")
_TABLE_KEYS = ("leg_joints", "actuators")
_ROBOT_KEYS = frozenset((*_STR_KEYS, *_LIST_KEYS, *_TABLE_KEYS, "control_period"))
_ACTUATOR_KEYS = frozenset(f.name for f in dataclasses.fields(ActuatorParams))


@functools.cache
def _load_spec() -> tuple[str, Mapping[str, _RobotSpec]]:
    text = resources.files("toolkit").joinpath("data", "robots.toml").read_text("utf-8")
    return _parse_spec_text(text)


def _parse_spec_text(text: str) -> tuple[str, Mapping[str, _RobotSpec]]:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ToolkitInputError(f"robots.toml: not valid TOML: {exc}") from exc
    return _parse_spec(data)


def _parse_spec(data: Mapping[str, Any]) -> tuple[str, Mapping[str, _RobotSpec]]:
    """Validate the parsed ``robots.toml``; return (default name, name -> spec)."""
    unknown = set(data) - {"default", "robots"}
    if unknown:
        raise ToolkitInputError(f"robots.toml: unknown top-level key(s) {sorted(unknown)}")
    robots = data.get("robots")
    if not isinstance(robots, Mapping) or not robots:
        raise ToolkitInputError("robots.toml: missing or empty [robots] table")
    specs = {name: _parse_robot(name, entry) for name, entry in robots.items()}
    default = data.get("default")
    if default not in specs:
        raise ToolkitInputError(f"robots.toml: default {default!r} is not a robot entry")
    return str(default), types.MappingProxyType(specs)


def _parse_robot(name: str, entry: Any) -> _RobotSpec:
    def fail(key: str, why: str) -> ToolkitInputError:
        return ToolkitInputError(f"robots.toml: robot '{name}': key '{key}': {why}")

    if not isinstance(entry, Mapping):
        raise fail("robots." + name, "must be a table")
    for key in sorted(set(entry) - _ROBOT_KEYS):
        raise fail(key, f"unknown key; allowed keys: {', '.join(sorted(_ROBOT_KEYS))}")
    for key in sorted(_ROBOT_KEYS - set(entry)):
        raise fail(key, "missing")
    for key in _STR_KEYS:
        if not isinstance(entry[key], str):
            raise fail(key, f"must be a string, got {entry[key]!r}")
    for key in _LIST_KEYS:
        value = entry[key]
        if not (isinstance(value, list) and value and all(isinstance(v, str) for v in value)):
            raise fail(key, f"must be a non-empty list of strings, got {value!r}")
        if len(set(value)) != len(value):
            raise fail(key, f"duplicate names in {value!r}")
    period = entry["control_period"]
    if isinstance(period, bool) or not isinstance(period, int | float) or not period > 0:
        raise fail("control_period", f"must be a positive number, got {period!r}")
    legs, groups = tuple(entry["legs"]), tuple(entry["group_names"])
    if len(entry["foot_frames"]) != len(legs):
        raise fail("foot_frames", f"need one per leg ({len(legs)})")
    if tuple(entry["group_roles"]) != GROUP_ROLES[: len(groups)] or len(groups) > 3:
        raise fail("group_roles", f"must be {list(GROUP_ROLES)}, one per group")
    leg_joints = entry["leg_joints"]
    if not isinstance(leg_joints, Mapping) or tuple(leg_joints) != legs:
        raise fail("leg_joints", f"must be a table with the legs {list(legs)} in order")
    for leg, joints in leg_joints.items():
        if not (isinstance(joints, list) and len(joints) == len(groups)):
            raise fail(f"leg_joints.{leg}", f"must list {len(groups)} joint names")
        if not all(isinstance(j, str) for j in joints):
            raise fail(f"leg_joints.{leg}", "joint names must be strings")
    actuators = entry["actuators"]
    if not isinstance(actuators, Mapping) or set(actuators) != set(groups):
        raise fail("actuators", f"must have exactly one table per group {list(groups)}")
    params = {}
    for group in groups:
        table = actuators[group]
        key = f"actuators.{group}"
        if not isinstance(table, Mapping):
            raise fail(key, "must be a table")
        for k in sorted(set(table) ^ _ACTUATOR_KEYS):
            raise fail(f"{key}.{k}", "unknown key" if k in table else "missing")
        try:
            params[group] = ActuatorParams(**table)
        except ToolkitInputError as exc:
            raise fail(key, str(exc)) from exc
    return _RobotSpec(
        example_robot_data=entry["example_robot_data"],
        reference_configuration=entry["reference_configuration"],
        control_period=float(period),
        legs=legs,
        foot_frames=tuple(entry["foot_frames"]),
        group_names=groups,
        group_roles=tuple(entry["group_roles"]),
        source=entry["source"],
        leg_joints=types.MappingProxyType({k: tuple(v) for k, v in leg_joints.items()}),
        actuators=types.MappingProxyType(params),
    )
