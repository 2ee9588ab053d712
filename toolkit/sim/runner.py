"""Fixed-gain trot in PyBullet: the toolkit's PID on all joints, tracking the trot reference.

Every control period (1 kHz for Solo12) :class:`TrotSimulation` reads the joint states, runs
:class:`toolkit.pid.DiscretePID` (its one-sample computation delay and 200 Hz derivative filter
included; D acts on ``qdot_ref`` minus the filtered derivative of the measurement) on the
:class:`toolkit.gait.TrotGait` reference, optionally adds a model feedforward
(:mod:`toolkit.sim.feedforward`), applies the torques clipped to the robot's limits and steps
the physics once; one step kernel does this for :meth:`TrotSimulation.step` (a
:class:`StepRecord` per step) and for the block path :meth:`TrotSimulation.run` (a
:class:`~toolkit.sim.steplog.StepLog` per block). :func:`simulate` runs one episode and returns
a :class:`SimResult` (the record types live in :mod:`toolkit.sim.records`).

A run ends early, never raising, when the robot falls (base below ``fall_height`` above the
ground, or ``|roll|`` or ``|pitch|`` beyond ``fall_angle``) or blows up (a non-finite torque or
state, or a joint speed beyond ten times its limit): the result is flagged (``fell``,
``blowups``) and its averages cover the measured steps done.

Examples
--------
>>> from toolkit.pid import PIDGains
>>> from toolkit.robots import load_robot
>>> res = simulate(load_robot("solo12"), PIDGains(3.0, 0.0, 0.3), "flat", seconds=0.2, skip_s=0.1)
>>> res.fell, res.steps
(False, 200)
"""

from __future__ import annotations

__all__ = [
    "ENERGY_KEYS",
    "SIMULATE_KEYS",
    "SimResult",
    "StepRecord",
    "TrotSimulation",
    "simulate",
    "trot_gait",
]

import functools
import math
from collections.abc import Callable

import numpy as np

from toolkit.errors import ToolkitInputError
from toolkit.gait import TrotConfig, TrotGait
from toolkit.pid import DiscretePID, PIDConfig, PIDGains
from toolkit.robots import Robot
from toolkit.sim.energy import EnergyMeter, speed_tracking
from toolkit.sim.feedforward import FEEDFORWARDS, GaitTorqueTable, id_floor_power
from toolkit.sim.records import ENERGY_KEYS, SIMULATE_KEYS, SimResult, StepRecord
from toolkit.sim.steplog import StepLog
from toolkit.sim.terrain import TerrainConfig, parse_terrain
from toolkit.sim.world import SimWorld, roll_pitch, roll_pitch_yaw

#: ``torque_hook(t, tau) -> tau``: a last change to the torques before they are applied
#: (disturbances, fault injection).
TorqueHook = Callable[[float, np.ndarray], np.ndarray]

#: ``on_step(sim, record)``: called by :func:`simulate` after every gait step (rendering,
#: logging); it must not change the simulation.
StepCallback = Callable[["TrotSimulation", "StepRecord"], None]


# add.reduce is what ndarray.sum calls, without its Python wrapper (every 1 kHz step).
_add_reduce = np.add.reduce

#: Base speed (m/s) and angular speed (rad/s) beyond which a step counts as a blow-up.
_MAX_BASE_SPEED, _MAX_BASE_SPIN = 50.0, 500.0


def _base_exploded(lin: tuple[float, ...], ang: tuple[float, ...]) -> bool:
    """The base moves or spins impossibly fast (or its velocity is NaN)."""
    speed2 = lin[0] * lin[0] + lin[1] * lin[1] + lin[2] * lin[2]
    spin2 = ang[0] * ang[0] + ang[1] * ang[1] + ang[2] * ang[2]
    # NaN compares False: `not (x < limit)` catches both NaN and explosion.
    return not (speed2 < _MAX_BASE_SPEED**2 and spin2 < _MAX_BASE_SPIN**2)


#: ``before()``, ``trip(roll, pitch, height) -> bool`` and ``on_trip()`` of
#: :meth:`TrotSimulation.run`.
BeforeStep = Callable[[], None]
TripTest = Callable[[float, float, float], bool]


@functools.lru_cache(maxsize=32)
def trot_gait(robot: Robot, trot: TrotConfig | None = None) -> TrotGait:
    """The (shared, cached) :class:`TrotGait` of a robot and trot config; its IK table is
    built once per pair."""
    return TrotGait(robot, trot)


@functools.lru_cache(maxsize=32)
def _id_floor(gait: TrotGait) -> float:
    return id_floor_power(gait)


class TrotSimulation:
    """A robot trotting under fixed (or externally changed) PID gains in its own world.

    Parameters
    ----------
    robot : Robot
    gains : PIDGains
        Scalars or per-joint arrays of 12.
    terrain : TerrainConfig or str or None
        ``"flat"``, ``"rough:L"`` or a config; default flat.
    seed : int
        Terrain seed.
    feedforward : {None, "static", "id"}
        Model feedforward added to the PID output (off by default).
    trot : TrotConfig or None
        Gait parameters; default :class:`TrotConfig`.
    settle_s : float
        Time the PID holds the gait's start pose before the gait clock starts, s.
    fall_height, fall_angle : float
        Fall thresholds: base height above the ground (m) and ``|roll|``/``|pitch|`` (rad).
    torque_hook : callable or None
        ``torque_hook(t, tau) -> tau`` applied after the PID.
    pid_config : PIDConfig or None
        Default: :class:`PIDConfig` at the world's time step (1-sample delay, 200 Hz filter).
    physics_substeps : int
        PyBullet sub-steps per control period, torques held (:class:`SimWorld` ``substeps``).
    """

    def __init__(
        self,
        robot: Robot,
        gains: PIDGains,
        terrain: TerrainConfig | str | None = None,
        *,
        seed: int = 0,
        feedforward: str | None = None,
        trot: TrotConfig | None = None,
        settle_s: float = 0.3,
        fall_height: float = 0.1,
        fall_angle: float = 0.8,
        torque_hook: TorqueHook | None = None,
        pid_config: PIDConfig | None = None,
        physics_substeps: int = 1,
    ) -> None:
        if feedforward is not None and feedforward not in FEEDFORWARDS:
            raise ToolkitInputError(
                f"unknown feedforward {feedforward!r}; known: {', '.join(FEEDFORWARDS)} (or None)"
            )
        if not (math.isfinite(settle_s) and settle_s >= 0):
            raise ToolkitInputError(f"settle_s must be finite and >= 0, got {settle_s}")
        self.robot = robot
        config = terrain if isinstance(terrain, TerrainConfig) else parse_terrain(terrain or "flat")
        self.world = SimWorld(robot, config, seed=seed, substeps=physics_substeps)
        self.gait = trot_gait(robot, trot)
        self.feedforward = GaitTorqueTable(self.gait, feedforward) if feedforward else None
        cfg = pid_config or PIDConfig(dt=self.world.dt)
        self.pid = DiscretePID(gains, len(robot.joint_names), robot.torque_limits(), cfg)
        self.settle_s = float(settle_s)
        self.fall_height, self.fall_angle = float(fall_height), float(fall_angle)
        self.torque_hook = torque_hook
        self._blowup_speed = 10.0 * robot.velocity_limits()
        # One limit for all joints (Solo12): |qdot| beyond it anywhere = its maximum beyond it.
        uniform = (self._blowup_speed == self._blowup_speed[0]).all()
        self._top_speed = float(self._blowup_speed[0]) if uniform else None
        # Flat ground: height_at is 0.0 everywhere, no call needed (x - 0.0 is x's float).
        ground = self.world.terrain
        self._height_at = None if ground.heights is None else ground.height_at
        self.t = 0.0
        #: Offsets (rad, one per joint) added to the start pose's joint angles at the next
        #: :meth:`reset`s; ``None``: the gait's pose exactly (a scenario's start perturbation).
        self.start_joint_offsets: np.ndarray | None = None

    @property
    def dt(self) -> float:
        """Control period = physics time step, s."""
        return self.world.dt

    def set_gains(self, gains: PIDGains) -> None:
        """Change the PID gains from the next step on (bumpless)."""
        self.pid.set_gains(gains)

    def set_trot(self, trot: TrotConfig) -> None:
        """Follow another trot (a new commanded speed) from the next :meth:`reset` on, in the
        same world: the gait reference and its feedforward table are those a new simulation
        of ``trot`` builds."""
        self.gait = trot_gait(self.robot, trot)
        if self.feedforward is not None:
            self.feedforward = GaitTorqueTable(self.gait, self.feedforward.kind)

    def reset(self) -> StepRecord:
        """Place the robot at the gait's start pose on the ground and let it settle.

        The PID holds the reference at ``t = 0`` for ``settle_s``; then the gait clock is
        reset to 0. Returns the record of the last settling step. With
        :attr:`start_joint_offsets` the joints start that far from the pose (the PID still
        holds the pose's reference).
        """
        q0 = self.gait.configuration(0.0)
        if self.start_joint_offsets is not None:
            q0 = np.array(q0, dtype=float)
            for j, dq in enumerate(self.start_joint_offsets):
                q0[self.robot.q_index(j)] += float(dq)
        self.world.reset(q0)
        q, _ = self.world.joint_states()
        self.pid.reset(q)
        n = round(self.settle_s / self.dt)
        rec = self._settle(n) if n > 0 else None
        self.t = 0.0
        return rec if rec is not None else self._record(0.0, q, np.zeros_like(q), q, q * 0)

    def _settle(self, n: int) -> StepRecord:
        """Up to ``n`` steps holding the reference at ``t = 0``, exactly as ``n`` calls of
        ``_step(0.0)`` stopping at the first done one; the reference is looked up once and
        only the returned (last) step's record is built (every reset settles, 300 steps)."""
        q_ref = self.gait.joint_reference(0.0)
        ff = self.feedforward(0.0) if self.feedforward is not None else None
        rate = self.gait.joint_reference_rate(0.0)
        fall_height, fall_angle = self.fall_height, self.fall_angle
        for i in range(n):
            q, qdot, tau, blowup = self._advance(0.0, q_ref, rate, ff, False)
            if tau is None:
                return self._record(0.0, q, qdot, q_ref, np.zeros_like(q), blowup=True)
            if blowup or i == n - 1:
                return self._record(0.0, q, qdot, q_ref, tau, blowup=blowup)
            # The done test of _record: broken (a blow-up) or fallen.
            _, _, roll, pitch, height, broken = self._attitude()
            if broken or height < fall_height or max(abs(roll), abs(pitch)) > fall_angle:
                return self._record(0.0, q, qdot, q_ref, tau)
        raise AssertionError("unreachable: the last step returns")  # pragma: no cover

    def step(self) -> StepRecord:
        """One control period of the gait: read, control, apply, step the physics."""
        rec = self._step(self.t)
        self.t += self.dt
        return rec

    def run(
        self,
        n: int,
        log: StepLog,
        *,
        before: BeforeStep | None = None,
        trip: TripTest | None = None,
        on_trip: BeforeStep | None = None,
    ) -> tuple[bool, bool]:
        """Up to ``n`` gait steps, each exactly as :meth:`step`, logged into ``log``.

        The block path of the 1 kHz loop, on the same step kernel as :meth:`step`: the
        references of all ``n`` steps are looked up at once
        (:meth:`toolkit.gait.TrotGait.joint_references`), the PID's clipped output goes to
        PyBullet unclipped again, and only what ``log`` holds is kept (no record, no yaw).
        A step that blows up is not logged and ends the run; one that falls is logged and
        ends it. A raised error leaves ``log`` with the steps logged so far (and, as with
        :meth:`step`, the time of the step that raised not advanced).

        Parameters
        ----------
        n : int
            Most steps to run.
        log : StepLog
            Filled anew.
        before : callable or None
            ``before()`` ahead of every step (it may change the gains, e.g. on contact).
        trip : callable or None
            ``trip(roll, pitch, height) -> bool``, asked after every logged step that did not
            fall until it first answers true (a safety monitor).
        on_trip : callable or None
            ``on_trip()`` then, once (it may change the gains).

        Returns
        -------
        fell, blowup : bool
        """
        log._begin()
        try:
            return self._run(n, log, before, trip, on_trip) if n > 0 else (False, False)
        finally:
            log._end()

    def _run(
        self,
        n: int,
        log: StepLog,
        before: BeforeStep | None,
        trip: TripTest | None,
        on_trip: BeforeStep | None,
    ) -> tuple[bool, bool]:
        dt = self.dt
        times = [self.t]  # accumulated as step() does: t += dt
        for _ in range(n):
            times.append(times[-1] + dt)
        stamps = np.array(times[:n])
        refs, rates = self.gait.joint_references(stamps)
        ffs = self.feedforward.at(stamps) if self.feedforward is not None else None
        # The PID clips to the world's limits, so its output needs no second clip.
        checked = self.torque_hook is None and bool(
            (self.pid.torque_limit == self.world.torque_limit).all()
        )
        advance, attitude, pid = self._advance, self._attitude, self.pid
        fall_height, fall_angle = self.fall_height, self.fall_angle
        log_tau, log_qdot, log_error = log._tau.append, log._qdot.append, log._error.append
        log_rp, log_height = log._rp.append, log._height.append
        # Row views from iterating the arrays: cheaper than indexing them every step.
        for i, (q_ref, rate) in enumerate(zip(refs, rates, strict=True)):
            if before is not None:
                before()
            _, qdot, tau, blowup = advance(
                times[i], q_ref, rate, None if ffs is None else ffs[i], checked
            )
            if tau is None:  # non-finite state or torque: no physics step
                self.t = times[i + 1]
                return False, True
            pos, _, roll, pitch, height, broken = attitude()
            self.t = times[i + 1]
            if blowup or broken:
                return False, True
            log_tau(tau)
            log_qdot(qdot)
            log_error(pid.error)  # q_ref - q, a fresh array every step
            log_rp(roll)
            log_rp(pitch)
            log_height(height)
            log.x = pos[0]
            if height < fall_height or max(abs(roll), abs(pitch)) > fall_angle:
                return True, False
            if trip is not None and trip(roll, pitch, height):
                trip = None
                if on_trip is not None:
                    on_trip()
        return False, False

    def _step(self, t: float) -> StepRecord:
        q_ref = self.gait.joint_reference(t)
        ff = self.feedforward(t) if self.feedforward is not None else None
        rate = self.gait.joint_reference_rate(t)
        q, qdot, tau, blowup = self._advance(t, q_ref, rate, ff, False)
        if tau is None:
            return self._record(t, q, qdot, q_ref, np.zeros_like(q), blowup=True)
        return self._record(t, q, qdot, q_ref, tau, blowup=blowup)

    def _advance(
        self,
        t: float,
        q_ref: np.ndarray,
        rate: np.ndarray,
        ff: np.ndarray | None,
        checked: bool,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, bool]:
        """The step kernel of :meth:`step` and :meth:`run`: read the joints, run the PID (and
        the torque hook), apply the torques and step the physics once.

        ``checked``: the torques go to PyBullet without a second clip (no hook, and the PID
        clips to the world's limits: the same floats).

        Returns ``(q, qdot, tau, blowup)``: the joint state read before the step, the torques
        applied (``None`` when the state or the torques were not finite: then nothing was
        applied nor stepped) and whether a joint spun past its blow-up speed.
        """
        world = self.world
        q, qdot = world.joint_states()
        if not math.isfinite(float(_add_reduce(q) + _add_reduce(qdot))):
            return q, qdot, None, True
        tau = self.pid.step_fast(q_ref, q, rate, ff)  # the law's hot-path kernel, same floats
        hook = self.torque_hook
        if hook is not None:
            tau = np.asarray(hook(t, tau), dtype=float)
        if checked:
            # Clipped, so each torque is finite or NaN: the plain sum is finite exactly
            # when numpy's is (Python on 12 floats costs less than a reduction).
            finite = tau.shape == q.shape and math.isfinite(sum(tau.tolist()))
        else:
            finite = tau.shape == q.shape and math.isfinite(float(_add_reduce(tau)))
        if not finite:
            return q, qdot, None, True
        tau = world.apply_torques(tau, checked=checked, qdot=qdot)
        world.step()
        top_speed = self._top_speed
        if top_speed is not None:  # qdot is finite here: its largest |qdot| is exact
            blowup = max(map(abs, qdot.tolist())) > top_speed
        else:
            blowup = bool((np.absolute(qdot) > self._blowup_speed).any())
        return q, qdot, tau, blowup

    def _attitude(
        self,
    ) -> tuple[tuple[float, ...], tuple[float, ...] | None, float, float, float, bool]:
        """The base after a step: ``(position, quaternion, roll, pitch, height above ground,
        broken)``; ``broken`` when the pose is not finite (then the quaternion is ``None``, the
        angles and height NaN) or the base moves impossibly fast. Plain floats on PyBullet's
        tuples: this runs every 1 kHz step."""
        pos, orn, lin, ang = self.world.base_state_tuples()
        if not math.isfinite(sum(pos) + sum(orn)):
            return pos, None, math.nan, math.nan, math.nan, True
        roll, pitch = roll_pitch(orn)
        height_at = self._height_at
        height = pos[2] - (0.0 if height_at is None else height_at(pos[0], pos[1]))
        return pos, orn, roll, pitch, height, _base_exploded(lin, ang)

    def _record(
        self,
        t: float,
        q: np.ndarray,
        qdot: np.ndarray,
        q_ref: np.ndarray,
        tau: np.ndarray,
        *,
        blowup: bool = False,
    ) -> StepRecord:
        pos, orn, roll, pitch, height, broken = self._attitude()
        rpy = np.full(3, np.nan) if orn is None else np.array(roll_pitch_yaw(orn))
        blowup = blowup or broken
        fell = not blowup and (
            height < self.fall_height or max(abs(roll), abs(pitch)) > self.fall_angle
        )
        pos_array = np.array(pos)
        return StepRecord(t, q, qdot, q_ref, tau, pos_array, rpy, height, bool(fell), bool(blowup))

    def close(self) -> None:
        """Release the PyBullet world."""
        self.world.close()

    def __enter__(self) -> TrotSimulation:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def simulate(
    robot: Robot,
    gains: PIDGains,
    terrain: TerrainConfig | str | None = "flat",
    seconds: float = 10.0,
    seed: int = 0,
    *,
    feedforward: str | None = None,
    trot: TrotConfig | None = None,
    skip_s: float = 1.0,
    torque_hook: TorqueHook | None = None,
    settle_s: float = 0.3,
    on_step: StepCallback | None = None,
    regeneration: bool = False,
    prepare: Callable[[TrotSimulation], None] | None = None,
) -> SimResult:
    """Trot for ``skip_s + seconds`` and measure the last ``seconds``.

    Parameters
    ----------
    robot, gains, terrain, seed, feedforward, trot, torque_hook, settle_s
        See :class:`TrotSimulation`.
    seconds : float
        Measured horizon, s (after ``settle_s`` of standing and ``skip_s`` of unmeasured gait).
    skip_s : float
        Gait time discarded before measuring (start-up transient), s.
    on_step : callable or None
        ``on_step(sim, record)`` after every gait step, skipped ones included (e.g. to render
        frames); it must not change the simulation.
    regeneration : bool
        Whether braking energy charges the battery (:class:`~toolkit.sim.energy.EnergyMeter`);
        by default it is dissipated.
    prepare : callable or None
        ``prepare(sim)`` once the simulation is built, before it settles (a scenario's
        payload, friction, torque constant and pushes: :mod:`toolkit.envs.scenario`).

    Returns
    -------
    SimResult
    """
    for name, value in (("seconds", seconds), ("skip_s", skip_s)):
        if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
            raise ToolkitInputError(f"{name} must be finite and >= 0, got {value!r}")
    sim = TrotSimulation(
        robot, gains, terrain, seed=seed, feedforward=feedforward, trot=trot,
        torque_hook=torque_hook, settle_s=settle_s,
    )  # fmt: skip
    try:
        if prepare is not None:
            prepare(sim)
        floor = _id_floor(sim.gait)
        rec = sim.reset()
        n_skip = round(skip_s / sim.dt)
        n_meas = round(seconds / sim.dt)
        meter = EnergyMeter(robot, regeneration=regeneration)
        sq_err, heights, rolls, pitches = 0.0, 0.0, [], []
        steps = 0
        done = rec.done
        k = 0
        while not done and k < n_skip + n_meas:
            rec = sim.step()
            k += 1
            done = rec.done
            if on_step is not None:
                on_step(sim, rec)
            if k <= n_skip or rec.blowup:
                continue
            meter.update(rec.tau, rec.qdot, sim.dt, float(rec.base_position[0]))
            sq_err += float(np.sum((rec.q_ref - rec.q) ** 2))
            heights += rec.height
            rolls.append(rec.rpy[0])
            pitches.append(rec.rpy[1])
            steps += 1
    finally:
        sim.close()
    s = meter.summary()
    n_joints = len(robot.joint_names)
    nan = math.nan
    commanded = float(sim.gait.config.speed)
    speed, ratio, short = speed_tracking(s.distance, steps * sim.dt, commanded)
    return SimResult(
        avg_mech_power_w=s.avg_mech_power,
        avg_elec_power_w=s.avg_elec_power,
        cot=s.cot if steps else nan,
        tracking_rmse_rad=math.sqrt(sq_err / (steps * n_joints)) if steps else nan,
        roll_pitch_var=float(np.var(rolls) + np.var(pitches)) if steps else nan,
        distance_m=s.distance,
        fell=bool(rec.fell),
        id_floor_power_w=floor,
        duration_s=steps * sim.dt,
        steps=steps,
        blowups=int(rec.blowup),
        avg_joule_power_w=s.avg_joule_power,
        cot_mech=s.cot_mech if steps else nan,
        base_height_m=heights / steps if steps else nan,
        cot_elec=s.cot_elec if steps else nan,
        battery_j_per_m=s.battery_energy_per_m if steps else nan,
        pos_mech_work_j=s.pos_mech_energy,
        avg_driver_power_w=s.avg_driver_power,
        commanded_speed_mps=commanded,
        speed_mps=speed,
        speed_ratio=ratio,
        short_distance=bool(short),
    )
