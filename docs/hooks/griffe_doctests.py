"""Griffe extension of the docs build: fence bare doctests so Markdown leaves them alone.

Numpy-style docstrings put doctests under an ``Examples`` section, which the numpy parser
renders as code. A doctest written straight into a description (``>>> f()[0]["x"]``) would be
read as Markdown instead: brackets become reference links, which fail the strict build, and
the prompt lines run together. This extension wraps each such block (from a ``>>>`` line to
the next blank line) in a ``pycon`` fence, outside ``Examples`` sections only.
"""

from __future__ import annotations

import re
from typing import Any

import griffe

_HEADER = re.compile(r"^\s*-{3,}\s*$")


def fence_doctests(text: str) -> str:
    """Wrap doctest blocks outside numpy ``Examples`` sections in a ``pycon`` fence.

    A block runs from a line starting with ``>>>`` to the next blank line; text already inside
    a fence and every ``Examples`` section are left as they are (``tests/test_docs.py``).
    """
    lines = text.splitlines()
    out: list[str] = []
    section = ""
    in_fence = False
    i = 0
    while i < len(lines):
        line = lines[i]
        if i + 1 < len(lines) and _HEADER.match(lines[i + 1]) and line.strip():
            section = line.strip().lower()
        if line.lstrip().startswith("```"):
            in_fence = not in_fence
        if not in_fence and section != "examples" and line.lstrip().startswith(">>>"):
            indent = line[: len(line) - len(line.lstrip())]
            block = []
            while i < len(lines) and lines[i].strip():
                block.append(lines[i])
                i += 1
            out += [f"{indent}```pycon", *block, f"{indent}```"]
            continue
        out.append(line)
        i += 1
    return "\n".join(out)


class DoctestFences(griffe.Extension):
    """Apply :func:`fence_doctests` to every docstring once the object tree is built."""

    def on_object(self, *, obj: Any, **kwargs: Any) -> None:
        doc = getattr(obj, "docstring", None)
        if doc is not None and ">>>" in doc.value:
            doc.value = fence_doctests(doc.value)
