"""Robot models: Pinocchio model, joint groups and actuator data of each robot.

A robot is a data entry in ``toolkit/data/robots.toml``, not code: this module reads the entry,
loads the model from example-robot-data and checks that the two agree. The URDF's effort and
velocity limits are ignored (Solo12's are placeholders); the limits come from ``robots.toml``.

Examples
--------
>>> robot = load_robot("solo12")
>>> robot.model.nq, robot.model.nv, robot.group_names
(19, 18, ('HAA', 'HFE', 'KFE'))
"""

from __future__ import annotations

__all__ = [
    "GROUP_ROLES",
    "ActuatorParams",
    "Robot",
    "available_robots",
    "load_robot",
    "robot_spec_path",
]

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
import pinocchio as pin

from toolkit.errors import ToolkitInputError

#: Generic roles of the three joint groups of a leg, in order from the body outwards.
GROUP_ROLES: tuple[str, ...] = ("hip_abduction", "hip_flexion", "knee")


def load_robot(name: str | None = None) -> Robot:
    """Load a robot described in ``robots.toml`` (cached per name).

    Parameters
    ----------
    name : str, optional
        Robot name, one of :func:`available_robots`; default: the file's ``default``
        (``"solo12"``).

    Returns
    -------
    Robot
        The shared, immutable robot; do not mutate ``robot.model`` (copy it first).

    Raises
    ------
    ToolkitInputError
        If the name is unknown or the entry does not match the model.

    Examples
    --------
    >>> load_robot("go1").joint_names[:3]
    ('FL_hip_joint', 'FL_thigh_joint', 'FL_calf_joint')
    >>> load_robot("xyz")
    Traceback (most recent call last):
    ...
    toolkit.errors.ToolkitInputError: unknown robot 'xyz'; known robots: go1, solo12
    """
    default, specs = _load_spec()
    name = default if name is None else name
    if not isinstance(name, str) or name not in specs:
        known = ", ".join(sorted(specs))
        raise ToolkitInputError(f"unknown robot {name!r}; known robots: {known}")
    return _build_robot(name)


def available_robots() -> tuple[str, ...]:
    """Names of the robots in ``robots.toml``, sorted.

    Examples
    --------
    >>> available_robots()
    ('go1', 'solo12')
    """
    return tuple(sorted(_load_spec()[1]))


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


@dataclass(frozen=True, eq=False)
class Robot:
    """A legged robot: floating-base Pinocchio model, joint groups and actuators.

    ``model`` is the URDF model as example-robot-data loads it (free-flyer root, armature 0):
    add :meth:`armature` for rotor inertia, or use :meth:`fixed_base_model`. Joints may be
    given by name or by index into ``joint_names``.

    Examples
    --------
    >>> robot = load_robot()
    >>> robot.legs, robot.groups["KFE"]
    (('FL', 'FR', 'HL', 'HR'), (2, 5, 8, 11))
    >>> robot.q_index("FR_HAA"), robot.v_index(3), robot.group_of("HL_HFE")
    (10, 9, 'HFE')
    """

    name: str
    model: pin.Model
    urdf_path: Path
    package_root: Path
    joint_names: tuple[str, ...]
    legs: tuple[str, ...]
    foot_frames: tuple[str, ...]
    groups: Mapping[str, tuple[int, ...]]
    actuators: Mapping[str, ActuatorParams]
    q_standing: np.ndarray
    control_period: float
    roles: Mapping[str, str]
    payload_fraction: float = 0.0

    def data(self) -> pin.Data:
        """A fresh ``pin.Data`` for :attr:`model` (one per thread or computation)."""
        return self.model.createData()

    @property
    def total_mass(self) -> float:
        """Total mass of the model, kg.

        Examples
        --------
        >>> round(load_robot("solo12").total_mass, 2)
        2.5
        """
        return float(pin.computeTotalMass(self.model))

    @property
    def group_names(self) -> tuple[str, ...]:
        """The robot's group names, in per-leg joint order."""
        return tuple(self.groups)

    def group_for_role(self, role: str) -> str:
        """The robot's group name for a generic role of :data:`GROUP_ROLES`.

        Examples
        --------
        >>> load_robot("go1").group_for_role("knee")
        'calf'
        """
        for group, group_role in self.roles.items():
            if group_role == role:
                return group
        raise ToolkitInputError(f"unknown role {role!r}; known roles: {', '.join(GROUP_ROLES)}")

    def group_of(self, joint: str | int) -> str:
        """Group name of a joint (name or index into ``joint_names``)."""
        i = self._index(joint)
        return next(g for g, members in self.groups.items() if i in members)

    def leg_of(self, joint: str | int) -> str:
        """Leg name of a joint (name or index into ``joint_names``)."""
        return self.legs[self._index(joint) // len(self.groups)]

    def actuator_of(self, joint: str | int) -> ActuatorParams:
        """Actuator parameters of a joint's group."""
        return self.actuators[self.group_of(joint)]

    def q_index(self, joint: str | int) -> int:
        """Index of a joint in the configuration vector q (7 + i for a free-flyer)."""
        return int(self.model.joints[self._joint_id(joint)].idx_q)

    def v_index(self, joint: str | int) -> int:
        """Index of a joint in the velocity vector v (6 + i for a free-flyer)."""
        return int(self.model.joints[self._joint_id(joint)].idx_v)

    def torque_limits(self) -> np.ndarray:
        """Joint torque limits, N m, shape (n_joints,), from ``robots.toml``."""
        return np.array([self.actuator_of(i).torque_limit for i in range(len(self.joint_names))])

    def velocity_limits(self) -> np.ndarray:
        """Joint velocity limits, rad/s, shape (n_joints,), from ``robots.toml``."""
        return np.array([self.actuator_of(i).velocity_limit for i in range(len(self.joint_names))])

    def armature(self) -> np.ndarray:
        """Reflected rotor inertia per velocity dof, shape (nv,), 0 on the base, kg m^2.

        Examples
        --------
        >>> arm = load_robot().armature()
        >>> arm.shape, float(arm[0]), round(float(arm[6]), 7)
        ((18,), 0.0, 0.0003645)
        """
        arm = np.zeros(self.model.nv)
        for i in range(len(self.joint_names)):
            arm[self.v_index(i)] = self.actuator_of(i).reflected_inertia
        return arm

    def fixed_base_model(self) -> pin.Model:
        """The same URDF with the base welded to the world; armature = reflected inertia.

        Examples
        --------
        >>> m = load_robot().fixed_base_model()
        >>> m.nq, round(float(m.armature[0]), 7)
        (12, 0.0003645)
        """
        model = pin.buildModelFromUrdf(str(self.urdf_path))
        armature = np.array(model.armature, dtype=float)
        for i, joint in enumerate(self.joint_names):
            armature[model.joints[model.getJointId(joint)].idx_v] = self.actuator_of(
                i
            ).reflected_inertia
        model.armature = armature
        return model

    def with_payload(self, fraction: float) -> Robot:
        """Copy whose base body mass and rotational inertia are (1 + fraction) x nominal.

        ``fraction`` is relative to the nominal base (it does not compound), in [0, 2].

        Examples
        --------
        >>> robot = load_robot()
        >>> heavy = robot.with_payload(0.5)
        >>> added = heavy.total_mass - robot.total_mass
        >>> bool(np.isclose(added, 0.5 * robot.model.inertias[1].mass))
        True
        """
        if isinstance(fraction, bool) or not isinstance(fraction, int | float | np.floating):
            raise ToolkitInputError(f"payload fraction must be a number, got {fraction!r}")
        if not (math.isfinite(fraction) and 0.0 <= fraction <= 2.0):
            raise ToolkitInputError(f"payload fraction must be in [0, 2], got {fraction!r}")
        model = pin.Model(self.model)
        base = model.inertias[1]
        scale = (1.0 + float(fraction)) / (1.0 + self.payload_fraction)
        model.inertias[1] = pin.Inertia(base.mass * scale, base.lever, base.inertia * scale)
        return dataclasses.replace(self, model=model, payload_fraction=float(fraction))

    def _index(self, joint: str | int) -> int:
        if isinstance(joint, str):
            if joint in self.joint_names:
                return self.joint_names.index(joint)
        elif isinstance(joint, int | np.integer) and not isinstance(joint, bool):
            if 0 <= joint < len(self.joint_names):
                return int(joint)
        raise ToolkitInputError(
            f"unknown joint {joint!r} for robot '{self.name}'; known joints: "
            f"{', '.join(self.joint_names)} (or an index 0..{len(self.joint_names) - 1})"
        )

    def _joint_id(self, joint: str | int) -> int:
        return int(self.model.getJointId(self.joint_names[self._index(joint)]))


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


@functools.cache
def _build_robot(name: str) -> Robot:
    spec = _load_spec()[1][name]

    def fail(why: str) -> ToolkitInputError:
        return ToolkitInputError(f"robots.toml: robot '{name}' does not match its model: {why}")

    urdf_path, srdf_path, package_root = _example_robot_data_paths(spec.example_robot_data)
    model = pin.buildModelFromUrdf(str(urdf_path), pin.JointModelFreeFlyer())
    joint_names = tuple(j for leg in spec.legs for j in spec.leg_joints[leg])
    for joint in joint_names:
        if not model.existJointName(joint) or model.joints[model.getJointId(joint)].nv != 1:
            raise fail(f"no one-dof joint '{joint}' in the URDF")
    if len(joint_names) != model.nv - 6:
        raise fail(f"{len(joint_names)} joints listed, the model actuates {model.nv - 6}")
    for frame in spec.foot_frames:
        if not model.existFrame(frame):
            raise fail(f"no foot frame '{frame}'")
    pin.loadReferenceConfigurations(model, str(srdf_path), False)
    if spec.reference_configuration not in model.referenceConfigurations:
        raise fail(f"no SRDF configuration '{spec.reference_configuration}'")
    q_standing = np.array(model.referenceConfigurations[spec.reference_configuration])
    q_standing.setflags(write=False)
    n = len(spec.group_names)
    groups = {g: tuple(range(k, len(joint_names), n)) for k, g in enumerate(spec.group_names)}
    return Robot(
        name=name,
        model=model,
        urdf_path=urdf_path,
        package_root=package_root,
        joint_names=joint_names,
        legs=spec.legs,
        foot_frames=spec.foot_frames,
        groups=types.MappingProxyType(groups),
        actuators=spec.actuators,
        q_standing=q_standing,
        control_period=spec.control_period,
        roles=types.MappingProxyType(dict(zip(spec.group_names, spec.group_roles, strict=True))),
    )


def _example_robot_data_paths(erd_name: str) -> tuple[Path, Path, Path]:
    """(URDF, SRDF, package root) of an example-robot-data robot, without loading meshes.

    ``example_robot_data.load`` also builds the collision model from the meshes (seconds for
    Go1); the kinematic/inertial model is the same as ``pin.buildModelFromUrdf`` with a
    free-flyer root, so only the loader's file locations are used here.
    """
    from example_robot_data.robots_loader import ROBOTS, getModelPath

    if erd_name not in ROBOTS:
        raise ToolkitInputError(f"robots.toml: example-robot-data has no robot '{erd_name}'")
    cls = ROBOTS[erd_name]
    if not (cls.urdf_filename and cls.srdf_filename and cls.free_flyer):
        raise ToolkitInputError(f"robots.toml: '{erd_name}' is not a floating-base URDF robot")
    urdf_sub = Path(cls.path, cls.urdf_subpath, cls.urdf_filename)
    models = Path(getModelPath(str(urdf_sub)))  # .../share/example-robot-data/robots
    return (
        (models / urdf_sub).resolve(),
        (models / cls.path / cls.srdf_subpath / cls.srdf_filename).resolve(),
        (models / ".." / "..").resolve(),  # package://example-robot-data/... resolves here
    )
