"""Tests of toolkit.sim.runner: the fixed-gain trot and its guards."""

from __future__ import annotations

import math

import numpy as np
import pytest

from toolkit.errors import ToolkitInputError
from toolkit.gait import TrotGait
from toolkit.pid import PIDGains
from toolkit.sim import SimResult, StepLog, TrotSimulation, id_floor_power, simulate

KEYS = {
    "avg_mech_power_w",
    "avg_elec_power_w",
    "cot",
    "tracking_rmse_rad",
    "roll_pitch_var",
    "distance_m",
    "fell",
    "id_floor_power_w",
    "duration_s",
    "steps",
    "blowups",
}
HAND = PIDGains(3.0, 0.0, 0.3)


def test_hand_gain_trot_walks_on_flat_ground(solo12) -> None:
    res = simulate(solo12, HAND, "flat", seconds=2.0, seed=0, skip_s=1.0)
    assert isinstance(res, SimResult)
    d = res.as_dict()
    assert KEYS <= set(d)
    assert not res.fell and res.blowups == 0
    assert res.steps == 2000 and res.duration_s == pytest.approx(2.0)
    # Prototype: pure PD sags and tracks at about 0.137 rad but walks forward.
    assert 0.05 < res.distance_m < 0.5
    assert 0.05 < res.tracking_rmse_rad < 0.25
    assert 0.5 < res.avg_mech_power_w < 20.0
    assert res.avg_elec_power_w > 0 and math.isfinite(res.cot) and res.cot > 0
    assert res.base_height_m > 0.15
    assert 1.0 < res.id_floor_power_w < 3.0


def test_static_feedforward_tracks_better(solo12) -> None:
    res = simulate(solo12, HAND, "flat", seconds=1.0, skip_s=0.5, feedforward="static")
    assert not res.fell
    assert res.tracking_rmse_rad < 0.03
    with pytest.raises(ToolkitInputError, match="feedforward"):
        simulate(solo12, HAND, "flat", seconds=0.1, feedforward="magic")


def test_hand_gain_trot_on_rough_ground(solo12) -> None:
    res = simulate(solo12, HAND, "rough:1", seconds=1.0, seed=1, skip_s=0.5)
    assert not res.fell and res.blowups == 0 and res.distance_m > 0.02


def test_nan_torque_ends_cleanly(solo12) -> None:
    def inject(t: float, tau: np.ndarray) -> np.ndarray:
        return tau * np.nan if t >= 0.2 else tau

    res = simulate(solo12, HAND, "flat", seconds=1.0, skip_s=0.0, torque_hook=inject)
    assert res.blowups == 1 and not res.fell
    assert res.steps == pytest.approx(200, abs=1)
    assert math.isfinite(res.avg_mech_power_w)


def test_exploding_state_is_flagged(solo12) -> None:
    with TrotSimulation(solo12, HAND, "flat") as sim:
        sim.reset()
        for jid in sim.world.joint_ids:
            sim.world.client.resetJointState(sim.world.body, jid, 0.0, 5000.0)
        rec = sim.step()
        assert rec.blowup and rec.done


def test_fall_detected(solo12) -> None:
    """With almost no stiffness the robot collapses and the run ends as a fall."""
    res = simulate(solo12, PIDGains(0.01, 0.0, 0.0), "flat", seconds=3.0, skip_s=0.0)
    assert res.fell and res.blowups == 0 and res.steps < 3000


def test_id_floor_power_positive(solo12) -> None:
    floor = id_floor_power(TrotGait(solo12))
    assert 1.0 < floor < 3.0


def test_bad_horizon(solo12) -> None:
    with pytest.raises(ToolkitInputError, match="seconds"):
        simulate(solo12, HAND, "flat", seconds=-1.0)


def test_on_step_callback_sees_every_gait_step(solo12) -> None:
    seen = []
    res = simulate(
        solo12, HAND, "flat", seconds=0.1, skip_s=0.05, on_step=lambda sim, rec: seen.append(rec.t)
    )
    assert len(seen) == 150 and res.steps == 100
    assert seen[0] == pytest.approx(0.0) and seen[-1] == pytest.approx(0.149)


def _step_log(sim: TrotSimulation, n: int) -> tuple[list[tuple], bool, bool]:
    """What TrotSimulation.run logs, from step() records: rows, fell, blowup."""
    rows = []
    for _ in range(n):
        rec = sim.step()
        if rec.blowup:
            return rows, False, True
        e = rec.q_ref - rec.q
        rows.append((rec.tau, rec.qdot, e @ e, rec.rpy[0], rec.rpy[1], rec.height))
        if rec.fell:
            return rows, True, False
    return rows, False, False


@pytest.mark.parametrize(
    ("gains", "terrain", "feedforward", "hook"),
    [
        (PIDGains(3.0, 2.0, 0.3), "flat", None, None),
        (HAND, "rough:2", "id", "push"),
        (HAND, "flat", None, "nan"),  # a NaN torque at 0.2 s: a blow-up ends the run
        (PIDGains(0.01, 0.0, 0.0), "flat", None, None),  # collapses: a fall ends the run
    ],
)
def test_run_logs_what_step_records(solo12, gains, terrain, feedforward, hook) -> None:
    """The block path gives the same floats as step() (references, PID, guards, hook)."""

    hooks = {
        "push": lambda t, tau: tau + 0.5 * math.sin(40.0 * t),
        "nan": lambda t, tau: tau * np.nan if t >= 0.2 else tau,
    }
    kw = {"seed": 1, "feedforward": feedforward, "torque_hook": hooks.get(hook)}
    a = TrotSimulation(solo12, gains, terrain, **kw)
    b = TrotSimulation(solo12, gains, terrain, **kw)
    with a, b:
        a.reset()
        b.reset()
        log, seen = StepLog(12), []
        ended = False
        for _ in range(60):
            rows, fell, blowup = _step_log(a, 25)
            seen.clear()
            never = lambda *rph: seen.append(rph) or False  # noqa: E731
            assert b.run(25, log, trip=never) == (fell, blowup)
            assert log.count == len(rows) and a.t == b.t
            for i, (tau, qdot, err2, roll, pitch, height) in enumerate(rows):
                assert np.array_equal(log.tau[i], tau) and np.array_equal(log.qdot[i], qdot)
                assert log.err2[i] == err2 and tuple(log.rp[i]) == (roll, pitch)
                assert log.height[i] == height
            assert seen == [row[3:6] for row in rows[: len(rows) - fell]]
            ended = fell or blowup
            if ended:
                break
        assert np.array_equal(a.world.joint_states()[0], b.world.joint_states()[0])
    assert ended == (gains.kp == 0.01 or hook == "nan")


def test_run_trips_once(solo12) -> None:
    """``trip`` is asked after each step until it answers true, then ``on_trip`` runs once."""
    asked, tripped = [], []
    with TrotSimulation(solo12, HAND, "flat") as sim:
        sim.reset()
        log = StepLog(12)
        sim.run(20, log, trip=lambda *rph: asked.append(rph) or len(asked) == 5,
                on_trip=lambda: tripped.append(log))  # fmt: skip
    assert len(asked) == 5 and len(tripped) == 1 and log.count == 20


def test_set_trot_in_a_used_world_runs_as_a_fresh_simulation_of_that_trot(solo12) -> None:
    """The gain-tuning env keeps a flat world across episodes of different speeds: the
    episode after ``set_trot`` must be the one a fresh simulation of that trot runs."""
    from toolkit.gait import TrotConfig

    slow, fast = TrotConfig(speed=0.15), TrotConfig(speed=0.3)
    kw = {"settle_s": 0.05, "feedforward": "static"}
    used = TrotSimulation(solo12, HAND, "flat", trot=slow, **kw)
    fresh = TrotSimulation(solo12, HAND, "flat", trot=fast, **kw)
    try:
        used.reset()
        used.run(100, StepLog(12))  # an episode at the old speed first
        used.set_trot(fast)
        assert used.gait is fresh.gait  # the shared table of that trot
        logs = []
        for sim in (used, fresh):
            sim.reset()
            log = StepLog(12)
            sim.run(100, log)
            logs.append(log)
        assert logs[0].count == 100
        for name in ("tau", "qdot", "err2", "rp", "height"):
            assert np.array_equal(getattr(logs[0], name), getattr(logs[1], name)), name
        assert np.array_equal(used.feedforward.torques, fresh.feedforward.torques)
    finally:
        used.close()
        fresh.close()


@pytest.mark.parametrize(
    ("kw", "physics_steps"),
    [
        ({}, 300),  # settles standing: all 0.3 s
        ({"fall_height": 0.3}, 1),  # "falls" at once: the settling stops after one step
        ({"torque_hook": lambda t, tau: tau * math.nan}, 0),  # blows up before any step
    ],
)
def test_reset_settles_as_stepping_at_time_zero_would(solo12, kw, physics_steps) -> None:
    """The settling loop (reference looked up once, one record) ends where, and as, the
    step-by-step loop of ``_step(0.0)`` does."""
    fast = TrotSimulation(solo12, HAND, "flat", feedforward="static", **kw)
    slow = TrotSimulation(solo12, HAND, "flat", feedforward="static", **kw)
    try:
        got = fast.reset()
        slow.world.reset(slow.gait.configuration(0.0))
        slow.pid.reset(slow.world.joint_states()[0])
        for _ in range(round(slow.settle_s / slow.dt)):
            want = slow._step(0.0)
            if want.done:
                break
        assert fast.world.steps == slow.world.steps == physics_steps
        assert (got.fell, got.blowup) == (want.fell, want.blowup)
        for name in ("q", "qdot", "q_ref", "tau", "base_position", "rpy"):
            assert np.array_equal(getattr(got, name), getattr(want, name), equal_nan=True), name
        assert np.array_equal(fast.pid.integral, slow.pid.integral)
    finally:
        fast.close()
        slow.close()
