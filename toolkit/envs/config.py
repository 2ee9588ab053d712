"""Configuration of the gain-tuning env: a frozen :class:`EnvConfig`, loadable from TOML.

Every knob of :class:`~toolkit.envs.gain_tuning.Solo12GainTuningEnv` is a flat field of
:class:`EnvConfig`, so ``dataclasses.replace(config, w_power=0.2)`` works. In TOML
(``configs/env_solo12.toml``) the fields are grouped in tables for reading; a key that is not
a field of its table is refused, naming the key.

Examples
--------
>>> cfg = EnvConfig(terrain_level=2)
>>> cfg.physics_steps_per_decision, cfg.grouping
(20, 'joint_type')
>>> EnvConfig(grouping="per_foot")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
toolkit.errors.ToolkitInputError: grouping must be one of joint_type, ..., got 'per_foot'
"""

from __future__ import annotations

__all__ = [
    "ACTION_MODES",
    "DEFAULT_GAIN_SET",
    "ENERGY_TERMS",
    "GROUPINGS",
    "TOML_SECTIONS",
    "EnvConfig",
    "load_env_config",
]

import dataclasses
import math
import os
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from toolkit.errors import ToolkitInputError

#: Registered Gymnasium id of the gain-tuning env (registered by importing :mod:`toolkit.envs`).
ENV_ID = "toolkit/Solo12GainTuning-v0"

#: Gain-set file used when it exists (relative paths: the working directory, then the repo).
DEFAULT_GAIN_SET = "data/gainsets/solo12.json"
GROUPINGS = ("joint_type", "leg_joint", "stance_swing")
ACTION_MODES = ("delta", "absolute")
ENERGY_TERMS = ("cumulative", "increment")
_FEEDFORWARDS = (None, "static", "id")


@dataclass(frozen=True)
class EnvConfig:
    """Everything that defines one gain-tuning env (all fields have defaults).

    Parameters
    ----------
    robot : str
        Robot name for :func:`toolkit.robots.load_robot`.
    gain_set : str or None
        Path of a gain-set JSON. The default is used only when the file exists; otherwise
        (and with ``None``) a provisional box around the hand-tuned gains stands in.
    feedforward : {None, "static", "id"}
        Model feedforward added to the PID (``None``: the paper's setting, the PID carries the
        load; ``"static"``: the practitioner's setting).
    terrain_level, max_terrain_level : int
        Roughness level of the curriculum (0 flat) and its maximum.
    decision_hz : float
        Agent decision rate; the physics runs at the robot's control rate (1 kHz), which must
        be a whole multiple of it.
    grouping : {"joint_type", "leg_joint", "stance_swing"}
        How joints share gains: per joint type (3 groups), per leg and joint (12), or per
        joint type in stance and in swing (6).
    action_mode : {"delta", "absolute"}
        Actions are bounded gain changes, or absolute gains mapped onto the box.
    max_delta_fraction : float
        Largest change per decision in delta mode, as a fraction of the box width.
    initial_gains : "nominal", "hand", (kp, ki, kd) or one (kp, ki, kd) per action group
        Gains at reset: one triple for every action group, or a nested sequence of shape
        ``(n_groups, 3)`` in the grouping's label order (lists from TOML or JSON are stored as
        tuples; the shape is checked against the grouping when the env is built).
    project_gains : bool
        Project gains into the gain set (``False`` only to evaluate out-of-set fixed gains;
        ``info["in_gain_set"]`` then says truthfully whether they are inside).
    trot_speed, trot_period, step_height : float
        Trot reference (defaults: the energy prototype's gait).
    settle_s : float
        Standing time before the gait clock starts at each reset, s.
    obs_gait_phase, obs_base, obs_gains : bool
        Add sin/cos of the gait phase; base roll, pitch and their rates; the current gains
        (normalised to [-1, 1] over the box) to the paper's ``[q, qdot, tau, P]``.
    obs_clip : float
        Bound of every normalised observation entry.
    w_power, w_energy, w_stability, w_delta_kp, w_delta_kd, w_tracking : float
        Reward weights of ``R = -w1 P - w2 E + w3 S - w4 |dKp| - w5 |dKd| - w6 e_rms``.
    energy_term : {"cumulative", "increment"}
        ``E`` is the episode's cumulative mechanical energy (the paper) or this decision's.
    fall_penalty : float
        Subtracted once on a fall or blow-up.
    stability_window_s, stability_rp_scale, stability_com_scale : float
        ``S = exp(-var_rp / rp_scale - (com_dev / com_scale)^2)`` over the last window: the
        roll-pitch variance (rad^2) and the base height deviation from its reference (m).
    fall_height, fall_angle : float
        Termination: base height above the ground below ``fall_height`` (m), or roll or
        pitch beyond ``fall_angle`` (rad).
    fallback, monitor_angle, monitor_height, monitor_tracking_rad, fallback_hold_s : bool, float
        Stability monitor: it trips when ``|roll|`` or ``|pitch|`` exceeds ``monitor_angle``,
        the base height drops under ``monitor_height`` or the joint RMS tracking error exceeds
        ``monitor_tracking_rad``; the gains then revert to the nominal gains for
        ``fallback_hold_s``.
    push_force_n, push_start_s, push_interval_s, push_duration_s : float
        Horizontal pushes on the base (off at 0 N): from ``push_start_s`` of gait time, every
        ``push_interval_s``, each lasting ``push_duration_s``, in a direction drawn from the
        reset seed.
    render_width, render_height : int
        Size of ``rgb_array`` frames.
    """

    robot: str = "solo12"
    gain_set: str | None = DEFAULT_GAIN_SET
    feedforward: str | None = None
    terrain_level: int = 0
    max_terrain_level: int = 4
    decision_hz: float = 50.0
    grouping: str = "joint_type"
    action_mode: str = "delta"
    max_delta_fraction: float = 0.05
    initial_gains: str | tuple[float, float, float] | tuple[tuple[float, float, float], ...] = (
        "nominal"
    )
    project_gains: bool = True
    trot_speed: float = 0.25
    trot_period: float = 0.45
    step_height: float = 0.045
    settle_s: float = 0.3
    obs_gait_phase: bool = True
    obs_base: bool = True
    obs_gains: bool = True
    obs_clip: float = 10.0
    w_power: float = 0.1
    w_energy: float = 0.001
    w_stability: float = 1.0
    w_delta_kp: float = 0.5
    w_delta_kd: float = 0.5
    w_tracking: float = 0.0
    energy_term: str = "cumulative"
    fall_penalty: float = 10.0
    stability_window_s: float = 0.5
    stability_rp_scale: float = 0.01
    stability_com_scale: float = 0.05
    fall_height: float = 0.1
    fall_angle: float = 0.8
    fallback: bool = True
    monitor_angle: float = 0.35
    monitor_height: float = 0.13
    monitor_tracking_rad: float = 0.5
    fallback_hold_s: float = 0.5
    push_force_n: float = 0.0
    push_start_s: float = 1.0
    push_interval_s: float = 2.0
    push_duration_s: float = 0.1
    render_width: int = 320
    render_height: int = 240

    def __post_init__(self) -> None:
        _check_choice("grouping", self.grouping, GROUPINGS)
        _check_choice("action_mode", self.action_mode, ACTION_MODES)
        _check_choice("energy_term", self.energy_term, ENERGY_TERMS)
        _check_choice("feedforward", self.feedforward, _FEEDFORWARDS)
        if not isinstance(self.robot, str) or not self.robot:
            raise ToolkitInputError(f"robot must be a robot name, got {self.robot!r}")
        if self.gain_set is not None and not isinstance(self.gain_set, str | os.PathLike):
            raise ToolkitInputError(f"gain_set must be a path or None, got {self.gain_set!r}")
        for name in ("terrain_level", "max_terrain_level", "render_width", "render_height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise ToolkitInputError(f"{name} must be an integer, got {value!r}")
        if self.max_terrain_level < 1:
            raise ToolkitInputError(f"max_terrain_level must be >= 1, got {self.max_terrain_level}")
        if not 0 <= self.terrain_level <= self.max_terrain_level:
            raise ToolkitInputError(
                f"terrain_level must be in 0..{self.max_terrain_level}, got {self.terrain_level}"
            )
        if not (16 <= self.render_width <= 4096 and 16 <= self.render_height <= 4096):
            raise ToolkitInputError(
                f"render size must lie in 16..4096, got {self.render_width}x{self.render_height}"
            )
        for name in _BOOL_FIELDS:
            if not isinstance(getattr(self, name), bool):
                raise ToolkitInputError(
                    f"{name} must be true or false, got {getattr(self, name)!r}"
                )
        positive = (
            "decision_hz", "max_delta_fraction", "trot_period", "obs_clip", "stability_window_s",
            "stability_rp_scale", "stability_com_scale", "fall_height", "fall_angle",
            "monitor_angle", "monitor_height", "monitor_tracking_rad", "push_interval_s",
            "push_duration_s",
        )  # fmt: skip
        non_negative = (
            "trot_speed", "step_height", "settle_s", "w_power", "w_energy", "w_stability",
            "w_delta_kp", "w_delta_kd", "w_tracking", "fall_penalty", "fallback_hold_s",
            "push_force_n", "push_start_s",
        )  # fmt: skip
        for name in positive + non_negative:
            value = getattr(self, name)
            ok = isinstance(value, int | float) and not isinstance(value, bool)
            if not (ok and math.isfinite(value) and (value > 0 or name in non_negative)):
                bound = "> 0" if name in positive else ">= 0"
                raise ToolkitInputError(f"{name} must be finite and {bound}, got {value!r}")
            if value < 0:
                raise ToolkitInputError(f"{name} must be >= 0, got {value!r}")
        if self.max_delta_fraction > 1:
            raise ToolkitInputError(
                f"max_delta_fraction must be in (0, 1], got {self.max_delta_fraction}"
            )
        object.__setattr__(self, "initial_gains", _check_initial_gains(self.initial_gains))

    @property
    def physics_steps_per_decision(self) -> int:
        """Physics (= PID) steps per agent decision at the robot's 1 kHz control rate."""
        return self.physics_steps_for(0.001)

    def physics_steps_for(self, dt: float) -> int:
        """Physics steps per decision for a physics time step ``dt``.

        Raises
        ------
        ToolkitInputError
            When ``1 / (decision_hz dt)`` is not a whole number.
        """
        ratio = 1.0 / (self.decision_hz * dt)
        n = round(ratio)
        if n < 1 or abs(ratio - n) > 1e-6 * ratio:
            raise ToolkitInputError(
                f"decision_hz {self.decision_hz} must divide the control rate {1 / dt:g} Hz"
            )
        return n

    def replace(self, **changes: Any) -> EnvConfig:
        """A copy with some fields changed (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)


_BOOL_FIELDS = ("project_gains", "obs_gait_phase", "obs_base", "obs_gains", "fallback")

#: TOML table -> the EnvConfig fields it may hold ("" is the top level).
TOML_SECTIONS: dict[str, tuple[str, ...]] = {
    "": ("robot", "gain_set", "feedforward", "decision_hz", "settle_s"),
    "terrain": ("terrain_level", "max_terrain_level"),
    "gait": ("trot_speed", "trot_period", "step_height"),
    "action": (
        "grouping",
        "action_mode",
        "max_delta_fraction",
        "initial_gains",
        "project_gains",
    ),
    "observation": ("obs_gait_phase", "obs_base", "obs_gains", "obs_clip"),
    "reward": (
        "w_power",
        "w_energy",
        "w_stability",
        "w_delta_kp",
        "w_delta_kd",
        "w_tracking",
        "energy_term",
        "fall_penalty",
        "stability_window_s",
        "stability_rp_scale",
        "stability_com_scale",
    ),
    "termination": ("fall_height", "fall_angle"),
    "monitor": (
        "fallback",
        "monitor_angle",
        "monitor_height",
        "monitor_tracking_rad",
        "fallback_hold_s",
    ),
    "disturbance": ("push_force_n", "push_start_s", "push_interval_s", "push_duration_s"),
    "render": ("render_width", "render_height"),
}


def _check_choice(name: str, value: Any, choices: tuple[Any, ...]) -> None:
    if value not in choices or (value is not None and not isinstance(value, str)):
        shown = ", ".join("None" if c is None else c for c in choices)
        raise ToolkitInputError(f"{name} must be one of {shown}, got {value!r}")


_INITIAL_GAINS_FORMS = "'nominal', 'hand', (kp, ki, kd) or one (kp, ki, kd) per action group"


def _check_initial_gains(value: Any) -> str | tuple:
    """The validated ``initial_gains``: a name, a triple or a tuple of triples (floats)."""
    if isinstance(value, str):
        if value not in ("nominal", "hand"):
            raise ToolkitInputError(f"initial_gains must be {_INITIAL_GAINS_FORMS}, got {value!r}")
        return value
    if not isinstance(value, tuple | list) or not value:
        raise ToolkitInputError(f"initial_gains must be {_INITIAL_GAINS_FORMS}, got {value!r}")
    if all(isinstance(row, tuple | list) for row in value):
        bad = [i for i, row in enumerate(value) if len(row) != 3]
        if bad:
            raise ToolkitInputError(
                f"initial_gains per action group must have shape (n_groups, 3): row {bad[0]} "
                f"has {len(value[bad[0]])} entries, got {value!r}"
            )
        return tuple(_gain_triple(row, value) for row in value)
    if len(value) != 3:
        raise ToolkitInputError(f"initial_gains must be {_INITIAL_GAINS_FORMS}, got {value!r}")
    return _gain_triple(value, value)


def _gain_triple(row: Any, whole: Any) -> tuple[float, float, float]:
    for g in row:
        if isinstance(g, bool) or not isinstance(g, int | float) or not math.isfinite(g) or g < 0:
            raise ToolkitInputError(f"initial_gains must be finite and >= 0, got {whole!r}")
    return (float(row[0]), float(row[1]), float(row[2]))


def config_from_mapping(data: dict[str, Any], *, source: str = "config") -> EnvConfig:
    """Build an :class:`EnvConfig` from TOML-shaped data (tables of :data:`TOML_SECTIONS`).

    Raises
    ------
    ToolkitInputError
        Naming an unknown table or key, or a bad value.

    Examples
    --------
    >>> config_from_mapping({"reward": {"w_power": 0.2}}).w_power
    0.2
    >>> config_from_mapping({"reward": {"w_powr": 0.2}})
    Traceback (most recent call last):
    ...
    toolkit.errors.ToolkitInputError: config: unknown key 'reward.w_powr'
    """
    known = {f.name for f in fields(EnvConfig)}
    values: dict[str, Any] = {}
    for key, value in data.items():
        if isinstance(value, dict):
            if key not in TOML_SECTIONS or not key:
                raise ToolkitInputError(f"{source}: unknown table [{key}]")
            for sub, sub_value in value.items():
                if sub not in TOML_SECTIONS[key]:
                    raise ToolkitInputError(f"{source}: unknown key '{key}.{sub}'")
                values[sub] = sub_value
        elif key in TOML_SECTIONS[""]:
            values[key] = value
        else:
            hint = " (it belongs in a table)" if key in known else ""
            raise ToolkitInputError(f"{source}: unknown key '{key}'{hint}")
    if "initial_gains" in values and isinstance(values["initial_gains"], list):
        values["initial_gains"] = tuple(values["initial_gains"])
    if values.get("feedforward") in ("none", ""):
        values["feedforward"] = None
    if values.get("gain_set") in ("provisional", ""):
        values["gain_set"] = None
    return EnvConfig(**values)


def load_env_config(path: str | os.PathLike[str]) -> EnvConfig:
    """Read an :class:`EnvConfig` from a TOML file (``configs/env_solo12.toml``).

    TOML has no null: write ``feedforward = "none"`` and ``gain_set = "provisional"``.

    Raises
    ------
    ToolkitInputError
        When the file is missing or malformed, or holds an unknown key or a bad value.
    """
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ToolkitInputError(f"env config file not found: {p}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ToolkitInputError(f"env config {p} is not valid TOML: {exc}") from None
    return config_from_mapping(data, source=str(p))
