"""The runtime's decision against a straightforward reference computation, bit for bit.

:meth:`toolkit.deploy.SafeGainScheduler.decide` runs the actor through a bound onnxruntime
buffer and the gain law through preallocated arrays (the latency target of issue 18). The
reference here is the plain path: ``InferenceSession.run`` on the observation with NaN read as
0 and clipped, then :meth:`toolkit.gain_law.GainLaw.decide` and
:meth:`toolkit.gain_law.PhaseSchedule.begin`. Every action, applied gain set and phase block
must have the same bytes, over a few hundred random observations (NaN, infinite and
out-of-clip entries among them) with fallbacks tripped on the way.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest

from toolkit.deploy import SafeGainScheduler
from toolkit.gain_law import PhaseSchedule


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Same dtype, shape and bytes (``-0.0`` and ``0.0`` differ, NaN payloads count)."""
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def _observations(n: int, size: int, clip: float, seed: int) -> np.ndarray:
    """Random observations over twice the clip range, some NaN and infinite entries."""
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-2.0 * clip, 2.0 * clip, (n, size))
    obs[rng.random((n, size)) < 0.02] = np.nan
    obs[rng.random((n, size)) < 0.01] = np.inf
    obs[rng.random((n, size)) < 0.01] = -np.inf
    return obs


def _mode_bundle(bundle: Path, dest: Path, mode: str) -> Path:
    """A copy of ``bundle`` whose gain law runs in ``mode`` (the manifest is not hashed)."""
    shutil.copytree(bundle, dest)
    m = json.loads((dest / "manifest.json").read_text())
    m["action"]["mode"] = mode
    (dest / "manifest.json").write_text(json.dumps(m))
    return dest


@pytest.mark.parametrize("mode", ["delta", "absolute"])
def test_decide_matches_the_reference_bit_for_bit(paper_bundle: Path, tmp_path, mode) -> None:
    """300 decisions, each checked against the plain path on a reference state that follows
    the same fallback: actions, applied gains, the gains after a trip and the phase blocks."""
    bundle = paper_bundle if mode == "delta" else _mode_bundle(paper_bundle, tmp_path / "b", mode)
    sched = SafeGainScheduler(bundle)
    law, m = sched.law, sched.manifest
    assert law.mode == mode
    session = ort.InferenceSession(str(bundle / "actor.onnx"), providers=["CPUExecutionProvider"])
    in_name, out_name = session.get_inputs()[0].name, session.get_outputs()[0].name
    ph = m["phase_schedule"]
    ref_schedule = PhaseSchedule(sched.schedule.clock, None if ph["min_samples"] is None else
                                 tuple(ph["min_samples"]))  # fmt: skip
    clip = float(m["observation"]["clip"])
    obs = _observations(300, sched.obs_size, clip, seed=7 if mode == "delta" else 8)
    ref_gains = sched.reset()  # joint gains; the group gains are the initial ones
    ref_gains = sched.gains
    ref_schedule.reset(0.0, standing=ph["standing_reset"])
    n, fallbacks, moved, free = sched.samples_per_decision, 0, 0, 0
    for k, o in enumerate(obs):
        x = np.asarray(o, dtype=np.float32).reshape(1, -1)
        x = np.clip(np.where(np.isnan(x), np.float32(0.0), x), -clip, clip).astype(np.float32)
        want_action = session.run([out_name], {in_name: x})[0][0]
        held = sched.fallback_active
        t = sched.t
        got = sched.decide(o)
        assert _same(sched.last_action, want_action)
        _, want = law.decide(ref_gains, want_action, fallback_active=held)
        assert _same(got, want)
        free += not held
        moved += not held and not _same(got, ref_gains)
        assert _same(sched.schedule.phases, ref_schedule.begin(t, sched.dt, n))
        ref_gains = want
        if k % 75 == 5:  # a tipped base at sample 3: the fallback gains from sample 4 on
            assert sched.observe_sample(3, 1.0, 0.0, 0.3) == (not held)
            fallbacks += not held
        ref_schedule.commit(n)
        sched.end_decision(0.0)
        if sched.fallback_active and not held:
            ref_gains = law.fallback_gains()
        assert _same(sched.gains, ref_gains)
    assert fallbacks == 4 and sched.fallback.count == fallbacks
    # The actions move the gains: not a comparison of held values.
    assert free >= 150 and moved >= 0.9 * free


def test_apply_matches_the_law_on_any_action(paper_bundle: Path) -> None:
    """The law step alone on actions the actor cannot give (beyond [-1, 1], NaN, infinite,
    exactly zero and negative zero): the law's own result, bit for bit."""
    sched = SafeGainScheduler(paper_bundle)
    sched.reset()
    law = sched.law
    rng = np.random.default_rng(3)
    current = sched.gains
    special = np.array([np.nan, np.inf, -np.inf, 0.0, -0.0, 1.0, -1.0, 1e30, 3e38], np.float32)
    for k in range(300):
        action = rng.uniform(-3.0, 3.0, law.action_size).astype(np.float32)
        if k % 3 == 0:
            action[rng.integers(0, law.action_size, 4)] = rng.choice(special, 4)
        sched._gains = current
        with np.errstate(over="ignore", invalid="ignore"):  # the sum checked: inf, NaN
            got = sched._apply(action)
        assert _same(got, law.apply(current, action)[1])
        current = got
