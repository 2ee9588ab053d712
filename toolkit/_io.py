"""Atomic file writes shared by every command that writes an artefact, and file hashes.

A file is first written to a temporary sibling in the same directory, flushed and fsynced,
then moved over the target with :func:`os.replace`, so a reader (or a crash) never sees a
half-written file. A folder is written the same way: whole into a temporary sibling, then
renamed into place (:func:`atomic_replace_dir`), or file by file (:func:`atomic_output_dir`).

Examples
--------
>>> import tempfile, pathlib
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> _ = atomic_write_text(d / "a" / "x.json", "{}")
>>> (d / "a" / "x.json").read_text()
'{}'
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import os
import sys
import tempfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "atomic_output_dir",
    "atomic_replace_dir",
    "atomic_write_bytes",
    "atomic_write_figure",
    "atomic_write_text",
    "check_output_path",
    "file_sha256",
    "plain_json",
    "silence_c_stderr",
    "silence_c_stdout",
]


def file_sha256(path: str | os.PathLike[str]) -> str:
    """The SHA-256 of a file's bytes (hex), read in 1 MiB chunks.

    >>> import tempfile, os
    >>> with tempfile.NamedTemporaryFile(delete=False) as f:
    ...     _ = f.write(b"abc")
    >>> file_sha256(f.name)[:16]
    'ba7816bf8f01cfea'
    >>> os.unlink(f.name)
    """
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes, mode: int = 0o644) -> Path:
    """Write ``data`` to ``path`` atomically (parents created); returns the path.

    Parameters
    ----------
    path : path-like
        Target file.
    data : bytes
        Full contents.
    mode : int
        File permissions of the result (default ``0o644``).
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, target)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return target


def atomic_write_text(path: str | os.PathLike[str], text: str, mode: int = 0o644) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; returns the path.

    See :func:`atomic_write_bytes`.
    """
    return atomic_write_bytes(path, text.encode("utf-8"), mode)


def atomic_write_figure(
    path: str | os.PathLike[str],
    fig: Any,
    provenance: Mapping[str, Any] | None = None,
    *,
    dpi: int = 110,
) -> Path:
    """Render a matplotlib figure to a PNG at ``path`` atomically, close it; return the path.

    The provenance goes into the PNG's text chunks, so that a plot found on its own still
    says which command drew it: ``Description`` holds it as JSON and ``Software`` names the
    toolkit version (its ``version`` or ``toolkit_version`` key).

    Parameters
    ----------
    path : path-like
        Target PNG.
    fig : matplotlib.figure.Figure
        The figure; it is closed once rendered.
    provenance : mapping, optional
        Written into the text chunks (nothing is written without it).
    dpi : int
        Resolution (default 110).

    Examples
    --------
    >>> import json, tempfile, pathlib
    >>> import matplotlib; matplotlib.use("Agg")
    >>> import matplotlib.pyplot as plt
    >>> from PIL import Image
    >>> fig, ax = plt.subplots()
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "f.png"
    >>> _ = atomic_write_figure(out, fig, {"command": "sacpid x", "version": "1.0"})
    >>> Image.open(out).text["Software"], json.loads(Image.open(out).text["Description"])["command"]
    ('sacpid 1.0', 'sacpid x')
    """
    import io
    import json

    import matplotlib.pyplot as plt

    meta: dict[str, str] = {}
    if provenance:
        version = provenance.get("version") or provenance.get("toolkit_version") or ""
        meta = {
            "Software": f"sacpid {version}".strip(),
            "Description": json.dumps(dict(provenance), default=str),
        }
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", dpi=dpi, metadata=meta)
    finally:
        plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def check_output_path(path: str | os.PathLike[str], what: str, *, directory: bool = False) -> Path:
    """Check, before any work, that an output file (or folder) can be written; return it.

    The nearest existing ancestor must be a folder in which a file can be created (a probe
    file is made and removed: permission bits alone say nothing for root or a read-only
    mount); a file target must not be a folder, a folder target not a file.

    Raises
    ------
    ToolkitInputError
        One line naming the option, the path and why it cannot be written.

    Examples
    --------
    >>> check_output_path("/proc/sacpid-out.json", "--out")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    toolkit.errors.ToolkitInputError: --out /proc/sacpid-out.json: cannot create a file in ...
    """
    from toolkit.errors import ToolkitInputError

    target = Path(path)
    if not str(path).strip():
        raise ToolkitInputError(f"{what}: empty path")
    if directory and target.exists() and not target.is_dir():
        raise ToolkitInputError(f"{what} {path}: exists and is not a folder")
    if not directory and target.is_dir():
        raise ToolkitInputError(f"{what} {path}: is a folder, not a file")
    ancestor = target if directory and target.is_dir() else target.parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise ToolkitInputError(f"{what} {path}: {ancestor} is not a folder")
    try:
        fd, probe = tempfile.mkstemp(prefix=".sacpid-probe-", dir=ancestor)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        why = exc.strerror or exc
        raise ToolkitInputError(
            f"{what} {path}: cannot create a file in {ancestor} ({why})"
        ) from exc
    return target


@contextlib.contextmanager
def atomic_output_dir(path: str | os.PathLike[str]) -> Iterator[Path]:
    """A folder whose files appear together or not at all.

    Yields a temporary sibling folder; on success its files are moved into ``path`` (created
    if missing), on any error the temporary folder is removed and ``path`` is untouched.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> root = pathlib.Path(tempfile.mkdtemp())
    >>> with atomic_output_dir(root / "plots") as tmp:
    ...     _ = (tmp / "a.png").write_bytes(b"png")
    >>> sorted(p.name for p in (root / "plots").iterdir())
    ['a.png']
    """
    import shutil

    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
    try:
        yield tmp
        target.mkdir(exist_ok=True)
        for item in sorted(tmp.iterdir()):
            os.replace(item, target / item.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


@contextlib.contextmanager
def atomic_replace_dir(path: str | os.PathLike[str], mode: int = 0o755) -> Iterator[Path]:
    """A folder written whole: it appears complete in place of ``path``, or not at all.

    Yields an empty temporary sibling folder to fill; when the block ends without an error
    the folder is renamed to ``path`` (:func:`os.replace`; an existing folder there is
    replaced), on any error it is removed and ``path`` is left as it was.

    Parameters
    ----------
    path : path-like
        The folder to write (its parents are created).
    mode : int
        Permissions of the folder (default ``0o755``: :func:`tempfile.mkdtemp` makes it
        private, the result is an ordinary folder).

    Raises
    ------
    FileExistsError
        When ``path`` is a file (before anything is written).

    Examples
    --------
    >>> import pathlib, tempfile
    >>> root = pathlib.Path(tempfile.mkdtemp())
    >>> with atomic_replace_dir(root / "bundle") as tmp:
    ...     _ = (tmp / "a.json").write_text("{}")
    >>> with atomic_replace_dir(root / "bundle") as tmp:  # replaces the folder
    ...     _ = (tmp / "b.json").write_text("{}")
    >>> sorted(p.name for p in root.iterdir()), sorted(p.name for p in (root / "bundle").iterdir())
    (['bundle'], ['b.json'])
    """
    import shutil

    target = Path(path)
    if target.is_file() or (target.is_symlink() and not target.is_dir()):
        raise FileExistsError(f"{target} is a file, not a folder")
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
    try:
        tmp.chmod(mode)
        yield tmp
        if not target.is_dir():
            os.replace(tmp, target)
            return
        # os.replace moves a folder only over an empty one (POSIX) or none (Windows): the
        # old folder is moved aside first (to a fresh name), back should the second rename
        # fail, and removed once the new one is in place.
        old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old.", dir=target.parent))
        old.rmdir()
        os.replace(target, old)
        try:
            os.replace(tmp, target)
        except BaseException:
            os.replace(old, target)
            raise
        shutil.rmtree(old, ignore_errors=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


@contextlib.contextmanager
def silence_c_stdout() -> Iterator[None]:
    """Drop C-level writes to stdout while the block runs.

    PyBullet prints ``argv[0]=`` on every connect; without this it would corrupt ``--json``
    output and land in training logs at every reset. Python-level output is flushed first;
    where stdout has no usable descriptor, nothing is redirected.
    """
    with _silence_stream(sys.stdout, 1):
        yield


@contextlib.contextmanager
def silence_c_stderr() -> Iterator[None]:
    """Drop C-level writes to stderr while the block runs (PyBullet's import banner), as
    :func:`silence_c_stdout` does for stdout."""
    with _silence_stream(sys.stderr, 2):
        yield


@contextlib.contextmanager
def _silence_stream(stream: Any, default_fd: int) -> Iterator[None]:
    try:
        stream.flush()
        fd = stream.fileno()
    except (AttributeError, OSError, ValueError):  # a captured or replaced stream
        fd = default_fd
    try:
        saved, null = os.dup(fd), os.open(os.devnull, os.O_WRONLY)
    except OSError:
        yield
        return
    try:
        os.dup2(null, fd)
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)
        os.close(null)


def plain_json(obj: Any) -> Any:
    """Plain JSON types for a nested value: mappings, lists, tuples, arrays and numpy scalars
    converted, paths as strings, non-finite floats as ``None`` (JSON has no NaN).

    >>> plain_json({"a": np.array([1.0, float("nan")]), 2: (np.int64(3), Path("x"))})
    {'a': [1.0, None], '2': [3, 'x']}
    """
    if isinstance(obj, Mapping):
        return {str(k): plain_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [plain_json(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return plain_json(obj.tolist())
    if isinstance(obj, np.generic):
        return plain_json(obj.item())
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
