"""The sections of :class:`~toolkit.envs.config.EnvConfig`: one frozen dataclass per TOML table.

A section's fields are the keys its table of ``configs/env_solo12.toml`` may hold, with the
same names; each section checks its own values (a bad one raises
:class:`~toolkit.errors.ToolkitInputError` naming it). Field names are unique across the
sections: they are also the flat names of :class:`~toolkit.envs.config.EnvConfig`.

Examples
--------
>>> RewardConfig(w_power=0.3).w_power
0.3
>>> GaitConfig(trot_period=0.0)
Traceback (most recent call last):
...
toolkit.errors.ToolkitInputError: trot_period must be finite and > 0, got 0.0
"""

from __future__ import annotations

__all__ = [
    "ACTION_MODES",
    "ENERGY_TERMS",
    "GROUPINGS",
    "POWER_SOURCES",
    "ActionConfig",
    "DisturbanceConfig",
    "GaitConfig",
    "MonitorConfig",
    "ObservationConfig",
    "RenderConfig",
    "RewardConfig",
    "ScenarioConfig",
    "TerminationConfig",
    "TerrainLevelConfig",
    "check_choice",
    "check_numbers",
]

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from toolkit.envs.scenario import ScenarioRandomisation
from toolkit.errors import ToolkitInputError

if TYPE_CHECKING:
    from toolkit.gait import TrotConfig
    from toolkit.sim.terrain import TerrainConfig

GROUPINGS = ("joint_type", "leg_joint", "stance_swing")
ACTION_MODES = ("delta", "absolute")
ENERGY_TERMS = ("cumulative", "increment")
POWER_SOURCES = ("mechanical", "battery")


def check_choice(name: str, value: Any, choices: tuple[Any, ...]) -> None:
    """Refuse ``value`` unless it is one of ``choices`` (strings, or ``None``).

    Examples
    --------
    >>> check_choice("action_mode", "delta", ACTION_MODES)
    >>> check_choice("action_mode", "big", ACTION_MODES)
    Traceback (most recent call last):
    ...
    toolkit.errors.ToolkitInputError: action_mode must be one of delta, absolute, got 'big'
    """
    if value not in choices or (value is not None and not isinstance(value, str)):
        shown = ", ".join("None" if c is None else c for c in choices)
        raise ToolkitInputError(f"{name} must be one of {shown}, got {value!r}")


def check_numbers(
    obj: Any, *, positive: tuple[str, ...] = (), non_negative: tuple[str, ...] = ()
) -> None:
    """Refuse a field of ``obj`` that is not a finite number ``> 0`` (``positive``) or
    ``>= 0`` (``non_negative``); booleans are not numbers.

    Examples
    --------
    >>> check_numbers(RewardConfig(), non_negative=("w_power",))
    >>> RewardConfig(w_power=-1.0)
    Traceback (most recent call last):
    ...
    toolkit.errors.ToolkitInputError: w_power must be >= 0, got -1.0
    """
    for name in positive + non_negative:
        value = getattr(obj, name)
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        if not (ok and math.isfinite(value) and (value > 0 or name in non_negative)):
            bound = "> 0" if name in positive else ">= 0"
            raise ToolkitInputError(f"{name} must be finite and {bound}, got {value!r}")
        if value < 0:
            raise ToolkitInputError(f"{name} must be >= 0, got {value!r}")


def _check_bools(obj: Any, *names: str) -> None:
    for name in names:
        if not isinstance(getattr(obj, name), bool):
            raise ToolkitInputError(f"{name} must be true or false, got {getattr(obj, name)!r}")


def _check_ints(obj: Any, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ToolkitInputError(f"{name} must be an integer, got {value!r}")


@dataclass(frozen=True)
class TerrainLevelConfig:
    """``[terrain]``: the roughness level of the curriculum.

    Parameters
    ----------
    terrain_level, max_terrain_level : int
        Roughness level (0 flat) and its maximum.
    """

    terrain_level: int = 0
    max_terrain_level: int = 4

    def __post_init__(self) -> None:
        _check_ints(self, "terrain_level", "max_terrain_level")
        if self.max_terrain_level < 1:
            raise ToolkitInputError(f"max_terrain_level must be >= 1, got {self.max_terrain_level}")
        if not 0 <= self.terrain_level <= self.max_terrain_level:
            raise ToolkitInputError(
                f"terrain_level must be in 0..{self.max_terrain_level}, got {self.terrain_level}"
            )

    def terrain(self, level: int | None = None) -> TerrainConfig:
        """The simulator's terrain at ``level`` (default: ``terrain_level``).

        Examples
        --------
        >>> TerrainLevelConfig(terrain_level=4).terrain().amplitude
        0.02
        """
        from toolkit.sim.terrain import TerrainConfig

        return TerrainConfig(
            level=self.terrain_level if level is None else level, max_level=self.max_terrain_level
        )


@dataclass(frozen=True)
class ActionConfig:
    """``[action]``: what an action is and where the gains start.

    Parameters
    ----------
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
    """

    grouping: str = "joint_type"
    action_mode: str = "delta"
    max_delta_fraction: float = 0.05
    initial_gains: str | tuple[float, float, float] | tuple[tuple[float, float, float], ...] = (
        "nominal"
    )
    project_gains: bool = True

    def __post_init__(self) -> None:
        check_choice("grouping", self.grouping, GROUPINGS)
        check_choice("action_mode", self.action_mode, ACTION_MODES)
        _check_bools(self, "project_gains")
        check_numbers(self, positive=("max_delta_fraction",))
        if self.max_delta_fraction > 1:
            raise ToolkitInputError(
                f"max_delta_fraction must be in (0, 1], got {self.max_delta_fraction}"
            )
        object.__setattr__(self, "initial_gains", _check_initial_gains(self.initial_gains))


@dataclass(frozen=True)
class GaitConfig:
    """``[gait]``: the trot reference (defaults: the energy prototype's gait).

    Parameters
    ----------
    trot_speed, trot_period, step_height : float
        Forward speed (m/s), gait period (s) and swing-foot lift (m).
    """

    trot_speed: float = 0.25
    trot_period: float = 0.45
    step_height: float = 0.045

    def __post_init__(self) -> None:
        check_numbers(self, positive=("trot_period",), non_negative=("trot_speed", "step_height"))

    def trot(self) -> TrotConfig:
        """The :class:`~toolkit.gait.TrotConfig` of this reference.

        Examples
        --------
        >>> GaitConfig(trot_speed=0.5).trot().speed
        0.5
        """
        from toolkit.gait import TrotConfig

        return TrotConfig(
            period=self.trot_period, speed=self.trot_speed, step_height=self.step_height
        )


@dataclass(frozen=True)
class ObservationConfig:
    """``[observation]``: what is added to the paper's ``[q, qdot, tau, P]``.

    Parameters
    ----------
    obs_gait_phase, obs_base, obs_gains : bool
        Add sin/cos of the gait phase; base roll, pitch and their rates; the current gains
        (normalised to [-1, 1] over the box).
    obs_clip : float
        Bound of every normalised observation entry.
    obs_command : bool
        Add the commanded forward speed over 0.25 m/s (last entry), so that a policy trained
        on randomised speeds can tell them apart. Off by default: the shipped policies'
        observation has no such entry.
    """

    obs_gait_phase: bool = True
    obs_base: bool = True
    obs_gains: bool = True
    obs_clip: float = 10.0
    obs_command: bool = False

    def __post_init__(self) -> None:
        _check_bools(self, "obs_gait_phase", "obs_base", "obs_gains", "obs_command")
        check_numbers(self, positive=("obs_clip",))


@dataclass(frozen=True)
class RewardConfig:
    """``[reward]``: ``R = -w1 P - w2 E + w3 S - w4 |dKp| - w5 |dKd| - w6 e_rms``.

    Parameters
    ----------
    w_power, w_energy, w_stability, w_delta_kp, w_delta_kd, w_tracking : float
        The weights ``w1`` to ``w6``.
    energy_term : {"cumulative", "increment"}
        ``E`` is the episode's cumulative energy (the paper) or this decision's.
    power_source : {"mechanical", "battery"}
        What ``P`` and ``E`` charge: mechanical power ``sum |tau qdot|`` (the paper) or the
        battery (electrical) power of the actuator model, copper and driver losses included
        (:mod:`toolkit.envs.metrics`). Battery power is about ten times the mechanical one
        on Solo12, so scale ``w_power`` and ``w_energy`` down with it.
    fall_penalty : float
        Subtracted once on a fall or blow-up.
    stability_window_s, stability_rp_scale, stability_com_scale : float
        ``S = exp(-var_rp / rp_scale - (com_dev / com_scale)^2)`` over the last window: the
        roll-pitch variance (rad^2) and the base height deviation from its reference (m).
    """

    w_power: float = 0.1
    w_energy: float = 0.001
    w_stability: float = 1.0
    w_delta_kp: float = 0.5
    w_delta_kd: float = 0.5
    w_tracking: float = 0.0
    energy_term: str = "cumulative"
    power_source: str = "mechanical"
    fall_penalty: float = 10.0
    stability_window_s: float = 0.5
    stability_rp_scale: float = 0.01
    stability_com_scale: float = 0.05

    def __post_init__(self) -> None:
        check_choice("energy_term", self.energy_term, ENERGY_TERMS)
        check_choice("power_source", self.power_source, POWER_SOURCES)
        check_numbers(
            self,
            positive=("stability_window_s", "stability_rp_scale", "stability_com_scale"),
            non_negative=(
                "w_power", "w_energy", "w_stability", "w_delta_kp", "w_delta_kd", "w_tracking",
                "fall_penalty",
            ),
        )  # fmt: skip


@dataclass(frozen=True)
class TerminationConfig:
    """``[termination]``: an episode ends with a fall when the base height above the ground
    drops below ``fall_height`` (m), or roll or pitch exceeds ``fall_angle`` (rad)."""

    fall_height: float = 0.1
    fall_angle: float = 0.8

    def __post_init__(self) -> None:
        check_numbers(self, positive=("fall_height", "fall_angle"))


@dataclass(frozen=True)
class MonitorConfig:
    """``[monitor]``: the stability monitor and its fallback.

    It trips when ``|roll|`` or ``|pitch|`` exceeds ``monitor_angle``, the base height drops
    under ``monitor_height`` or the joint RMS tracking error exceeds ``monitor_tracking_rad``;
    with ``fallback`` the gains then revert to the nominal gains for ``fallback_hold_s``.

    Parameters
    ----------
    fallback : bool
    monitor_angle, monitor_height, monitor_tracking_rad, fallback_hold_s : float
    """

    fallback: bool = True
    monitor_angle: float = 0.35
    monitor_height: float = 0.13
    monitor_tracking_rad: float = 0.5
    fallback_hold_s: float = 0.5

    def __post_init__(self) -> None:
        _check_bools(self, "fallback")
        check_numbers(
            self,
            positive=("monitor_angle", "monitor_height", "monitor_tracking_rad"),
            non_negative=("fallback_hold_s",),
        )


@dataclass(frozen=True)
class DisturbanceConfig:
    """``[disturbance]``: horizontal pushes on the base (off at 0 N).

    From ``push_start_s`` of gait time, every ``push_interval_s``, each lasting
    ``push_duration_s``, in a direction drawn from the reset seed.

    Parameters
    ----------
    push_force_n, push_start_s, push_interval_s, push_duration_s : float
    """

    push_force_n: float = 0.0
    push_start_s: float = 1.0
    push_interval_s: float = 2.0
    push_duration_s: float = 0.1

    def __post_init__(self) -> None:
        check_numbers(
            self,
            positive=("push_interval_s", "push_duration_s"),
            non_negative=("push_force_n", "push_start_s"),
        )


@dataclass(frozen=True)
class ScenarioConfig:
    """``[scenario]``: payload, foot friction and motor constant, and their randomisation.

    The fixed condition (``randomise_scenario = false``, the default) is ``payload_fraction``,
    ``foot_friction`` and ``kt_scale`` with the gait's speed, the disturbance's pushes and the
    terrain level (:meth:`toolkit.envs.scenario.Scenario.from_config`); the defaults are the
    nominal robot. With ``randomise_scenario`` every reset draws the episode's scenario from
    the ranges (:meth:`randomisation`) with a generator seeded by the reset seed; the drawn
    terrain level is capped at the env's level (the curriculum's).

    ``start_joint_noise_rad`` (0, the default: off) offsets each joint's start angle by a
    uniform draw in ``[-a, a]`` from the reset seed, drawn or not (:func:`toolkit.envs.scenario.
    start_offsets`), so that episodes on flat ground without pushes differ from seed to seed.

    Parameters
    ----------
    payload_fraction, foot_friction, kt_scale : float
    randomise_scenario : bool
    payload_range, speed_range, push_force_range, push_start_range, friction_range,
    kt_scale_range : (float, float)
    push_probability : float
    terrain_range : (int, int)
    start_joint_noise_rad : float
    """

    payload_fraction: float = 0.0
    foot_friction: float = 1.0
    kt_scale: float = 1.0
    randomise_scenario: bool = False
    # The ranges' defaults are ScenarioRandomisation's (defined once, there).
    payload_range: tuple[float, float] = ScenarioRandomisation.payload
    speed_range: tuple[float, float] = ScenarioRandomisation.speed
    push_probability: float = ScenarioRandomisation.push_probability
    push_force_range: tuple[float, float] = ScenarioRandomisation.push_force
    push_start_range: tuple[float, float] = ScenarioRandomisation.push_start
    terrain_range: tuple[int, int] = ScenarioRandomisation.terrain
    friction_range: tuple[float, float] = ScenarioRandomisation.friction
    kt_scale_range: tuple[float, float] = ScenarioRandomisation.kt_scale
    # Last: a field added after the stored env_config format (written only when non-zero).
    start_joint_noise_rad: float = 0.0

    def __post_init__(self) -> None:
        from toolkit.envs.scenario import Scenario

        _check_bools(self, "randomise_scenario")
        Scenario(
            payload_fraction=self.payload_fraction, foot_friction=self.foot_friction,
            kt_scale=self.kt_scale, start_joint_noise_rad=self.start_joint_noise_rad,
        )  # fmt: skip
        r = self.randomisation()  # checks the ranges; stores them as tuples (TOML: lists)
        for name, value in (
            ("payload_range", r.payload), ("speed_range", r.speed),
            ("push_force_range", r.push_force), ("push_start_range", r.push_start),
            ("terrain_range", r.terrain), ("friction_range", r.friction),
            ("kt_scale_range", r.kt_scale),
        ):  # fmt: skip
            object.__setattr__(self, name, value)

    def randomisation(self) -> ScenarioRandomisation:
        """The :class:`~toolkit.envs.scenario.ScenarioRandomisation` of the ranges.

        Examples
        --------
        >>> ScenarioConfig(speed_range=[0.2, 0.3]).randomisation().speed
        (0.2, 0.3)
        """
        ranges = {
            "payload_range": "payload", "speed_range": "speed", "push_force_range": "push_force",
            "push_start_range": "push_start", "terrain_range": "terrain",
            "friction_range": "friction", "kt_scale_range": "kt_scale",
        }  # fmt: skip
        return ScenarioRandomisation(
            push_probability=self.push_probability,
            **{short: getattr(self, name) for name, short in ranges.items()},
        )


@dataclass(frozen=True)
class RenderConfig:
    """``[render]``: the size of ``rgb_array`` frames, 16 to 4096 pixels a side."""

    render_width: int = 320
    render_height: int = 240

    def __post_init__(self) -> None:
        _check_ints(self, "render_width", "render_height")
        if not (16 <= self.render_width <= 4096 and 16 <= self.render_height <= 4096):
            raise ToolkitInputError(
                f"render size must lie in 16..4096, got {self.render_width}x{self.render_height}"
            )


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
