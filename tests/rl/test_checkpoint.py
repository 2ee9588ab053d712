"""Checkpoints: atomic directories, pruning, corrupt or mismatched ones refused with fallback."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from toolkit.rl.checkpoint import (
    CheckpointError,
    clean_temp_files,
    list_checkpoints,
    load_latest,
    set_aside_refused,
    verify_checkpoint,
    write_checkpoint,
    write_policy_pair,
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


def test_policy_pair_written_together_and_a_failed_save_keeps_the_old_pair(tmp_path):
    zip_path = tmp_path / "policy.zip"
    write_policy_pair(zip_path, lambda p: p.write_bytes(b"zip-1"), '{"steps": 1}')
    assert zip_path.read_bytes() == b"zip-1"
    assert json.loads((tmp_path / "policy.json").read_text()) == {"steps": 1}

    def killed_mid_save(p):  # a partial zip, then the save dies
        p.write_bytes(b"zi")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_policy_pair(zip_path, killed_mid_save, '{"steps": 2}')
    assert zip_path.read_bytes() == b"zip-1"  # the old pair, untouched
    assert json.loads((tmp_path / "policy.json").read_text()) == {"steps": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["policy.json", "policy.zip"]
    write_policy_pair(zip_path, lambda p: p.write_bytes(b"zip-3"), '{"steps": 3}')
    assert zip_path.read_bytes() == b"zip-3"
    assert json.loads((tmp_path / "policy.json").read_text()) == {"steps": 3}


def test_policy_pair_never_shows_a_new_zip_beside_old_metadata(tmp_path, monkeypatch):
    """Between the two renames the old sidecar is already gone: a reader sees the new zip
    alone (refused: no metadata), never the new zip described by the old json."""
    zip_path = tmp_path / "policy.zip"
    write_policy_pair(zip_path, lambda p: p.write_bytes(b"zip-1"), '{"steps": 1}')
    seen = []
    real_replace = os.replace

    def spy(src, dst):
        seen.append((Path(dst).name, zip_path.is_file() and zip_path.read_bytes(),
                     (tmp_path / "policy.json").is_file()))  # fmt: skip
        real_replace(src, dst)

    monkeypatch.setattr(os, "replace", spy)  # records what a reader sees at each rename
    write_policy_pair(zip_path, lambda p: p.write_bytes(b"zip-2"), '{"steps": 2}')
    monkeypatch.undo()
    # Before the zip's rename: old zip, no json; before the json's rename: new zip, no json.
    assert seen == [("policy.zip", b"zip-1", False), ("policy.json", b"zip-2", False)]


def test_clean_temp_files_removes_what_a_kill_left(tmp_path):
    _write(tmp_path, 10)
    stale = [tmp_path / "tmpa1.zip", tmp_path / "tmpb2.pkl", tmp_path / ".tmp-policy-x.zip"]
    for p in stale:
        p.write_bytes(b"partial")
    half = tmp_path / "checkpoints" / ".tmp-step_000000020-abc"
    half.mkdir()
    (tmp_path / "policy.zip").write_bytes(b"keep")
    removed = clean_temp_files(tmp_path)
    assert sorted(removed) == sorted([*stale, half])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoints", "policy.zip"]
    assert [c.step for c in list_checkpoints(tmp_path)] == [10]


def test_refused_checkpoints_set_aside_so_pruning_keeps_the_valid_ones(tmp_path):
    for step in (400, 500, 999):
        _write(tmp_path, step, keep=3)
    (tmp_path / "checkpoints" / "step_000000999" / "model.zip").write_bytes(b"torn")
    with pytest.warns(UserWarning, match="corrupt"):
        resumed = load_latest(tmp_path, {"algo": "sac"})
    assert resumed.step == 500
    moved = set_aside_refused(tmp_path, resumed)
    assert [p.name for p in moved] == ["refused-step_000000999"]
    _write(tmp_path, 600, keep=2)  # the resumed run's next checkpoint prunes
    assert [c.step for c in list_checkpoints(tmp_path)] == [500, 600]
    assert (tmp_path / "checkpoints" / "refused-step_000000999").is_dir()
