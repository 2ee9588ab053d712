"""The Gymnasium env in which an agent adapts the PID gains of a trotting Solo12.

:class:`Solo12GainTuningEnv` is composed of separate objects, each built from the frozen
:class:`~toolkit.envs.config.EnvConfig`:

- the robot (:func:`toolkit.robots.load_robot`) and its gain set
  (:func:`~toolkit.envs.actions.resolve_gain_set`);
- the world, terrain, trot gait and PID layer: a :class:`toolkit.sim.TrotSimulation`
  (PID and physics at 1 kHz, gait reference, optional feedforward, fall/blow-up flags);
- the action map (:class:`~toolkit.envs.actions.GainActionMap`: grouping, delta/absolute
  mapping, projection into the gain set);
- the energy model and episode aggregates (:class:`~toolkit.envs.metrics.EpisodeStats`);
- the reward (:class:`~toolkit.envs.reward.PaperReward`) and the stability index and monitor
  (:mod:`toolkit.envs.monitor`).

One :meth:`~Solo12GainTuningEnv.step` is one decision (50 Hz by default): the action sets the
gains, then ``1 / (decision_hz dt)`` physics steps run. The observation is the paper's
``[q, qdot, tau, P]``, normalised, plus (by default) sin/cos of the gait phase, base roll,
pitch and their rates, and the current gains normalised over the box. A fall or a blow-up
terminates (a blow-up never raises: ``info["blowup"]``); the time limit comes from the
registration (500 decisions = 10 s).

The observation's entries, their scales and order: :mod:`toolkit.envs.observation`.

Safe fallback: when the monitor trips (checked on every physics step for attitude and height,
once per decision for tracking), the nominal gains of the set replace the agent's at once and
stay for ``fallback_hold_s``, during which actions are ignored; the agent then resumes from
the nominal gains. ``info["fallback"]`` is true while they are held,
``info["fallback_count"]`` counts the trips of the episode.

Gain schedule and certificate (:mod:`toolkit.envs.certificate`): with the ``stance_swing``
grouping each joint takes its stance group's gains while its leg's planned contact is stance,
its swing group's while swing, switched at the sample the phase changes; under a switching
certificate a phase that began at a switch is held for the certificate's ``phase_samples``
(the float gait clock plans some 225-sample phases as 224: their switch waits one sample),
and the settling before the gait counts as stance for every leg (it stands on four feet).

Per-step ``info``: :func:`toolkit.envs.step_info.step_info` lists its keys.

Examples
--------
>>> env = Solo12GainTuningEnv()
>>> obs, info = env.reset(seed=0)
>>> obs.shape, env.action_space.shape
((52,), (9,))
>>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
>>> info["gains"].shape, info["in_gain_set"], info["in_certificate"], terminated
((3, 3), True, True, False)
>>> env.close()
"""

from __future__ import annotations

__all__ = ["EPISODE_METRIC_KEYS", "Solo12GainTuningEnv"]

import dataclasses
import functools
import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from toolkit._pybullet import p
from toolkit.envs.actions import GainActionMap, GainGrouping, resolve_gain_set
from toolkit.envs.certificate import CertificateGuard, PhaseSchedule, planned_contacts
from toolkit.envs.config import EnvConfig
from toolkit.envs.episode_setup import (
    ConditionHook,
    WorldKey,
    draw_episode,
    episode_simulation,
    needs_fresh_world,
    world_key,
)
from toolkit.envs.metrics import EPISODE_METRIC_KEYS, DecisionStats, EpisodeStats
from toolkit.envs.monitor import Fallback, StabilityIndex, StabilityMonitor
from toolkit.envs.observation import ObservationBuilder, render_frame
from toolkit.envs.reward import REWARD_TERMS, PaperReward
from toolkit.envs.scenario import Pushes, Scenario, ScenarioPhysics
from toolkit.envs.step_info import step_info
from toolkit.errors import ToolkitInputError
from toolkit.gait import TrotConfig, TrotGait
from toolkit.pid import PIDConfig, PIDGains
from toolkit.robots import load_robot
from toolkit.sim.feedforward import id_floor_power
from toolkit.sim.runner import TorqueHook, TrotSimulation, trot_gait  # TorqueHook re-exported
from toolkit.sim.steplog import StepLog


@functools.lru_cache(maxsize=16)
def _floor(gait: TrotGait) -> float:
    return id_floor_power(gait)


class Solo12GainTuningEnv(gym.Env):
    """Adapt the PID gains of a trotting quadruped for low power and stable gait.

    Parameters
    ----------
    config : EnvConfig or None
        Default :class:`EnvConfig`.
    render_mode : {None, "rgb_array"}
        ``"rgb_array"`` renders with PyBullet's TinyRenderer (headless).
    **overrides
        Fields of :class:`EnvConfig` replacing those of ``config``
        (``gymnasium.make(ENV_ID, terrain_level=2)``).

    Attributes
    ----------
    config : EnvConfig
    robot : toolkit.robots.Robot
    gain_set : toolkit.certify.gainset.GainSet
    grouping : GainGrouping
    action_map : GainActionMap
    certificate : CertificateGuard
        Whether the gain set's switching certificate covers this env (``certificate.active``)
        and the check behind ``info["in_certificate"]``.
    phase_schedule : PhaseSchedule
        The per-leg stance/swing phase that selects the gains (see :attr:`phase_contacts`).
    observation_builder : ObservationBuilder
        Builds the observation after every reset and decision.
    sim : TrotSimulation or None
        The running simulation (``None`` before the first reset).
    torque_hook : callable or None
        ``hook(t, tau) -> tau`` applied on every physics step after the PID; set it (or pass
        it to :meth:`set_torque_hook`) to inject faults, e.g. a NaN torque.
    """

    # not a ClassVar: gymnasium.Env declares it an instance attribute (__init__ overrides it)
    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 50}  # noqa: RUF012

    def __init__(
        self,
        config: EnvConfig | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        super().__init__()
        if config is not None and not isinstance(config, EnvConfig):
            raise ToolkitInputError(f"config must be an EnvConfig, got {type(config).__name__}")
        cfg = config or EnvConfig()
        if overrides:  # flat names; an unknown one is refused by EnvConfig, naming it
            cfg = cfg.replace(**overrides)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ToolkitInputError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.config = cfg
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": cfg.decision_hz}
        self.robot = load_robot(cfg.robot)
        self.dt = float(self.robot.control_period)
        self.n_sub = cfg.physics_steps_for(self.dt)
        self.gain_set = resolve_gain_set(cfg.gain_set, self.robot, legacy=cfg.legacy_gain_set)
        self.grouping = GainGrouping.build(self.robot, self.gain_set, cfg.grouping)
        self.action_map = GainActionMap(
            self.gain_set, self.grouping, cfg.action_mode, cfg.max_delta_fraction,
            cfg.project_gains,
        )  # fmt: skip
        self.trot = TrotConfig(
            period=cfg.trot_period, speed=cfg.trot_speed, step_height=cfg.step_height
        )
        self.gait = trot_gait(self.robot, self.trot)
        # The law TrotSimulation builds (its default PIDConfig at the world's period).
        self.certificate = CertificateGuard(
            self.gain_set, self.grouping, PIDConfig(dt=self.dt), self.trot
        )
        self.phase_schedule = PhaseSchedule(self.gait, self.certificate.min_samples)
        # Gains fixed over the gait and nothing to certify: no phase needs following.
        self._track_phases = self.grouping.contact_dependent or self.certificate.active
        self.id_floor_power_w = float(_floor(self.gait))
        self.reward_fn = PaperReward(cfg)
        window = max(1, round(cfg.stability_window_s * cfg.decision_hz))
        self.stability = StabilityIndex(window, cfg.stability_rp_scale, cfg.stability_com_scale)
        self.monitor = StabilityMonitor(
            cfg.monitor_angle, cfg.monitor_height, cfg.monitor_tracking_rad
        )
        self.fallback = Fallback(math.ceil(cfg.fallback_hold_s * cfg.decision_hz - 1e-9))
        self.terrain_level = cfg.terrain_level
        self.torque_hook: TorqueHook | None = None
        n = len(self.robot.joint_names)
        self._q_stand = np.asarray(self.gait.nominal_configuration, dtype=float)[
            [self.robot.q_index(j) for j in range(n)]
        ]
        self._tau_limit = self.robot.torque_limits()
        self.stats = EpisodeStats(self.robot, self.id_floor_power_w)
        self.observation_builder = ObservationBuilder(
            cfg, self._q_stand, self._tau_limit, self.gait, self.action_map
        )
        clip = float(cfg.obs_clip)
        self.observation_space = spaces.Box(
            -clip, clip, (self.observation_builder.size,), dtype=np.float32
        )
        self.action_space = spaces.Box(-1.0, 1.0, (self.action_map.action_size,), np.float32)
        # What TrotSimulation.run keeps of each decision's physics steps.
        self._log = StepLog(n)
        self._watching = False
        self.sim: TrotSimulation | None = None
        self._sim_key: WorldKey | None = None
        self._ref_height: float | None = None
        self._gains = self.action_map.initial(cfg.initial_gains)
        self._contacts = self.phase_schedule.contacts
        # The decision's samples run, the first on the fallback gains (and those gains).
        self._n_run, self._trip_gains = 0, self._gains
        self._trip_sample: int | None = None
        self._t0 = 0.0  # sim.t at the decision's start
        self._in_certificate = False
        self._hook = ConditionHook()
        self._done = False
        # The episode's condition (drawn at each reset under randomise_scenario).
        self._randomisation = cfg.scenario.randomisation() if cfg.randomise_scenario else None
        self.scenario = Scenario.from_config(cfg, self.terrain_level)
        self._physics: ScenarioPhysics | None = None
        self._pushes = Pushes(0.0, 0.0, 1.0, 1.0, np.random.default_rng(0))
        self._last_tau = np.zeros(n)
        self._x_last = 0.0

    # ------------------------------------------------------------------ public controls
    def set_terrain_level(self, level: int) -> None:
        """Terrain level for the next reset and those after it (the curriculum's knob)."""
        top = self.config.max_terrain_level
        if isinstance(level, bool) or not isinstance(level, int | np.integer):
            raise ToolkitInputError(f"terrain_level must be an integer in 0..{top}, got {level!r}")
        if not 0 <= int(level) <= top:
            raise ToolkitInputError(f"terrain_level must be an integer in 0..{top}, got {level}")
        self.terrain_level = int(level)

    def set_torque_hook(self, hook: TorqueHook | None) -> None:
        """Install (or remove with ``None``) a ``hook(t, tau) -> tau`` on every physics step."""
        if hook is not None and not callable(hook):
            raise ToolkitInputError(f"torque hook must be callable, got {hook!r}")
        self.torque_hook = hook

    @property
    def gains(self) -> np.ndarray:
        """Gains applied now, ``(n_action_groups, 3)`` (a copy)."""
        return self._gains.copy()

    @property
    def phase_contacts(self) -> np.ndarray:
        """Per-leg phase of the gain schedule (true: stance) at the sample the PID runs now
        (read it from a torque hook); between decisions, that of the last sample run. (Gains
        fixed over the gait and no active certificate: the gait's plan now.)"""
        sched, t = self.phase_schedule, self.sim.t if self.sim is not None else 0.0
        if not self._track_phases:
            return planned_contacts(self.gait, [t])[0]
        return sched.phases[sched.index(t)].copy()

    # ------------------------------------------------------------------ gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode: terrain from the seed, robot at the gait's start, settled.

        The episode's :class:`~toolkit.envs.scenario.Scenario` is the config's fixed one or,
        under ``randomise_scenario``, drawn from the reset seed (its terrain capped at the
        env's level); it is :attr:`scenario` and ``info["scenario"]`` (a dict). What the seed
        draws, in order (the start-pose offsets too): :func:`~.episode_setup.draw_episode`.

        Options: ``{"terrain_level": L}`` sets the level for this and later episodes.
        """
        super().reset(seed=seed)
        opts = dict(options or {})
        if "terrain_level" in opts:
            self.set_terrain_level(opts.pop("terrain_level"))
        if opts:
            raise ToolkitInputError(f"unknown reset option(s): {', '.join(sorted(opts))}")
        cfg = self.config
        n = len(self.robot.joint_names)
        draw = draw_episode(self.np_random, cfg, self._randomisation, self.terrain_level, n)
        self.scenario = scenario = draw.scenario
        terrain_seed, level = draw.terrain_seed, scenario.terrain_level
        self._pushes = Pushes(
            scenario.push_force_n, scenario.push_start_s, cfg.push_interval_s,
            cfg.push_duration_s, draw.push_rng,
        )  # fmt: skip
        self._set_speed(scenario.speed_mps)
        self._gains = self.action_map.initial(cfg.initial_gains)
        # The settling holds the phases at t = 0; under a certificate it stands (all stance).
        self.phase_schedule.reset(0.0, standing=self.certificate.active)
        self._contacts, self._trip_sample = self.phase_schedule.contacts, None
        joint = self.grouping.joint_gains(self._gains, self._contacts)
        pid_gains = PIDGains(joint[:, 0], joint[:, 1], joint[:, 2])
        key = world_key(level, terrain_seed, self.trot.speed)
        if needs_fresh_world(self._sim_key, key, self.stats.blowup):
            self._close_sim()
            self.sim = episode_simulation(
                self.robot, pid_gains, cfg, level, terrain_seed, self.trot
            )
            self._sim_key = key
            self._physics = ScenarioPhysics(self.sim.world, self.robot.foot_frames)
        else:
            assert self.sim is not None  # not fresh: a simulation exists
            if key != self._sim_key:
                self.sim.set_trot(self.trot)
                self._sim_key = key
            self.sim.pid.set_gains(pid_gains)
        sim = self.sim
        assert self._physics is not None  # built with the simulation
        self._physics.apply(scenario)  # payload, foot friction, torque limit (before settling)
        sim.start_joint_offsets = draw.start_offsets  # every reset: the sim may be reused
        if self._ref_height is None:
            sim.world.reset(self.gait.configuration(0.0))
            self._ref_height = float(sim.world.base_state()[0][2])
        self._install_hook()
        self._hook.settling = True
        try:
            rec = sim.reset()
        finally:
            self._hook.settling = False
        self._in_certificate = self.certificate.inside(self._gains, self.phase_schedule.phases)
        self.stats.reset(x0=float(rec.base_position[0]))
        self._x_last = self.stats.x0
        self.stability.reset()
        self.fallback.reset()
        self._done = bool(rec.done)
        self._last_tau = np.asarray(rec.tau, dtype=float)
        obs = self._observation(0.0)
        info = step_info(
            self, requested=self._gains, decision=DecisionStats(0.0, 0.0, 0.0, 0.0, 0.0),
            terms=dict.fromkeys(REWARD_TERMS, 0.0), blowup=False, fell=False, projected=False,
            stability=1.0,
        )  # fmt: skip
        info["scenario"] = scenario.to_dict()
        return obs, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One decision: set the gains from ``action``, run the physics for one period."""
        if self.sim is None:
            raise ToolkitInputError("call reset() before step()")
        cfg, amap = self.config, self.action_map
        prev = self._gains
        requested, applied = amap.law.decide(prev, action, fallback_active=self.fallback.active)
        projected = not bool((requested == applied).all())  # same shapes: array_equal
        self._gains = applied
        self._begin_decision()
        self._apply_joint_gains()
        self._install_hook()
        k, fell, blowup, tripped = self._run_physics()
        self._in_certificate = self.certificate.inside_decision(
            applied, self.phase_schedule.phases[: max(self._n_run, 1)],  # none run: held gains
            self._trip_sample, self._trip_gains,
        )  # fmt: skip
        log = self._log
        rp = log.rp
        dec = self.stats.add_decision(log.tau, log.qdot, log.err2, rp, self._x_last, self.dt)
        if k:
            mean_height = float(np.add.reduce(log.height)) / k  # ndarray.mean's floats
            height_dev = abs(mean_height - float(self._ref_height or 0.0))
            stability = self.stability.update(rp[:, 0], rp[:, 1], height_dev)
        else:
            stability = 0.0
        tracking = dec.tracking_rad
        if (
            cfg.fallback
            and k
            and not tripped
            and not self.fallback.active
            and self.monitor.tracking_tripped(tracking)
        ):
            tripped = True
            self.fallback.trigger()
            self._gains = amap.law.fallback_gains()
            self._apply_joint_gains()
        if not tripped:
            self.fallback.tick()
        terminated = bool(fell or blowup)
        self._done = self._done or terminated
        inside = amap.contains(applied)
        self.stats.end_decision(violation=not inside, fell=fell, blowup=blowup)
        d_gain = amap.change(prev, applied)
        # The reward charges mechanical power (the paper) or what the battery pays.
        if self.config.power_source == "battery":
            power, energy, d_energy = dec.power_elec_w, self.stats.elec_j, dec.energy_elec_j
        else:
            power, energy, d_energy = dec.power_mech_w, self.stats.mech_j, dec.energy_mech_j
        reward, terms = self.reward_fn(
            power_w=power, energy_j=energy, decision_energy_j=d_energy, stability=stability,
            d_kp=float(d_gain[0]), d_kd=float(d_gain[2]), tracking_rad=tracking,
            ended_badly=terminated,
        )  # fmt: skip
        obs = self._observation(dec.power_mech_w)
        info = step_info(
            self, requested=requested, decision=dec, terms=terms, blowup=blowup, fell=fell,
            projected=projected, stability=stability,
            in_gain_set=inside if self._gains is applied else None,
        )  # fmt: skip
        return obs, reward, terminated, False, info

    def render(self) -> np.ndarray | None:
        """An RGB frame ``(height, width, 3)`` uint8 of the robot (TinyRenderer, headless)."""
        if self.render_mode != "rgb_array":
            return None
        return render_frame(self.sim, self.config.render_width, self.config.render_height)

    def close(self) -> None:
        """Release the PyBullet world (idempotent)."""
        self._close_sim()
        super().close()

    # ------------------------------------------------------------------ internals
    def _close_sim(self) -> None:
        sim, self.sim, self._sim_key = self.sim, None, None
        if sim is not None:
            sim.close()

    def _install_hook(self) -> None:
        """The condition's hook (:class:`~toolkit.envs.episode_setup.ConditionHook`), with
        this episode's pushes, torque constant and the user's hook, where one is needed."""
        assert self.sim is not None
        self._hook.install(self.sim, self.scenario, self._pushes, self.torque_hook)

    def _set_speed(self, speed: float) -> None:
        """The episode's commanded forward speed: the trot reference (and its inverse-dynamics
        floor) at that speed; the simulation is rebuilt for it (its key holds the speed)."""
        if speed == self.trot.speed:
            return
        self.trot = dataclasses.replace(self.trot, speed=speed)
        self.gait = trot_gait(self.robot, self.trot)
        self.id_floor_power_w = float(_floor(self.gait))
        self.stats.id_floor_power_w = self.id_floor_power_w

    def _apply_joint_gains(self) -> None:
        """The action groups' gains to the PID, per joint in its current phase."""
        assert self.sim is not None
        self.sim.pid.set_gains(self.grouping.joint_gains(self._gains, self._contacts))

    def _begin_decision(self) -> None:
        """This decision's leg phases (the schedule's next block; none when it ended)."""
        sim = self.sim
        assert sim is not None
        self._trip_sample = None
        if not self._track_phases:
            return
        if self._done:  # no physics runs: the phases stay
            self.phase_schedule.hold(sim.t)
        else:
            self._contacts = self.phase_schedule.begin(sim.t, sim.dt, self.n_sub)[0]

    def _before_sample(self) -> None:
        """Ahead of every physics step (contact-dependent groupings): the joints whose phase
        changes at this sample take their new group's gains."""
        contacts = self.phase_schedule.advance()
        if contacts is not None:
            self._contacts = contacts
            self._apply_joint_gains()

    def _run_physics(self) -> tuple[int, bool, bool, bool]:
        """Run one decision of physics; returns (steps measured, fell, blowup, tripped)."""
        sim = self.sim
        assert sim is not None
        self._n_run, self._t0 = 0, sim.t
        if self._done:
            return 0, self.stats.fell, self.stats.blowup, False
        log = self._log
        self._watching = self.config.fallback and not self.fallback.active
        before = self._before_sample if self.grouping.contact_dependent else None
        trip = self.monitor.tripped if self._watching else None
        tripped = self._watching
        try:
            fell, blowup = sim.run(self.n_sub, log, before=before, trip=trip, on_trip=self._on_trip)
        except (ToolkitInputError, p.error, FloatingPointError, ValueError):
            fell, blowup = False, True
        tripped = tripped and not self._watching
        # Samples the PID ran (a blown-up step advanced the clock too; a raising one did not).
        self._n_run = round((sim.t - self._t0) / sim.dt)
        if self._track_phases:
            self.phase_schedule.commit(self._n_run)
            self._contacts = self.phase_schedule.contacts
        k = log.count
        if k:
            self._x_last = float(log.x)
            self._last_tau = log.tau[k - 1]  # a fresh array every run
        return k, fell, blowup, tripped

    def _on_trip(self) -> None:
        """The monitor tripped on a physics step's attitude or height: fall back at once."""
        sim = self.sim
        assert sim is not None
        self._watching = False
        self._trip_sample = round((sim.t - self._t0) / sim.dt)  # the first fallback sample
        self.fallback.trigger()
        self._gains = self._trip_gains = self.action_map.law.fallback_gains()
        self._apply_joint_gains()

    def _observation(self, power_w: float) -> np.ndarray:
        assert self.sim is not None
        return self.observation_builder(self.sim, power_w, self._last_tau, self._gains)

    def episode_metrics(self) -> dict[str, Any]:
        """Running aggregates of the episode (:data:`EPISODE_METRIC_KEYS`, see
        :meth:`EpisodeStats.metrics`)."""
        return self.stats.metrics(fallbacks=self.fallback.count)
