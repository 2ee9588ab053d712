"""How the gain-tuning env sets an episode up: its draws from the reset seed, its world, its
torque hook.

:class:`~toolkit.envs.gain_tuning.Solo12GainTuningEnv` resolves each episode's condition here.
:class:`ConditionHook` is its torque hook (pushes, the user's hook, the torque constant).
:func:`episode_simulation` builds an episode's world; :func:`world_key` and
:func:`needs_fresh_world` say when the env may keep the one it has instead.
:func:`draw_episode` takes the env's seeded generator (``env.np_random`` after
``reset(seed=...)``) and draws, in this order, each draw made only where it says:

1. the terrain seed (always);
2. the seed of the pushes' directions (always);
3. under ``randomise_scenario``, the seed of the episode's :class:`~toolkit.envs.scenario.
   Scenario` (otherwise the scenario is the config's fixed one);
4. when the scenario's ``start_joint_noise_rad`` is above 0, the seed of the joints'
   start-angle offsets (:func:`~toolkit.envs.scenario.start_offsets`).

A draw is appended after the earlier ones, never inserted, so an env without the later
options draws exactly what it drew before they existed (bit-for-bit the same episodes), and
the same reset seed gives every controller the same episode (paired comparisons).

Examples
--------
>>> from toolkit.envs.config import EnvConfig
>>> d = draw_episode(np.random.default_rng(1), EnvConfig(), None, 0, 12)
>>> d.start_offsets is None, d.scenario.terrain_level
(True, 0)
>>> cfg = EnvConfig(start_joint_noise_rad=0.05)
>>> a = draw_episode(np.random.default_rng(1), cfg, None, 0, 12)
>>> a.terrain_seed == d.terrain_seed, bool(np.abs(a.start_offsets).max() <= 0.05)
(True, True)
"""

from __future__ import annotations

__all__ = [
    "ConditionHook",
    "EpisodeDraw",
    "WorldKey",
    "draw_episode",
    "episode_simulation",
    "needs_fresh_world",
    "world_key",
]

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from toolkit.envs.scenario import Pushes, Scenario, start_offsets

if TYPE_CHECKING:
    from collections.abc import Callable

    from toolkit.envs.scenario import ScenarioRandomisation
    from toolkit.gait import TrotConfig
    from toolkit.pid import PIDGains
    from toolkit.robots import Robot
    from toolkit.sim.runner import TrotSimulation
    from toolkit.sim.world import SimWorld

#: What an episode's world depends on: terrain level, terrain seed (rough ground only: a
#: flat world is the same for every seed), commanded speed (:func:`world_key`).
WorldKey = tuple[int, int | None, float]


@dataclass(frozen=True)
class EpisodeDraw:
    """One episode's draws from its reset seed.

    Attributes
    ----------
    terrain_seed : int
        Seed of the rough terrain's heightfield.
    push_rng : numpy.random.Generator
        Generator of the pushes' directions.
    scenario : Scenario
        The episode's condition (drawn, or the config's), its start noise the config's.
    start_offsets : ndarray or None
        Offsets of the joints' start angles, rad (``None``: the gait's start pose).
    """

    terrain_seed: int
    push_rng: np.random.Generator
    scenario: Scenario
    start_offsets: np.ndarray | None


def draw_episode(
    rng: np.random.Generator,
    config: Any,
    randomisation: ScenarioRandomisation | None,
    terrain_level: int,
    n_joints: int,
) -> EpisodeDraw:
    """The episode's draws (module docstring) from the reset's generator ``rng``.

    Parameters
    ----------
    rng : numpy.random.Generator
        The env's generator, seeded by the reset.
    config : EnvConfig
    randomisation : ScenarioRandomisation or None
        The ranges under ``randomise_scenario`` (``None``: the config's fixed scenario).
    terrain_level : int
        The env's level (the fixed scenario's terrain; the cap of a drawn one).
    n_joints : int
        Joints of the robot (the offsets' length).

    Returns
    -------
    EpisodeDraw
    """
    terrain_seed = int(rng.integers(0, 2**31 - 1))
    push_rng = np.random.default_rng(int(rng.integers(0, 2**63 - 1)))
    if randomisation is not None:  # drawn after the terrain and push seeds
        scenario_rng = np.random.default_rng(int(rng.integers(0, 2**63 - 1)))
        scenario = randomisation.sample(scenario_rng, max_terrain=terrain_level)
        if config.start_joint_noise_rad > 0:  # not randomised: the config's amplitude
            scenario = scenario.replace(start_joint_noise_rad=config.start_joint_noise_rad)
    else:
        scenario = Scenario.from_config(config, terrain_level)
    offsets = None
    if scenario.start_joint_noise_rad > 0:  # last: the earlier draws stay what they were
        start_rng = np.random.default_rng(int(rng.integers(0, 2**63 - 1)))
        offsets = start_offsets(scenario, start_rng, n_joints)
    return EpisodeDraw(terrain_seed, push_rng, scenario, offsets)


def world_key(level: int, terrain_seed: int, speed: float) -> WorldKey:
    """The :data:`WorldKey` of an episode on terrain ``level`` (its heightfield from
    ``terrain_seed``) at the commanded ``speed``.

    Examples
    --------
    >>> world_key(0, 123, 0.5), world_key(2, 123, 0.5)
    ((0, None, 0.5), (2, 123, 0.5))
    """
    return (level, terrain_seed if level > 0 else None, speed)


def needs_fresh_world(kept: WorldKey | None, key: WorldKey, blowup: bool) -> bool:
    """Whether an episode of world ``key`` needs a new simulation rather than the ``kept`` one.

    A fresh world for every new ground (PyBullet reuses a flat world exactly; a heightfield
    world only approximately, so rough episodes always rebuild) and after a blow-up (the
    solver's caches may hold NaN); another speed on the same flat ground keeps the world (the
    env sets the new trot on it).

    Examples
    --------
    >>> needs_fresh_world((0, None, 0.5), (0, None, 0.3), False)  # flat, another speed
    False
    >>> needs_fresh_world((2, 7, 0.5), (2, 7, 0.5), False)  # rough: always rebuilt
    True
    """
    return kept is None or key[:2] != kept[:2] or key[1] is not None or blowup


def episode_simulation(
    robot: Robot,
    gains: PIDGains,
    config: Any,
    level: int,
    terrain_seed: int,
    trot: TrotConfig,
) -> TrotSimulation:
    """A new simulation for an episode: ``robot`` at PID ``gains`` on terrain ``level``
    (seeded by ``terrain_seed``), trotting as ``trot``, with the config's feedforward,
    settling, fall limits and physics substeps.

    Parameters
    ----------
    robot : toolkit.robots.Robot
    gains : toolkit.pid.PIDGains
        Per-joint gains to settle with.
    config : EnvConfig
    level, terrain_seed : int
        The episode's terrain level and heightfield seed.
    trot : toolkit.gait.TrotConfig

    Examples
    --------
    >>> from toolkit.envs.config import EnvConfig
    >>> from toolkit.gait import TrotConfig
    >>> from toolkit.pid import PIDGains
    >>> from toolkit.robots import load_robot
    >>> robot = load_robot("solo12")
    >>> gains = PIDGains(np.full(12, 3.0), np.zeros(12), np.full(12, 0.3))
    >>> sim = episode_simulation(robot, gains, EnvConfig(), 0, 1, TrotConfig())
    >>> sim.world.dt == robot.control_period
    True
    >>> sim.close()
    """
    from toolkit.sim.runner import TrotSimulation
    from toolkit.sim.terrain import TerrainConfig

    terrain = TerrainConfig(level=level, max_level=config.max_terrain_level)
    return TrotSimulation(
        robot, gains, terrain, seed=terrain_seed, feedforward=config.feedforward, trot=trot,
        settle_s=config.settle_s, fall_height=config.fall_height, fall_angle=config.fall_angle,
        physics_substeps=config.physics_substeps,
    )  # fmt: skip


class ConditionHook:
    """The ``hook(t, tau)`` of an episode's condition, run after the PID on every physics step.

    The pushes (a world force on the base), then the user's hook, then the motors' torque
    constant (the joint gets ``kt`` times the torque the drive commands). While ``settling``
    the robot stands: no pushes nor user hook, only the motors' constant (it is physics).
    The env sets the attributes before each reset and decision.

    Examples
    --------
    >>> h = ConditionHook()
    >>> h.kt, h.settling = 1.1, True
    >>> h(0.0, np.ones(2)).tolist()
    [1.1, 1.1]
    """

    def __init__(self) -> None:
        self.kt = 1.0
        self.pushes = Pushes(0.0, 0.0, 1.0, 1.0, np.random.default_rng(0))
        self.world: SimWorld | None = None
        self.user: Callable[[float, np.ndarray], np.ndarray] | None = None
        self.settling = False

    def install(
        self,
        sim: TrotSimulation,
        scenario: Scenario,
        pushes: Pushes,
        user: Callable[[float, np.ndarray], np.ndarray] | None,
    ) -> None:
        """Set the episode's ``pushes``, torque constant and ``user`` hook, and make this the
        simulation's torque hook where one is needed (else none: the step stays cheap)."""
        self.kt, self.pushes, self.world, self.user = scenario.kt_scale, pushes, sim.world, user
        needed = scenario.push_force_n > 0 or scenario.kt_scale != 1.0 or user is not None
        sim.torque_hook = self if needed else None

    def __call__(self, t: float, tau: np.ndarray) -> np.ndarray:
        """The torque the joints receive for the PID's ``tau`` at gait time ``t``."""
        kt = self.kt
        if self.settling:
            return tau * kt if kt != 1.0 else tau
        self.pushes(self.world, t)  # type: ignore[arg-type]  # set with the simulation
        if self.user is not None:
            tau = np.asarray(self.user(t, tau), dtype=float)
        return tau * kt if kt != 1.0 else tau
