"""The runtime's decision against a straightforward reference computation, bit for bit.

:meth:`toolkit.deploy.SafeGainScheduler.decide` runs the actor through a bound onnxruntime
buffer and the gain law through its preallocated-buffer method
(:meth:`toolkit.gain_law.GainLaw.apply_into`; the latency target of issue 18). The reference
here is the plain path: ``InferenceSession.run`` on the observation with NaN read as 0 and
clipped, then :meth:`toolkit.gain_law.GainLaw.decide` and
:meth:`toolkit.gait_phase.PhaseSchedule.begin`. Every action, applied gain set and phase block
must have the same bytes, over a few hundred random observations (NaN, infinite and
out-of-clip entries among them) with fallbacks tripped on the way; and, with an ONNX actor
that gives hostile actions (NaN, infinities, huge values, -0.0), every applied gain set must be
:meth:`toolkit.gain_law.GainLaw.apply`'s. The law against its documented formulas:
``tests/test_gain_law.py``.
"""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest

from toolkit.deploy import SafeGainScheduler
from toolkit.deploy.runtime import file_sha256
from toolkit.gait_phase import PhaseSchedule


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


def _hostile_bundle(bundle: Path, dest: Path, mode: str, project: bool) -> Path:
    """A copy of ``bundle`` whose ``actor.onnx`` gives actions the trained actor cannot: per
    entry, by column ``j % 6``, the observation ``x`` itself, ``3 x``, ``1e38 x`` (huge, or
    infinite beyond 3.4), ``sqrt(x)`` (NaN for a negative ``x``), ``0.5 x`` and ``0 x``
    (``-0.0`` for a negative ``x``); its gain law in ``mode``, projection on or off."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    shutil.copytree(bundle, dest)
    m = json.loads((dest / "manifest.json").read_text())
    n_obs, n_act = int(m["observation"]["size"]), 3 * len(m["action"]["lower"])
    w = np.zeros((n_obs, n_act), np.float32)
    w[np.arange(n_act) % n_obs, np.arange(n_act)] = 1.0  # action j reads observation j
    kind = np.arange(n_act) % 6
    scale = np.array([1.0, 3.0, 1e38, 1.0, 0.5, 0.0], np.float32)[kind]
    init = [numpy_helper.from_array(v, name) for v, name in
            ((w, "W"), (scale, "scale"), (kind == 3, "use_sqrt"))]  # fmt: skip
    nodes = [
        helper.make_node("MatMul", ["obs", "W"], ["x"]),
        helper.make_node("Mul", ["x", "scale"], ["lin"]),
        helper.make_node("Sqrt", ["x"], ["root"]),
        helper.make_node("Where", ["use_sqrt", "root", "lin"], ["action"]),
    ]
    graph = helper.make_graph(
        nodes, "hostile", [helper.make_tensor_value_info("obs", TensorProto.FLOAT,
                                                         ["batch", n_obs])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", n_act])], init,
    )  # fmt: skip
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    (dest / "actor.onnx").write_bytes(model.SerializeToString())
    m["files"]["actor.onnx"]["sha256"] = file_sha256(dest / "actor.onnx")
    m["action"]["mode"], m["action"]["project"] = mode, project
    (dest / "manifest.json").write_text(json.dumps(m))
    return dest


@pytest.mark.parametrize(
    ("mode", "project"),
    [("delta", True), ("delta", False), ("absolute", True), ("absolute", False)],
)
def test_decide_on_hostile_actions_is_the_law(paper_bundle: Path, tmp_path, mode, project) -> None:
    """The runtime's law step on actions beyond [-1, 1], huge, NaN, infinite and -0.0, from a
    real ONNX actor: GainLaw.apply's applied gains on the same action, bit for bit."""
    bundle = _hostile_bundle(paper_bundle, tmp_path / "b", mode, project)
    sched = SafeGainScheduler(bundle)
    law = sched.law
    assert (law.mode, law.project_gains) == (mode, project)
    obs = _observations(200, sched.obs_size, float(sched.manifest["observation"]["clip"]), 11)
    sched.reset()
    actions = []
    for o in obs:
        current = sched.gains
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # silent on any action (no overflow in a check)
            got = sched.decide(o)
        action = sched.last_action
        assert _same(got, law.apply(current, action)[1])
        sched.end_decision(0.0)  # no trip: every decision reads its action
        actions.append(action)
    a = np.array(actions)
    assert np.isnan(a).any() and np.isposinf(a).any() and np.isneginf(a).any()
    assert (np.abs(a[np.isfinite(a)]) > 1e30).any() and (np.signbit(a) & (a == 0)).any()
    assert ((np.abs(a) > 1) & np.isfinite(a) & (np.abs(a) < 10)).any()
    assert not sched.fallback_active
