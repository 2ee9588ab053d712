"""Atomic training checkpoints: model, replay buffer, curriculum state and step count.

A checkpoint is a directory ``<run>/checkpoints/step_<NNNNNNNNN>/`` holding

- ``model.zip`` (the model in SB3's zip format, SBX or SB3, optimisers included),
- ``replay_buffer.pkl`` (the off-policy replay buffer),
- ``state.json`` (step count, curriculum state, algo, backend, env id, config hash, spaces,
  gain-set SHA-256),
- ``manifest.json`` (SHA-256 and size of every other file), written last.

It is built in a hidden temporary sibling directory, every file fsynced, and then moved into
place with one :func:`os.replace`, so a crash at any moment leaves either the complete
checkpoint or none. Only the newest ``keep_last`` are kept.

:func:`load_latest` verifies the newest checkpoint against its manifest and against the
run's expectations (algo, backend, env id, config hash, spaces; a state without a backend is
from before backends, an SB3 one); a corrupt or mismatched one is refused with a message
naming the reason, and it falls back to the previous one;
:func:`set_aside_refused` then renames the refused ones so that pruning never counts them.
:func:`write_policy_pair` writes a policy zip and its ``.json`` sidecar so that no reader
sees a mismatched pair, and :func:`clean_temp_files` removes what a killed run left.

Examples
--------
>>> import tempfile, pathlib
>>> run = pathlib.Path(tempfile.mkdtemp())
>>> files = {"model.zip": b"m", "replay_buffer.pkl": b"r"}
>>> _ = write_checkpoint(run, 100, files, {"algo": "sac"}, keep_last=2)
>>> _ = write_checkpoint(run, 200, files, {"algo": "sac"}, keep_last=2)
>>> _ = write_checkpoint(run, 300, files, {"algo": "sac"}, keep_last=2)
>>> [c.step for c in list_checkpoints(run)]
[200, 300]
>>> load_latest(run, expect={"algo": "sac"}).step
300
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from toolkit._io import file_sha256
from toolkit.errors import ToolkitInputError

__all__ = [
    "Checkpoint",
    "CheckpointError",
    "clean_temp_files",
    "list_checkpoints",
    "load_latest",
    "set_aside_refused",
    "verify_checkpoint",
    "write_checkpoint",
    "write_policy_pair",
]

_PREFIX = "step_"
#: Prefix of a checkpoint that was refused on resume and set aside (kept for inspection, never
#: counted by pruning).
REFUSED = "refused-"
#: Temp files of a run folder: this module's (``.tmp-*``) and those of older versions, which
#: wrote model and replay-buffer temps as ``tmp*.zip`` / ``tmp*.pkl``.
_TEMP_PATTERNS = (".tmp-*", "tmp*.zip", "tmp*.pkl")
#: What a ``state.json`` written before a key existed meant: checkpoints from before backends
#: were all SB3 (torch) models.
_LEGACY_STATE: dict[str, Any] = {"backend": "sb3"}
MANIFEST = "manifest.json"
STATE = "state.json"


class CheckpointError(ToolkitInputError):
    """A checkpoint is corrupt, incomplete or does not match the run it should resume."""


@dataclass(frozen=True)
class Checkpoint:
    """A verified checkpoint directory: its step, path and ``state.json`` contents."""

    step: int
    path: Path
    state: dict[str, Any] = field(default_factory=dict)

    @property
    def model_path(self) -> Path:
        """The model zip (SB3's format, of the backend the state names)."""
        return self.path / "model.zip"

    @property
    def replay_buffer_path(self) -> Path:
        """The pickled replay buffer."""
        return self.path / "replay_buffer.pkl"


def _fsync_write(path: Path, data: bytes) -> None:
    with open(path, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def checkpoints_dir(run_dir: str | os.PathLike[str]) -> Path:
    """``<run>/checkpoints``."""
    return Path(run_dir) / "checkpoints"


def write_checkpoint(
    run_dir: str | os.PathLike[str],
    step: int,
    files: Mapping[str, bytes | Path],
    state: Mapping[str, Any],
    *,
    keep_last: int = 3,
) -> Checkpoint:
    """Write one checkpoint atomically and prune the older ones.

    Parameters
    ----------
    run_dir : path-like
        The run directory.
    step : int
        Agent steps done.
    files : mapping
        File name -> contents (bytes) or an existing file to move in (e.g. a model zip just
        written to a temporary path).
    state : mapping
        JSON-ready state; ``step`` is added.
    keep_last : int
        How many checkpoints to keep (the newest).

    Returns
    -------
    Checkpoint
    """
    if keep_last < 1:
        raise ToolkitInputError(f"keep_last must be >= 1, got {keep_last}")
    root = checkpoints_dir(run_dir)
    root.mkdir(parents=True, exist_ok=True)
    final = root / f"{_PREFIX}{int(step):09d}"
    tmp = Path(tempfile.mkdtemp(prefix=f".tmp-{final.name}-", dir=root))
    try:
        for name, content in files.items():
            if isinstance(content, bytes):
                _fsync_write(tmp / name, content)
            else:
                shutil.move(str(content), tmp / name)
                with open(tmp / name, "rb+") as fh:
                    os.fsync(fh.fileno())
        full_state = {**dict(state), "step": int(step)}
        _fsync_write(tmp / STATE, json.dumps(full_state, indent=2, sort_keys=True).encode())
        entries = {
            p.name: {"sha256": file_sha256(p), "size": p.stat().st_size}
            for p in sorted(tmp.iterdir())
        }
        _fsync_write(tmp / MANIFEST, json.dumps({"step": int(step), "files": entries}).encode())
        _fsync_dir(tmp)
        if final.exists():  # a re-run of the same step replaces it
            shutil.rmtree(final)
        os.replace(tmp, final)
        _fsync_dir(root)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    _prune(root, keep_last)
    return Checkpoint(int(step), final, full_state)


def _prune(root: Path, keep_last: int) -> None:
    dirs = sorted(p for p in root.iterdir() if p.is_dir() and p.name.startswith(_PREFIX))
    for old in dirs[:-keep_last]:
        shutil.rmtree(old, ignore_errors=True)
    for stale in root.glob(".tmp-*"):  # left by a crash mid-write
        shutil.rmtree(stale, ignore_errors=True)


def list_checkpoints(run_dir: str | os.PathLike[str]) -> list[Checkpoint]:
    """Checkpoint directories of a run, oldest first (not verified)."""
    root = checkpoints_dir(run_dir)
    if not root.is_dir():
        return []
    out = []
    for p in sorted(root.iterdir()):
        if p.is_dir() and p.name.startswith(_PREFIX):
            try:
                out.append(Checkpoint(int(p.name[len(_PREFIX) :]), p))
            except ValueError:
                continue
    return out


def verify_checkpoint(path: str | os.PathLike[str], expect: Mapping[str, Any] | None = None):
    """Check a checkpoint directory against its manifest and the expected state values.

    Raises
    ------
    CheckpointError
        Naming the reason: a missing or unreadable manifest, a missing file, a size or hash
        mismatch, or a state value (algo, backend, env id, config hash, spaces) that differs from
        ``expect``.
    """
    p = Path(path)
    try:
        manifest = json.loads((p / MANIFEST).read_text())
        entries = manifest["files"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        msg = f"checkpoint {p.name}: missing or unreadable manifest ({exc})"
        raise CheckpointError(msg) from None
    for name in ("model.zip", STATE):
        if name not in entries:
            raise CheckpointError(f"checkpoint {p.name}: manifest lists no {name}")
    for name, meta in entries.items():
        f = p / name
        if not f.is_file():
            raise CheckpointError(f"checkpoint {p.name}: file {name} is missing")
        if f.stat().st_size != meta["size"] or file_sha256(f) != meta["sha256"]:
            raise CheckpointError(f"checkpoint {p.name}: file {name} is corrupt (hash mismatch)")
    state = {**_LEGACY_STATE, **json.loads((p / STATE).read_text())}
    for key, want in (expect or {}).items():
        have = state.get(key)
        if have != want:
            raise CheckpointError(
                f"checkpoint {p.name}: mismatched {key}: checkpoint has {have!r}, run expects "
                f"{want!r}"
            )
    return Checkpoint(int(state["step"]), p, state)


def load_latest(
    run_dir: str | os.PathLike[str], expect: Mapping[str, Any] | None = None
) -> Checkpoint:
    """The newest checkpoint that verifies; refused ones are reported and skipped.

    Each refused checkpoint emits a :class:`UserWarning` naming why, then the previous one is
    tried.

    Raises
    ------
    CheckpointError
        When the run has no checkpoint that verifies (the reasons listed).
    """
    reasons = []
    for ckpt in reversed(list_checkpoints(run_dir)):
        try:
            return verify_checkpoint(ckpt.path, expect)
        except CheckpointError as exc:
            reasons.append(str(exc))
            warnings.warn(f"refused {exc}; falling back to the previous checkpoint", stacklevel=2)
    detail = "; ".join(reasons) if reasons else "none written yet"
    raise CheckpointError(f"no usable checkpoint in {checkpoints_dir(run_dir)}: {detail}")


def write_policy_pair(
    zip_path: str | os.PathLike[str], save_zip: Callable[[Path], object], metadata: str
) -> Path:
    """Write a policy zip and its ``.json`` sidecar so that no reader sees a mismatched pair.

    Both are written to temp names in the same folder and fsynced; the old sidecar is removed,
    the zip renamed into place, and the sidecar renamed last. A kill at any moment leaves the
    old pair, or a zip without a sidecar (which :func:`toolkit.rl.controllers.load_policy`
    refuses), or the new pair: never a partial zip, never a zip beside another zip's metadata.

    Parameters
    ----------
    zip_path : path-like
        ``policy.zip``; the sidecar is ``policy.json``.
    save_zip : callable
        ``save_zip(path)`` writes the zip to ``path`` (e.g. SB3's ``model.save``).
    metadata : str
        The sidecar's text.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> _ = write_policy_pair(d / "policy.zip", lambda p: p.write_bytes(b"zip"), "{}")
    >>> sorted(p.name for p in d.iterdir())
    ['policy.json', 'policy.zip']
    """
    final = Path(zip_path)
    sidecar = final.with_suffix(".json")
    folder = final.parent
    folder.mkdir(parents=True, exist_ok=True)
    tmp_zip = _temp_path(folder, final.stem, ".zip")
    tmp_json = _temp_path(folder, final.stem, ".json")
    try:
        save_zip(tmp_zip)
        with open(tmp_zip, "rb+") as fh:
            os.fsync(fh.fileno())
        _fsync_write(tmp_json, metadata.encode())
        sidecar.unlink(missing_ok=True)  # the old metadata must not describe the new zip
        _fsync_dir(folder)
        os.replace(tmp_zip, final)
        _fsync_dir(folder)
        os.replace(tmp_json, sidecar)
        _fsync_dir(folder)
    finally:
        tmp_zip.unlink(missing_ok=True)
        tmp_json.unlink(missing_ok=True)
    return final


def clean_temp_files(run_dir: str | os.PathLike[str]) -> list[Path]:
    """Remove the temp files a killed run left (model and replay-buffer temps, half-written
    policy pairs, half-built checkpoints); returns what was removed.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> _ = (d / "tmpab12.pkl").write_bytes(b"buffer")
    >>> [p.name for p in clean_temp_files(d)]
    ['tmpab12.pkl']
    """
    run = Path(run_dir)
    found = [p for pat in _TEMP_PATTERNS for p in run.glob(pat)]
    root = checkpoints_dir(run)
    if root.is_dir():
        found += list(root.glob(".tmp-*"))
    for p in found:
        if p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
    return sorted(found)


def set_aside_refused(run_dir: str | os.PathLike[str], resumed: Checkpoint) -> list[Path]:
    """Rename the checkpoints newer than the one resumed (refused by :func:`load_latest`) to
    ``refused-step_*``, so that pruning keeps the valid ones and the refused ones are neither
    counted nor resumed again; returns their new paths.
    """
    out = []
    for c in list_checkpoints(run_dir):
        if c.step > resumed.step:
            dest = c.path.with_name(REFUSED + c.path.name)
            n = 1
            while dest.exists():  # refused twice at the same step
                dest = c.path.with_name(f"{REFUSED}{n}-{c.path.name}")
                n += 1
            os.replace(c.path, dest)
            out.append(dest)
    return out


def _temp_path(folder: Path, stem: str, suffix: str) -> Path:
    fd, name = tempfile.mkstemp(prefix=f".tmp-{stem}-", suffix=suffix, dir=folder)
    os.close(fd)
    return Path(name)
