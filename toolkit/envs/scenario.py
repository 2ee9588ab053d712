"""Scenarios: the condition an episode runs in (payload, speed, pushes, terrain, friction, kt,
start pose).

A :class:`Scenario` is one condition; a :class:`ScenarioRandomisation` holds the ranges an
episode's scenario is drawn from, with a :class:`numpy.random.Generator` seeded by the episode's
reset seed (:meth:`ScenarioRandomisation.sample`), so the same seed gives every controller the
same scenario (paired comparisons). The gain-tuning env resolves one scenario per episode
(drawn, or fixed by its config) and records it in ``info["scenario"]`` at reset.

What each field changes in the simulation (:class:`ScenarioPhysics`, the env's hook):

- ``payload_fraction``: the PyBullet base link's mass and rotational inertia become
  ``(1 + f)`` times nominal, as :meth:`toolkit.robots.Robot.with_payload` does for the
  linearised plants; at most :data:`MAX_PAYLOAD` (the largest payload of the certified plant
  family, :class:`toolkit.plants.LinearizationConfig`);
- ``speed_mps``: the trot reference's commanded forward speed;
- ``push_force_n`` (0: off), ``push_start_s``: horizontal pushes on the base in the push model
  of :class:`~toolkit.envs.config_sections.DisturbanceConfig` (from ``push_start_s`` every
  interval, each for the duration, each in a direction drawn from the reset seed);
- ``terrain_level``: the roughness level;
- ``foot_friction``: the lateral friction of the four foot links (PyBullet multiplies it by the
  ground's 1.0);
- ``kt_scale``: the motors' torque constant over nominal. The drive commands the current of the
  PID's torque at the nominal constant, so the joint receives ``kt_scale`` times it, and the
  current limit then gives ``kt_scale`` times the nominal torque limit (the back-EMF of the
  torque-speed envelope and the energy model keep the nominal constant);
- ``start_joint_noise_rad`` (0: off): each joint's start angle is offset by a uniform draw in
  ``[-a, a]`` from the episode's seed before the robot is put down and settles (the PID holds
  the gait's start pose), as a robot put down by hand never stands exactly alike twice: the
  feet land and grip in slightly different places. Without it an episode on flat ground
  without pushes depends on nothing the seed draws, so every seed gives the same episode.

Examples
--------
>>> r = ScenarioRandomisation()
>>> a = r.sample(np.random.default_rng(10000))
>>> a == r.sample(np.random.default_rng(10000)), 0.15 <= a.speed_mps <= 0.35
(True, True)
>>> Scenario(payload_fraction=0.8)  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
toolkit.errors.ToolkitInputError: payload_fraction must lie in [0, 0.5] (the certified ...), got 0.8
"""

from __future__ import annotations

__all__ = [
    "MAX_PAYLOAD",
    "MAX_START_NOISE",
    "SCENARIO_KEYS",
    "Pushes",
    "Scenario",
    "ScenarioPhysics",
    "ScenarioRandomisation",
    "scenario_from_mapping",
    "simulation_setup",
    "start_offsets",
]

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from toolkit.errors import ToolkitInputError

if TYPE_CHECKING:
    from collections.abc import Callable, Mapping

    from toolkit.sim.runner import TrotSimulation
    from toolkit.sim.world import SimWorld

#: Largest payload fraction of the certified plant family
#: (``max(toolkit.plants.LinearizationConfig().payload_fractions)``; a test keeps them equal).
MAX_PAYLOAD = 0.5

#: Largest start-pose perturbation, rad (about 17 degrees: beyond placement error).
MAX_START_NOISE = 0.3

#: The nominal ground friction (:data:`toolkit.sim.world.FRICTION`; a test keeps them equal).
_NOMINAL_FRICTION = 1.0

#: ``field -> (lowest, highest)`` of a scenario's values (checked by :class:`Scenario`).
_LIMITS: dict[str, tuple[float, float]] = {
    "payload_fraction": (0.0, MAX_PAYLOAD),
    "speed_mps": (0.0, 2.0),
    "push_force_n": (0.0, 1000.0),
    "push_start_s": (0.0, 3600.0),
    "terrain_level": (0, 100),  # the env checks its own maximum
    "foot_friction": (0.05, 2.0),
    "kt_scale": (0.5, 1.5),
    "start_joint_noise_rad": (0.0, MAX_START_NOISE),
}
_NOTES = {"payload_fraction": " (the certified plant family)"}


def _check_number(name: str, value: Any, low: float, high: float, *, integer: bool) -> None:
    ok = isinstance(value, int | np.integer) if integer else isinstance(value, int | float)
    ok = ok and not isinstance(value, bool)
    if not (ok and math.isfinite(value) and low <= value <= high):
        kind = f"an integer in {low}..{high}" if integer else f"in [{low:g}, {high:g}]"
        verb = "be" if integer else "lie"
        raise ToolkitInputError(f"{name} must {verb} {kind}{_NOTES.get(name, '')}, got {value!r}")


@dataclass(frozen=True)
class Scenario:
    """One episode's condition (the defaults are the nominal condition of the shipped env).

    Attributes
    ----------
    payload_fraction : float
        Added base mass (and inertia) over the nominal base, in ``[0, 0.5]``.
    speed_mps : float
        Commanded forward speed of the trot, m/s.
    push_force_n : float
        Force of the pushes on the base, N (0: no pushes).
    push_start_s : float
        Gait time of the first push, s.
    terrain_level : int
        Terrain roughness level, 0 (flat) to 4.
    foot_friction : float
        Lateral friction coefficient of the feet.
    kt_scale : float
        Motor torque constant over nominal.
    start_joint_noise_rad : float
        Half-width of the uniform offsets on the joints' start angles, rad, drawn from the
        episode's seed (0: the gait's start pose exactly, as before this field existed).

    Raises
    ------
    ToolkitInputError
        For a value outside its range (naming it).
    """

    payload_fraction: float = 0.0
    speed_mps: float = 0.25
    push_force_n: float = 0.0
    push_start_s: float = 1.0
    terrain_level: int = 0
    foot_friction: float = _NOMINAL_FRICTION
    kt_scale: float = 1.0
    start_joint_noise_rad: float = 0.0

    def __post_init__(self) -> None:
        for name, (low, high) in _LIMITS.items():
            _check_number(name, getattr(self, name), low, high, integer=name == "terrain_level")
            value = getattr(self, name)
            object.__setattr__(self, name, int(value) if name == "terrain_level" else float(value))

    @classmethod
    def from_config(cls, config: Any, terrain_level: int | None = None) -> Scenario:
        """The fixed scenario of an :class:`~toolkit.envs.config.EnvConfig` (its gait speed,
        pushes, terrain level and ``[scenario]`` payload, friction, kt scale and start noise).

        >>> from toolkit.envs.config import EnvConfig
        >>> Scenario.from_config(EnvConfig(payload_fraction=0.25), 2).payload_fraction
        0.25
        """
        return cls(
            payload_fraction=config.payload_fraction,
            speed_mps=config.trot_speed,
            push_force_n=config.push_force_n,
            push_start_s=config.push_start_s,
            terrain_level=config.terrain_level if terrain_level is None else terrain_level,
            foot_friction=config.foot_friction,
            kt_scale=config.kt_scale,
            start_joint_noise_rad=config.start_joint_noise_rad,
        )

    def env_overrides(self) -> dict[str, Any]:
        """The :class:`~toolkit.envs.config.EnvConfig` flat fields that set this scenario.

        >>> Scenario(speed_mps=0.35).env_overrides()["trot_speed"]
        0.35
        """
        return {
            "payload_fraction": self.payload_fraction,
            "trot_speed": self.speed_mps,
            "push_force_n": self.push_force_n,
            "push_start_s": self.push_start_s,
            "terrain_level": self.terrain_level,
            "foot_friction": self.foot_friction,
            "kt_scale": self.kt_scale,
            "start_joint_noise_rad": self.start_joint_noise_rad,
            "randomise_scenario": False,
        }

    def to_dict(self) -> dict[str, Any]:
        """The fields as a plain dict (as recorded in ``info`` and the results).

        >>> Scenario().to_dict()["kt_scale"]
        1.0
        """
        return dataclasses.asdict(self)

    def replace(self, **changes: Any) -> Scenario:
        """A copy with some fields changed (checked)."""
        return dataclasses.replace(self, **changes)


#: The fields of a :class:`Scenario`, in order (the keys of a suite file's scenario).
SCENARIO_KEYS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(Scenario))


def scenario_from_mapping(
    data: Mapping[str, Any], *, base: Scenario | None = None, source: str = "scenario"
) -> Scenario:
    """A :class:`Scenario` from a mapping of some of its fields (the rest from ``base``).

    Raises
    ------
    ToolkitInputError
        Naming an unknown key or a bad value, prefixed with ``source``.

    Examples
    --------
    >>> scenario_from_mapping({"speed_mps": 0.35}).speed_mps
    0.35
    >>> scenario_from_mapping({"speed": 0.35}, source="suite.toml: scenario 'fast'")
    Traceback (most recent call last):
    ...
    toolkit.errors.ToolkitInputError: suite.toml: scenario 'fast': unknown key 'speed'
    """
    unknown = [k for k in data if k not in SCENARIO_KEYS]
    if unknown:
        raise ToolkitInputError(f"{source}: unknown key '{unknown[0]}'")
    try:
        return dataclasses.replace(base or Scenario(), **dict(data))
    except ToolkitInputError as exc:
        raise ToolkitInputError(f"{source}: {exc}") from None


def simulation_setup(
    scenario: Scenario,
    *,
    seed: int = 0,
    push_interval_s: float = 2.0,
    push_duration_s: float = 0.1,
) -> Callable[[TrotSimulation], None]:
    """A ``prepare(sim)`` for :func:`toolkit.sim.simulate` that sets ``scenario`` up.

    Payload, foot friction and torque limit through :class:`ScenarioPhysics`; pushes (their
    directions drawn from ``seed``) and the torque constant through the simulation's torque
    hook (wrapping any hook it has); the start-pose offsets (:func:`start_offsets`, from a
    stream of ``seed`` of their own) through ``sim.start_joint_offsets``. The speed is the
    trot's and the terrain the simulation's own: pass them to :func:`~toolkit.sim.simulate`
    (``trot``, ``terrain``).

    Examples
    --------
    >>> from toolkit.pid import PIDGains
    >>> from toolkit.robots import load_robot
    >>> from toolkit.sim import simulate
    >>> res = simulate(load_robot("solo12"), PIDGains(3.0, 0.0, 0.3), "flat", seconds=0.1,
    ...                skip_s=0.0, prepare=simulation_setup(Scenario(payload_fraction=0.5)))
    >>> res.fell
    False
    """
    seed = int(seed)

    def prepare(sim: TrotSimulation) -> None:
        ScenarioPhysics(sim.world, sim.robot.foot_frames).apply(scenario)
        if scenario.start_joint_noise_rad > 0:
            rng = np.random.default_rng([seed, _START_STREAM])
            sim.start_joint_offsets = start_offsets(scenario, rng, len(sim.robot.joint_names))
        kt = scenario.kt_scale
        if scenario.push_force_n <= 0 and kt == 1.0:
            return
        pushes = Pushes(
            scenario.push_force_n, scenario.push_start_s, push_interval_s, push_duration_s,
            np.random.default_rng(seed),
        )  # fmt: skip
        inner = sim.torque_hook

        def hook(t: float, tau: np.ndarray) -> np.ndarray:
            pushes(sim.world, t)
            if inner is not None:
                tau = np.asarray(inner(t, tau), dtype=float)
            return tau * kt if kt != 1.0 else tau

        sim.torque_hook = hook

    return prepare


def start_offsets(scenario: Scenario, rng: np.random.Generator, n: int) -> np.ndarray | None:
    """The joints' start-angle offsets of ``scenario``: ``n`` uniform draws in ``[-a, a]``
    (``a = start_joint_noise_rad``), or ``None`` (and no draw) when it is 0.

    Examples
    --------
    >>> start_offsets(Scenario(), np.random.default_rng(0), 12) is None
    True
    >>> d = start_offsets(Scenario(start_joint_noise_rad=0.05), np.random.default_rng(0), 12)
    >>> d.shape, bool(np.abs(d).max() <= 0.05)
    ((12,), True)
    """
    a = scenario.start_joint_noise_rad
    return rng.uniform(-a, a, int(n)) if a > 0 else None


#: Second entropy word of :func:`simulation_setup`'s start-offset stream (apart from pushes').
_START_STREAM = 1


def _check_range(name: str, value: Any, low: float, high: float, *, integer: bool = False) -> tuple:
    if not isinstance(value, tuple | list) or len(value) != 2:
        raise ToolkitInputError(f"{name} must be a pair [low, high], got {value!r}")
    for v in value:
        _check_number(name, v, low, high, integer=integer)
    if value[0] > value[1]:
        raise ToolkitInputError(f"{name} must have low <= high, got {list(value)!r}")
    cast = int if integer else float
    return (cast(value[0]), cast(value[1]))


@dataclass(frozen=True)
class ScenarioRandomisation:
    """The ranges an episode's :class:`Scenario` is drawn from (uniform, bounds included).

    Attributes
    ----------
    payload : (float, float)
        Payload fraction of the base mass (within ``[0, 0.5]``, the certified family).
    speed : (float, float)
        Commanded forward speed, m/s.
    push_probability : float
        Chance that an episode has pushes.
    push_force : (float, float)
        Push force when it has them, N.
    push_start : (float, float)
        Gait time of the first push, s (then every ``push_interval_s`` of the disturbance).
    terrain : (int, int)
        Terrain levels (the env caps the draw at its curriculum level).
    friction : (float, float)
        Foot lateral friction.
    kt_scale : (float, float)
        Motor torque constant over nominal.
    """

    payload: tuple[float, float] = (0.0, MAX_PAYLOAD)
    speed: tuple[float, float] = (0.15, 0.35)
    push_probability: float = 0.5
    push_force: tuple[float, float] = (5.0, 15.0)
    push_start: tuple[float, float] = (0.5, 2.0)
    terrain: tuple[int, int] = (0, 4)
    friction: tuple[float, float] = (0.6, 1.0)
    kt_scale: tuple[float, float] = (0.9, 1.1)

    def __post_init__(self) -> None:
        pairs = {
            "payload": ("payload_fraction", False),
            "speed": ("speed_mps", False),
            "push_force": ("push_force_n", False),
            "push_start": ("push_start_s", False),
            "terrain": ("terrain_level", True),
            "friction": ("foot_friction", False),
            "kt_scale": ("kt_scale", False),
        }
        for name, (field, integer) in pairs.items():
            low, high = _LIMITS[field]
            value = _check_range(f"{name}_range", getattr(self, name), low, high, integer=integer)
            object.__setattr__(self, name, value)
        _check_number("push_probability", self.push_probability, 0.0, 1.0, integer=False)

    def sample(self, rng: np.random.Generator, *, max_terrain: int | None = None) -> Scenario:
        """One scenario drawn with ``rng``; the terrain at most ``max_terrain`` (when given).

        Every draw is made whatever the earlier ones gave (the pushes' force and start even
        without pushes), so each field's stream does not depend on the others.

        >>> s = ScenarioRandomisation(terrain=(2, 4)).sample(np.random.default_rng(1),
        ...                                                  max_terrain=1)
        >>> s.terrain_level
        1
        """
        payload = float(rng.uniform(*self.payload))
        speed = float(rng.uniform(*self.speed))
        pushed = bool(rng.random() < self.push_probability)
        force = float(rng.uniform(*self.push_force))
        start = float(rng.uniform(*self.push_start))
        top = self.terrain[1] if max_terrain is None else min(self.terrain[1], int(max_terrain))
        low = min(self.terrain[0], top)
        level = int(rng.integers(low, top + 1))
        friction = float(rng.uniform(*self.friction))
        kt = float(rng.uniform(*self.kt_scale))
        return Scenario(
            payload_fraction=payload, speed_mps=speed, push_force_n=force if pushed else 0.0,
            push_start_s=start, terrain_level=level, foot_friction=friction, kt_scale=kt,
        )  # fmt: skip


class Pushes:
    """Horizontal pushes on the base: from ``start_s`` every ``interval_s``, each for
    ``duration_s``, each in a direction drawn from ``rng`` when it first starts.

    Parameters
    ----------
    force_n, start_s, interval_s, duration_s : float
    rng : numpy.random.Generator
    """

    def __init__(
        self,
        force_n: float,
        start_s: float,
        interval_s: float,
        duration_s: float,
        rng: np.random.Generator,
    ) -> None:
        self.force_n, self.start_s = float(force_n), float(start_s)
        self.interval_s, self.duration_s = float(interval_s), float(duration_s)
        self._rng = rng
        self.directions: list[np.ndarray] = []

    def __call__(self, world: SimWorld, t: float) -> None:
        """Apply the push due at gait time ``t`` (if any) for the next physics step."""
        if self.force_n <= 0 or t < self.start_s:
            return
        since = t - self.start_s
        index = int(since // self.interval_s)
        if since - index * self.interval_s >= self.duration_s:
            return
        while len(self.directions) <= index:
            angle = float(self._rng.uniform(0.0, 2.0 * math.pi))
            self.directions.append(np.array([math.cos(angle), math.sin(angle), 0.0]))
        from toolkit._pybullet import p

        pos, _ = world.client.getBasePositionAndOrientation(world.body)
        force = (self.force_n * self.directions[index]).tolist()
        world.client.applyExternalForce(world.body, -1, force, pos, p.WORLD_FRAME)


class ScenarioPhysics:
    """Sets a world's base mass and inertia, foot friction and torque limit for a scenario.

    Only what differs from the world's present values is changed, so the nominal scenario on a
    fresh world makes no PyBullet call (its floats stay exactly today's).

    Parameters
    ----------
    world : SimWorld
        A freshly built world (its base and limits are read as the nominal ones).
    foot_links : sequence of str
        PyBullet link names of the feet (the robot's ``foot_frames``).
    """

    def __init__(self, world: SimWorld, foot_links: tuple[str, ...]) -> None:
        c = world.client
        self.world = world
        dyn = c.getDynamicsInfo(world.body, -1)
        self.base_mass, self.base_inertia = float(dyn[0]), tuple(float(x) for x in dyn[2])
        names = {c.getJointInfo(world.body, j)[12].decode(): j for j in range(c.getNumJoints(
            world.body))}  # fmt: skip
        missing = [n for n in foot_links if n not in names]
        if missing:
            raise ToolkitInputError(f"the robot's URDF has no foot link(s) {missing}")
        self.foot_ids = tuple(names[n] for n in foot_links)
        self.torque_limit = np.array(world.torque_limit, dtype=float)
        self.payload, self.friction, self.kt_scale = 0.0, _NOMINAL_FRICTION, 1.0

    def apply(self, scenario: Scenario) -> None:
        """Make the world's payload, foot friction and torque limit those of ``scenario``."""
        c, body = self.world.client, self.world.body
        if scenario.payload_fraction != self.payload:
            scale = 1.0 + scenario.payload_fraction
            c.changeDynamics(
                body, -1, mass=self.base_mass * scale,
                localInertiaDiagonal=[i * scale for i in self.base_inertia],
            )  # fmt: skip
            self.payload = scenario.payload_fraction
        if scenario.foot_friction != self.friction:
            for link in self.foot_ids:
                c.changeDynamics(body, link, lateralFriction=scenario.foot_friction)
            self.friction = scenario.foot_friction
        if scenario.kt_scale != self.kt_scale:
            # The current limit at the actual torque constant.
            self.world.torque_limit = self.torque_limit * scenario.kt_scale
            self.kt_scale = scenario.kt_scale
