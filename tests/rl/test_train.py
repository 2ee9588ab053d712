"""Training on the real Solo12 env: smoke run, save/load round trip, kill and resume."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from stable_baselines3 import SAC

from toolkit.rl.checkpoint import list_checkpoints, load_latest
from toolkit.rl.config import config_to_dict
from toolkit.rl.train import load_run_config, train

REPO = Path(__file__).resolve().parents[2]


def test_smoke_training_writes_policy_curve_and_checkpoints(trained_run):
    _, res = trained_run
    assert res.steps == 300 and res.start_step == 0
    assert res.gain_violations == 0
    meta = json.loads(res.policy_path.with_suffix(".json").read_text())
    assert meta["setting"] == {"feedforward": None}
    assert meta["steps"] == 300 and meta["algo"] == "sac"
    assert meta["gains_checked"] >= 300  # the guard saw every step's gains
    with open(res.run_dir / "episodes.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) >= 5  # 50-step episodes
    assert all(float(r["avg_mech_power_w"]) > 0 for r in rows)
    # 2 flat episodes without a fall climb the curriculum to level 1 (max_level 1).
    assert meta["curriculum"]["level"] == 1
    assert {r["terrain_level"] for r in rows} >= {"0", "1"}
    assert [c.step for c in list_checkpoints(res.run_dir)] == [200, 300]  # keep_last 2
    assert (res.run_dir / "logs" / "progress.csv").is_file()
    assert any(p.name.startswith("events.out.tfevents") for p in (res.run_dir / "logs").iterdir())


def test_save_load_round_trip_same_deterministic_actions(trained_run, tmp_path):
    _, res = trained_run
    model = SAC.load(res.policy_path, device="cpu")
    shape = (16, *model.observation_space.shape)
    obs = np.random.default_rng(0).uniform(-1, 1, shape).astype(np.float32)
    a1, _ = model.predict(obs, deterministic=True)
    model.save(tmp_path / "again.zip")
    a2, _ = SAC.load(tmp_path / "again.zip", device="cpu").predict(obs, deterministic=True)
    # The final checkpoint was saved from the same in-memory model at the same step.
    ckpt = load_latest(res.run_dir)
    a3, _ = SAC.load(ckpt.model_path, device="cpu").predict(obs, deterministic=True)
    np.testing.assert_array_equal(a1, a2)
    np.testing.assert_array_equal(a1, a3)
    assert np.ptp(a1) > 0  # not a constant policy


#: Run in a subprocess: train, and SIGKILL the process itself inside the checkpoint at
#: ``sys.argv[3]`` steps, after the model and replay-buffer temps are written and before they
#: are moved into the checkpoint (a kill at the worst moment, at a known step: no timing).
_KILLED_TRAINING = """
import os, signal, sys
import toolkit.rl.train as t
from toolkit.rl.config import load_config

real, kill_at = t.write_checkpoint, int(sys.argv[3])

def write_or_die(run, step, files, state, **kw):
    if step >= kill_at:
        os.kill(os.getpid(), signal.SIGKILL)
    return real(run, step, files, state, **kw)

t.write_checkpoint = write_or_die
t.train(load_config(sys.argv[1]), sys.argv[2])
"""


def test_resume_after_kill_continues_step_count(tmp_path, tiny_config):
    run = tmp_path / "run"
    cfg = tiny_config(steps=400)
    cfg_path = tmp_path / "cfg.toml"
    cfg_path.write_text(_toml(config_to_dict(cfg)))
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.run(
        [sys.executable, "-c", _KILLED_TRAINING, str(cfg_path), str(run), "300"],
        cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        timeout=1800,  # a safety cap only: the process kills itself at step 300
    )  # fmt: skip
    assert proc.returncode == -signal.SIGKILL, proc.stderr.decode()[-2000:]
    assert [c.step for c in list_checkpoints(run)] == [100, 200]
    left = sorted(p.suffix for p in run.iterdir() if p.name.startswith(".tmp-"))
    assert left == [".pkl", ".zip"], left  # the model and buffer temps the kill left
    (run / "tmpold.zip").write_bytes(b"a temp of an older version")
    progress_rows = (run / "logs" / "progress.csv").read_text().splitlines()
    assert len(progress_rows) > 1
    resumed = load_run_config(run)
    res = train(resumed.__class__(**{**resumed.__dict__, "steps": 300}), run, resume=True)
    assert res.start_step == 200 and res.steps == 300
    assert not [p.name for p in run.iterdir() if p.name.startswith((".tmp-", "tmp"))]
    # progress.csv continues: the rows logged before the kill are still there, in front.
    after = (run / "logs" / "progress.csv").read_text().splitlines()
    assert after[1 : len(progress_rows)] == progress_rows[1:]
    assert len(after) > len(progress_rows)
    with open(run / "episodes.csv", newline="") as fh:
        steps = [int(r["step"]) for r in csv.DictReader(fh)]
    assert steps == sorted(steps) and len(steps) == len(set(steps))  # no duplicate episodes
    assert steps[-1] > 200
    # The final pair: the zip loads and its sidecar describes it.
    meta = json.loads((run / "policy.json").read_text())
    assert meta["steps"] == 300 and meta["resumed_from_step"] == 200
    assert SAC.load(run / "policy.zip", device="cpu").num_timesteps == 300


def test_resume_falls_back_over_a_corrupt_checkpoint(trained_run, tmp_path):
    import shutil

    _, res = trained_run
    run = tmp_path / "copy"
    shutil.copytree(res.run_dir, run)
    newest = list_checkpoints(run)[-1]
    (newest.path / "model.zip").write_bytes(b"\0" * 10)
    cfg = load_run_config(run)
    with pytest.warns(UserWarning, match="corrupt"):
        out = train(cfg.__class__(**{**cfg.__dict__, "steps": 250}), run, resume=True)
    assert out.start_step == 200  # the previous checkpoint
    # Pruning (keep_last 2) keeps the valid checkpoints; the refused one is set aside, not
    # counted, and not resumed again.
    assert [c.step for c in list_checkpoints(run)] == [200, 250]
    assert (run / "checkpoints" / f"refused-{newest.path.name}").is_dir()
    assert load_latest(run).step == 250


def test_resume_restores_replay_buffer_curriculum_and_guard(trained_run):
    """What a checkpoint holds comes back: the buffer's transitions, the terrain level and the
    guard's counts (not only the step count)."""
    from stable_baselines3.common.save_util import load_from_pkl

    from toolkit.rl.train import (
        TrainingSetup,
        _curriculum,
        _model,
        _resume_checkpoint,
        make_vec_env,
    )

    cfg, res = trained_run
    setup = TrainingSetup.build(cfg)
    curriculum, guard = _curriculum(setup), setup.gain_guard()
    assert curriculum.level == 0 and guard.checked == 0  # fresh
    ckpt = _resume_checkpoint(setup, res.run_dir, curriculum, guard)
    assert ckpt.step == 300
    assert ckpt.state["curriculum"]["level"] == 1  # the smoke run climbed to level 1
    assert curriculum.state() == ckpt.state["curriculum"]
    assert guard.state() == ckpt.state["guard"] and guard.checked >= 300
    vec = make_vec_env(cfg, curriculum.level)
    try:
        model = _model(cfg, vec, ckpt)
    finally:
        vec.close()
    saved = load_from_pkl(ckpt.replay_buffer_path)
    assert model.replay_buffer.size() == saved.size() == 300  # buffer 2000 > 300 steps
    np.testing.assert_array_equal(model.replay_buffer.observations, saved.observations)
    np.testing.assert_array_equal(model.replay_buffer.actions, saved.actions)
    assert model.num_timesteps == 300


def test_resume_refuses_a_changed_config(trained_run, tmp_path):
    """A checkpoint of another configuration (its hash) is refused, never resumed silently."""
    import dataclasses
    import shutil

    from toolkit.rl.checkpoint import CheckpointError

    cfg, res = trained_run
    run = tmp_path / "copy"
    shutil.copytree(res.run_dir, run)
    other = dataclasses.replace(
        cfg, learning=dataclasses.replace(cfg.learning, learning_rate=1e-3), steps=400
    )
    with (
        pytest.warns(UserWarning, match="mismatched config_hash"),
        pytest.raises(CheckpointError, match=r"no usable checkpoint.*mismatched config_hash"),
    ):
        train(other, run, resume=True)
    assert [c.step for c in list_checkpoints(run)] == [200, 300]  # nothing set aside or lost


def _toml(d: dict, prefix: str = "") -> str:
    lines, tables = [], []
    for k, v in d.items():
        if isinstance(v, dict):
            tables.append((k, v))
        elif v is not None:
            lines.append(f"{k} = {json.dumps(list(v) if isinstance(v, tuple) else v)}")
    out = ("[" + prefix + "]\n" if prefix else "") + "\n".join(lines) + "\n"
    for k, v in tables:
        out += _toml(v, f"{prefix}.{k}" if prefix else k)
    return out


def test_checkpoints_record_the_gain_set_and_resume_refuses_another(trained_run):
    from toolkit.rl.checkpoint import Checkpoint, CheckpointError
    from toolkit.rl.train import TrainingSetup, _check_gain_set_unchanged

    cfg, res = trained_run
    ckpt = load_latest(res.run_dir)
    setup = TrainingSetup.build(cfg)
    sha = setup.gain_set_sha256
    assert sha and ckpt.state["gain_set_sha256"] == sha
    assert (
        setup.gain_set_record.as_dict()
        == json.loads(res.policy_path.with_suffix(".json").read_text())["gain_set"]
    )
    _check_gain_set_unchanged(ckpt, setup)  # same file: accepted silently
    # A re-certified gain set (another file content) under the same path is refused.
    changed = Checkpoint(ckpt.step, ckpt.path, {**ckpt.state, "gain_set_sha256": "0" * 64})
    with pytest.raises(CheckpointError, match="another gain set than the current"):
        _check_gain_set_unchanged(changed, setup)
    # Checkpoints written before the hash was recorded resume with a warning.
    old = dict(ckpt.state)
    old.pop("gain_set_sha256")
    with pytest.warns(UserWarning, match="predates gain-set hashing"):
        _check_gain_set_unchanged(Checkpoint(ckpt.step, ckpt.path, old), setup)


def test_ship_policy_of_the_smoke_run_writes_the_bundle(trained_run, tmp_path):
    # Shipping a run's policy.zip (export_policy's job before ONNX bundles): the sidecar and the
    # run's curve (episodes.csv, no policy.csv beside the zip) byte for byte, an ONNX actor that
    # acts as the zip does, and the run's zip left as it was (resuming needs it).
    from toolkit.deploy.policy import OnnxPolicy
    from toolkit.deploy.ship import PARITY_TOLERANCE, ship_policy

    _, res = trained_run
    zip_bytes = res.policy_path.read_bytes()
    out = tmp_path / "ship" / "sac_x"
    out.parent.mkdir()
    manifest = ship_policy(res.policy_path, out, decisions=10)
    assert sorted(p.name for p in out.iterdir()) == [
        "actor.onnx", "manifest.json", "sac_x.csv", "sac_x.json",
    ]  # fmt: skip
    assert (out / "sac_x.json").read_bytes() == res.policy_path.with_suffix(".json").read_bytes()
    assert (out / "sac_x.csv").read_bytes() == (res.run_dir / "episodes.csv").read_bytes()
    assert json.loads((out / "manifest.json").read_text()) == manifest
    assert manifest["policy"]["steps"] == 300 and manifest["policy"]["algo"] == "sac"
    assert manifest["parity"]["observations"] >= 10
    assert manifest["parity"]["max_abs_error"] <= PARITY_TOLERANCE
    assert res.policy_path.read_bytes() == zip_bytes
    model = SAC.load(res.policy_path, device="cpu")
    obs = np.random.default_rng(1).uniform(-1, 1, (8, *model.observation_space.shape))
    want, _ = model.predict(obs.astype(np.float32), deterministic=True)
    got, _ = OnnxPolicy(out / "actor.onnx").predict(obs.astype(np.float32), deterministic=True)
    np.testing.assert_allclose(got, want, atol=PARITY_TOLERANCE)
