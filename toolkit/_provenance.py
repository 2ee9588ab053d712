"""Which code produced a result: the git commit, read once, when a command starts.

Reading it when the result is written (minutes or hours later) would record whatever commit
the checkout had moved on to meanwhile, not the code that ran. :func:`code_commit` caches the
first answer per process, so commands call it first thing and again when they write.

Examples
--------
>>> code_commit() == code_commit()
True
"""

from __future__ import annotations

import functools
import subprocess
from pathlib import Path

__all__ = ["__version__", "code_commit"]

#: The toolkit's version (the one place it is written besides pyproject.toml).
__version__ = "0.1.0"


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
