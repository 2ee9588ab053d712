"""Stability index, stability monitor and the fallback hold, alone and inside the real env."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from toolkit.envs import Solo12GainTuningEnv
from toolkit.envs.monitor import Fallback, StabilityIndex, StabilityMonitor


def test_stability_index_known_values() -> None:
    idx = StabilityIndex(window=2, rp_scale=0.01, com_scale=0.05)
    roll, pitch = np.array([0.1, -0.1]), np.array([0.0, 0.2])
    s = idx.update(roll, pitch, height_dev=0.02)
    var = roll.var() + pitch.var()  # 0.01 + 0.01
    assert_allclose(idx.variance, var, rtol=1e-12)
    assert_allclose(s, math.exp(-var / 0.01 - (0.02 / 0.05) ** 2), rtol=1e-12)
    # The window holds the last two decisions: the variance pools their samples.
    idx.update(np.array([0.3]), np.array([0.3]), height_dev=0.0)
    r2, p2 = np.array([0.1, -0.1, 0.3]), np.array([0.0, 0.2, 0.3])
    assert_allclose(idx.variance, r2.var() + p2.var(), rtol=1e-12)
    # A third decision drops the first one.
    s = idx.update(np.array([0.3]), np.array([0.3]), height_dev=0.0)
    assert_allclose(idx.variance, 0.0, atol=1e-15)
    assert_allclose(s, 1.0, rtol=1e-12)


def test_stability_index_edge_cases() -> None:
    idx = StabilityIndex(window=3, rp_scale=0.01, com_scale=0.05)
    assert idx.update(np.zeros(0), np.zeros(0), height_dev=0.0) == 1.0  # nothing seen yet
    # A non-finite height deviation counts as a huge one: S underflows to 0, stays finite.
    assert idx.update(np.zeros(4), np.zeros(4), height_dev=math.nan) == 0.0
    idx.reset()
    assert idx.variance == 0.0 and idx.update(np.zeros(2), np.zeros(2), 0.0) == 1.0


def test_monitor_thresholds_and_nan_trip() -> None:
    mon = StabilityMonitor(angle=0.35, height=0.13, tracking_rad=0.5)
    assert not mon.tripped(roll=0.35, pitch=-0.35, height=0.13)  # limits are inclusive
    assert mon.tripped(roll=0.0, pitch=-0.36, height=0.2)
    assert mon.tripped(roll=0.0, pitch=0.0, height=0.12)
    assert mon.tripped(roll=math.nan, pitch=0.0, height=0.2)
    assert not mon.tracking_tripped(0.5) and mon.tracking_tripped(0.51)
    assert mon.tracking_tripped(math.nan)


def test_fallback_hold_counts_and_restarts() -> None:
    fb = Fallback(hold_decisions=3)
    assert not fb.active and fb.count == 0
    assert fb.trigger() and fb.active and fb.count == 1
    fb.tick()
    assert not fb.trigger() and fb.remaining == 3 and fb.count == 1  # restart, not a new one
    for _ in range(3):
        assert fb.active
        fb.tick()
    assert not fb.active and fb.remaining == 0
    fb.tick()
    assert fb.remaining == 0
    assert fb.trigger() and fb.count == 2
    fb.reset()
    assert (fb.active, fb.count) == (False, 0)
    assert Fallback(0).hold_decisions == 1


@pytest.fixture(scope="module")
def tripping_env():
    """The real env with a tracking limit every decision breaks and a 5-decision hold."""
    env = Solo12GainTuningEnv(monitor_tracking_rad=1e-9, fallback_hold_s=0.1)
    assert env.fallback.hold_decisions == 5
    yield env
    env.close()


def test_env_fallback_holds_then_releases(tripping_env) -> None:
    """The hold ends after ``fallback_hold_s``: the env ticks the fallback every decision that
    did not trip (a hold that never ended would keep ``info["fallback"]`` true)."""
    env = tripping_env
    env.reset(seed=0)
    nominal = env.action_map.project(env.action_map.nominal)
    seen, counts = [], []
    rng = np.random.default_rng(0)
    for _ in range(13):
        action = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        _, _, term, _, info = env.step(action)
        assert not term
        seen.append(info["fallback"])
        counts.append(info["fallback_count"])
        if info["fallback"]:  # actions are ignored while the nominal gains are held
            np.testing.assert_array_equal(info["gains"], nominal)
    # decision 1 trips; it and the next 4 hold; the 6th ends the hold; the 7th trips again.
    hold = [True] * 5 + [False]
    assert seen == hold + hold + [True]
    assert counts == [1] * 6 + [2] * 6 + [3]
    assert info["episode_metrics"]["fallbacks"] == 3


def test_env_without_fallback_never_holds() -> None:
    env = Solo12GainTuningEnv(fallback=False, monitor_tracking_rad=1e-9)
    env.reset(seed=0)
    for _ in range(3):
        _, _, _, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        assert not info["fallback"]
    assert info["fallback_count"] == 0
    env.close()
