"""Which code produced a result: the git commit, read once, when a command starts, and the
versions of the libraries that compute its numbers.

Reading the commit when the result is written (minutes or hours later) would record whatever
commit the checkout had moved on to meanwhile, not the code that ran. :func:`code_commit`
caches the first answer per process, so commands call it first thing and again when they
write. The commit alone does not say what ran: a new build of Pinocchio (4.1) moved every
plant parameter by 1e-14 and a reference output by 4e-6 without a change here, so each
provenance block also records :func:`dependency_versions`.

Examples
--------
>>> code_commit() == code_commit()
True
>>> sorted(dependency_versions())[:3]
['casadi', 'control', 'cvxpy']
"""

from __future__ import annotations

import datetime as _dt
import functools
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Any

__all__ = ["DEPENDENCIES", "__version__", "code_commit", "code_stamp", "dependency_versions"]

#: The toolkit's version (the one place it is written besides pyproject.toml).
__version__ = "0.1.0"

#: The distributions whose version a provenance block records: those that compute or round a
#: result's numbers (robot model, simulator, linear algebra, control, optimisers, learners,
#: the exported runtime); each is pinned in constraints.txt (tests/test_provenance.py checks).
DEPENDENCIES = (
    "pin",
    "example-robot-data",
    "pybullet",
    "numpy",
    "scipy",
    "control",
    "casadi",
    "cvxpy",
    "gymnasium",
    "stable-baselines3",
    "sbx-rl",
    "jax",
    "torch",
    "ray",
    "onnxruntime",
)


@functools.cache
def code_commit() -> str | None:
    """The short commit of the checkout this package runs from, or None outside git."""
    try:
        res = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            cwd=Path(__file__).resolve().parent,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return res.stdout.strip() or None


@functools.cache
def dependency_versions() -> dict[str, str | None]:
    """``{distribution: version}`` of each of :data:`DEPENDENCIES` installed here (None for
    one that is not), read once per process.

    Examples
    --------
    >>> from importlib import metadata
    >>> dependency_versions()["numpy"] == metadata.version("numpy")
    True
    """
    out: dict[str, str | None] = {}
    for name in DEPENDENCIES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def code_stamp(started: _dt.datetime | None = None) -> dict[str, Any]:
    """The four keys that close a result's provenance block: ``version`` (the toolkit's),
    ``versions`` (:func:`dependency_versions`), ``commit`` (:func:`code_commit`, cached from
    the command's first call) and ``date`` (ISO, UTC, seconds).

    Parameters
    ----------
    started : datetime, optional
        The time to record (default: now).

    Examples
    --------
    >>> stamp = code_stamp()
    >>> list(stamp), stamp["commit"] == code_commit(), stamp["version"] == __version__
    (['version', 'versions', 'commit', 'date'], True, True)
    """
    return {
        "version": __version__,
        "versions": dependency_versions(),
        "commit": code_commit(),
        "date": (started or _dt.datetime.now(_dt.UTC)).isoformat(timespec="seconds"),
    }
