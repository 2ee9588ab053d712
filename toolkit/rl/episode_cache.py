"""Episodes of fixed-gain controllers kept on disk, so that a sweep runs its baselines once.

Every trial of a sweep evaluates its policy beside the same baselines (hand, nominal, tuned
schedules) on the same held-out seeds: without a cache each trial re-runs them, about three
quarters of a trial's evaluation. An episode of a controller that is not a policy is a
deterministic function of its task (controller, env config, terrain level, seed, length,
scenario), of the code and of the libraries, so it is stored under a key made of exactly these:

- the task itself, pickled (two equal tasks pickle alike; an unequal one cannot collide);
- the content (SHA-256) of every file the task names: a gain set re-certified under the same
  path, or a tuned schedule re-tuned, is another key;
- the toolkit's version, its code (the git tree of ``toolkit/`` at HEAD: a commit that changes
  only docs, data or tests keeps the key, one that changes the package does not) and the
  versions of the libraries that compute the numbers
  (:func:`toolkit._provenance.dependency_versions`).

No key (the episode runs, nothing is stored) when the code cannot be pinned down: outside git,
or with uncommitted or untracked files under ``toolkit/``. Policies are never cached (their
file changes with every training). A stored episode that cannot be read is run again and
rewritten.

Examples
--------
>>> from toolkit.rl.controllers import fixed_controller
>>> from toolkit.envs import EnvConfig
>>> task = (fixed_controller("hand"), EnvConfig(), 0, 10000, 1.0, False, None)
>>> digest = task_digest(task)
>>> len(digest) == 64 and digest == task_digest(task)
True
>>> task_digest((fixed_controller("hand"), EnvConfig(), 0, 10001, 1.0, False, None)) == digest
False
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import os
import pickle
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

__all__ = ["episode_key", "load_episode", "store_episode", "task_digest"]


def episode_key(task: tuple[Any, ...]) -> str | None:
    """The cache key of an evaluation task ``(controller, base config, level, seed, seconds,
    trace, scenario)``: its :func:`task_digest` with the code and the libraries, or ``None``
    when it must not be cached (a policy's, a task that does not pickle, code not committed)."""
    from toolkit._provenance import __version__, dependency_versions

    digest = task_digest(task)
    tree = _code_tree()
    if digest is None or tree is None:
        return None
    stamp = (digest, __version__, tree, sorted(dependency_versions().items()))
    return hashlib.sha256(repr(stamp).encode()).hexdigest()


def task_digest(task: tuple[Any, ...]) -> str | None:
    """SHA-256 of a task (pickled) and of the content of every file it names; ``None`` for a
    policy's task or one that does not pickle."""
    from toolkit._io import file_sha256

    if task[0].is_policy:
        return None
    try:
        blob = pickle.dumps(task, protocol=5)
    except (pickle.PicklingError, TypeError, AttributeError):
        return None
    h = hashlib.sha256(blob)
    for path in sorted(set(_named_files(task))):
        h.update(path.encode())
        h.update(file_sha256(path).encode())
    return h.hexdigest()


def load_episode(folder: str | os.PathLike[str], key: str) -> Any | None:
    """The stored :class:`~toolkit.rl.evaluate.EpisodeResult` of ``key``, or ``None`` (none
    stored, or unreadable: it is then run again)."""
    path = Path(folder) / f"{key}.pkl"
    try:
        with path.open("rb") as f:
            result = pickle.load(f)
    except (OSError, EOFError, pickle.UnpicklingError, AttributeError, ValueError):
        return None
    from toolkit.rl.evaluate import EpisodeResult

    return result if isinstance(result, EpisodeResult) else None


def store_episode(folder: str | os.PathLike[str], key: str, result: Any) -> Path:
    """Store an episode's result under ``key`` (atomically: a concurrent reader sees the whole
    file or none)."""
    from toolkit._io import atomic_write_bytes

    Path(folder).mkdir(parents=True, exist_ok=True)
    return atomic_write_bytes(Path(folder) / f"{key}.pkl", pickle.dumps(result, protocol=5))


def _named_files(obj: Any) -> Iterator[str]:
    """Every string inside ``obj`` (dataclasses, mappings, sequences) that names a file."""
    if isinstance(obj, str | os.PathLike):
        text = os.fspath(obj)
        if isinstance(text, str) and len(text) < 4096 and os.path.isfile(text):
            yield os.path.abspath(text)
    elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        for f in dataclasses.fields(obj):
            yield from _named_files(getattr(obj, f.name))
    elif isinstance(obj, dict):
        for v in obj.values():
            yield from _named_files(v)
    elif isinstance(obj, list | tuple | set | frozenset):
        for v in obj:
            yield from _named_files(v)


@functools.cache
def _code_tree() -> str | None:
    """The git tree hash of the package's folder at HEAD, or ``None`` outside git or when its
    files differ from it (read once per process, like the commit: the code that runs)."""
    if _code_changed():
        return None
    tree = _git("rev-parse", "HEAD:./")  # relative to the package's folder: toolkit/
    return (tree or "").strip() or None


@functools.cache
def _code_changed() -> bool:
    """Whether the package's own files differ from its commit (or cannot be compared)."""
    out = _git("status", "--porcelain", "--", ".")
    return out is None or bool(out.strip())


def _git(*args: str) -> str | None:
    """``git ARGS`` run in the package's folder: its stdout, or ``None`` when it fails."""
    here = Path(__file__).resolve().parents[1]
    try:
        res = subprocess.run(["git", *args], capture_output=True, text=True, timeout=10, cwd=here)
    except (OSError, subprocess.SubprocessError):
        return None
    return res.stdout if res.returncode == 0 else None
