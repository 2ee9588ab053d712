"""Checkpoints: atomic directories, pruning, corrupt or mismatched ones refused with fallback."""

from __future__ import annotations

import json

import pytest

from toolkit.rl.checkpoint import (
    CheckpointError,
    list_checkpoints,
    load_latest,
    verify_checkpoint,
    write_checkpoint,
)

FILES = {"model.zip": b"model-bytes", "replay_buffer.pkl": b"buffer"}


def _write(run, step, algo="sac", keep=5):
    return write_checkpoint(run, step, FILES, {"algo": algo, "curriculum": {}}, keep_last=keep)


def test_write_keeps_only_the_last_k_and_leaves_no_temporaries(tmp_path):
    for step in (10, 20, 30, 40):
        _write(tmp_path, step, keep=2)
    assert [c.step for c in list_checkpoints(tmp_path)] == [30, 40]
    leftovers = [p.name for p in (tmp_path / "checkpoints").iterdir() if p.name.startswith(".")]
    assert leftovers == []
    ckpt = verify_checkpoint(tmp_path / "checkpoints" / "step_000000040", {"algo": "sac"})
    assert ckpt.state["step"] == 40
    assert ckpt.model_path.read_bytes() == b"model-bytes"


def test_corrupt_checkpoint_refused_and_falls_back(tmp_path):
    _write(tmp_path, 100)
    newest = _write(tmp_path, 200)
    newest.model_path.write_bytes(b"model-bytez")  # same size, different content
    with pytest.raises(CheckpointError, match=r"step_000000200: file model.zip is corrupt"):
        verify_checkpoint(newest.path)
    with pytest.warns(UserWarning, match=r"refused checkpoint step_000000200.*corrupt"):
        ckpt = load_latest(tmp_path, {"algo": "sac"})
    assert ckpt.step == 100


def test_truncated_manifest_and_missing_file_refused(tmp_path):
    a = _write(tmp_path, 1)
    (a.path / "manifest.json").write_text("{not json")
    with pytest.raises(CheckpointError, match="unreadable manifest"):
        verify_checkpoint(a.path)
    b = _write(tmp_path, 2)
    (b.path / "replay_buffer.pkl").unlink()
    with pytest.raises(CheckpointError, match=r"replay_buffer\.pkl is missing"):
        verify_checkpoint(b.path)
    with pytest.warns(UserWarning), pytest.raises(CheckpointError, match="no usable checkpoint"):
        load_latest(tmp_path)


def test_mismatched_checkpoint_refused(tmp_path):
    _write(tmp_path, 5, algo="ddpg")
    with pytest.warns(UserWarning), pytest.raises(CheckpointError, match="mismatched algo"):
        load_latest(tmp_path, {"algo": "sac"})
    state = json.loads((tmp_path / "checkpoints" / "step_000000005" / "state.json").read_text())
    assert state["algo"] == "ddpg"


def test_no_checkpoint_at_all(tmp_path):
    with pytest.raises(CheckpointError, match="none written yet"):
        load_latest(tmp_path)
