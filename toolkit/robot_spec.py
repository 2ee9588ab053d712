"""The ``robots.toml`` schema: each robot's entry, validated, and its actuator data.

A robot is data, not code: :mod:`toolkit.robots` builds the Pinocchio model from an entry read
here. Every key is checked (unknown or missing keys, wrong types, one actuator table per joint
group) and a bad entry is refused with one line naming the robot and the key. The actuator
model each ``actuators`` table becomes, :class:`ActuatorParams`, is in :mod:`toolkit.actuator`
(re-exported here).

Examples
--------
>>> default, specs = load_robot_specs()
>>> default, sorted(specs)
('solo12', ['a1', 'go1', 'solo12'])
"""

from __future__ import annotations

import dataclasses
import functools
import math
import tomllib
import types
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from toolkit.actuator import ActuatorParams
from toolkit.errors import ToolkitInputError

__all__ = [
    "GROUP_ROLES",
    "ActuatorParams",
    "DesignScales",
    "GaitParams",
    "default_design",
    "load_robot_specs",
    "robot_spec_path",
]

#: Generic roles of the three joint groups of a leg, in order from the body outwards.
GROUP_ROLES: tuple[str, ...] = ("hip_abduction", "hip_flexion", "knee")


def load_robot_specs() -> tuple[str, Mapping[str, _RobotSpec]]:
    """``(default robot name, name -> validated entry)`` of the packaged ``robots.toml``."""
    return _load_spec()


def default_design() -> DesignScales:
    """The ``[design]`` table of the file's default robot (for families given without one).

    Examples
    --------
    >>> default_design().kd_time
    0.05
    """
    default, specs = _load_spec()
    return specs[default].design


def robot_spec_path() -> Path:
    """Path of the ``robots.toml`` file the robots are read from.

    Examples
    --------
    >>> robot_spec_path().name
    'robots.toml'
    """
    return Path(str(resources.files("toolkit").joinpath("data", "robots.toml")))


@dataclass(frozen=True)
class GaitParams:
    """``[robots.<name>.gait]``: the robot's trot, sized to its legs.

    Attributes
    ----------
    trot_pairs : tuple of tuple of str
        The two diagonal leg pairs, by the robot's leg names; the first pair swings first.
    period : float
        Gait period, s (one swing of each pair).
    duty : float
        Fraction of the period a foot is on the ground, in (0, 1).
    speed : float
        Forward speed, m/s.
    step_height : float
        Swing-foot lift, m.
    source : str
        How the numbers were chosen (scaling rule, references).

    Examples
    --------
    >>> GaitParams((("A", "D"), ("B", "C")), 0.45, 0.5, 0.25, 0.045, "n").period
    0.45
    """

    trot_pairs: tuple[tuple[str, ...], ...]
    period: float
    duty: float
    speed: float
    step_height: float
    source: str


@dataclass(frozen=True)
class DesignScales:
    """``[robots.<name>.design]``: the scales of the fixed-gain design grid and hand gains.

    With ``Kp_max`` the torque-limited proportional gain (torque limit / step size), the design
    grid spans ``Kp`` up to ``Kp_max``, ``Kd`` up to ``kd_time * Kp_max`` and ``Ki`` up to
    ``0.2 * ki_rate * Kp_max`` (:mod:`toolkit.certify.design`).

    Attributes
    ----------
    kd_time : float
        Largest ``Kd / Kp_max`` of the grid, s.
    ki_rate : float
        ``Ki`` scale per ``Kp_max``, 1/s (the grid reaches 0.2 of it).
    hand_tuned : tuple of float
        The robot's hand-tuned ``(Kp, Ki, Kd)``, the baseline every report compares with.
    source : str
        Where the numbers come from.

    Examples
    --------
    >>> DesignScales(0.05, 50.0, (3.0, 0.0, 0.3), "n").kd_time
    0.05
    """

    kd_time: float
    ki_rate: float
    hand_tuned: tuple[float, float, float]
    source: str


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
    gait: GaitParams
    design: DesignScales


_STR_KEYS = ("example_robot_data", "reference_configuration", "source")
_LIST_KEYS = ("legs", "foot_frames", "group_names", "group_roles")
_TABLE_KEYS = ("leg_joints", "actuators", "gait", "design")
_ROBOT_KEYS = frozenset((*_STR_KEYS, *_LIST_KEYS, *_TABLE_KEYS, "control_period"))
_ACTUATOR_KEYS = frozenset(f.name for f in dataclasses.fields(ActuatorParams))
_GAIT_KEYS = frozenset(f.name for f in dataclasses.fields(GaitParams))
_DESIGN_KEYS = frozenset(f.name for f in dataclasses.fields(DesignScales))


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
        gait=_parse_gait(entry["gait"], legs, fail),
        design=_parse_design(entry["design"], fail),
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


def _check_table(
    table: Any, name: str, keys: frozenset[str], fail: Callable[[str, str], ToolkitInputError]
) -> None:
    if not isinstance(table, Mapping):
        raise fail(name, "must be a table")
    for k in sorted(set(table) ^ keys):
        raise fail(f"{name}.{k}", "unknown key" if k in table else "missing")
    if not isinstance(table["source"], str):
        raise fail(f"{name}.source", "must be a string")


def _number(value: Any) -> bool:
    return not isinstance(value, bool) and isinstance(value, int | float) and math.isfinite(value)


def _parse_gait(
    table: Any, legs: tuple[str, ...], fail: Callable[[str, str], ToolkitInputError]
) -> GaitParams:
    _check_table(table, "gait", _GAIT_KEYS, fail)
    pairs = table["trot_pairs"]
    ok = isinstance(pairs, list) and len(pairs) == 2
    ok = ok and all(isinstance(p, list) and all(isinstance(x, str) for x in p) for p in pairs)
    if not ok:
        raise fail("gait.trot_pairs", f"must be two lists of leg names, got {pairs!r}")
    named = [leg for pair in pairs for leg in pair]
    if sorted(named) != sorted(legs):
        raise fail("gait.trot_pairs", f"must name each leg of {list(legs)} once, got {pairs!r}")
    for key, ok_range in (("period", "> 0"), ("duty", "in (0, 1)"), ("speed", ">= 0"),
                          ("step_height", ">= 0")):  # fmt: skip
        value = table[key]
        good = _number(value) and {
            "period": value > 0, "duty": 0 < value < 1, "speed": value >= 0,
            "step_height": value >= 0,
        }[key]  # fmt: skip
        if not good:
            raise fail(f"gait.{key}", f"must be a number {ok_range}, got {value!r}")
    return GaitParams(
        trot_pairs=tuple(tuple(p) for p in pairs),
        period=float(table["period"]),
        duty=float(table["duty"]),
        speed=float(table["speed"]),
        step_height=float(table["step_height"]),
        source=table["source"],
    )


def _parse_design(table: Any, fail: Callable[[str, str], ToolkitInputError]) -> DesignScales:
    _check_table(table, "design", _DESIGN_KEYS, fail)
    for key in ("kd_time", "ki_rate"):
        if not (_number(table[key]) and table[key] > 0):
            raise fail(f"design.{key}", f"must be a positive number, got {table[key]!r}")
    hand = table["hand_tuned"]
    if not (isinstance(hand, list) and len(hand) == 3 and all(_number(x) and x >= 0
                                                                  for x in hand)):  # fmt: skip
        raise fail("design.hand_tuned", f"must be three numbers >= 0 (Kp, Ki, Kd), got {hand!r}")
    return DesignScales(
        kd_time=float(table["kd_time"]),
        ki_rate=float(table["ki_rate"]),
        hand_tuned=(float(hand[0]), float(hand[1]), float(hand[2])),
        source=table["source"],
    )
