"""Griffe extension of the docs build: docstrings written for Sphinx read well as Markdown.

Two rewrites, applied to every docstring once the object tree is built:

* **Bare doctests.**
Numpy-style docstrings put doctests under an ``Examples`` section, which
  the numpy parser renders as code. A doctest written straight into a description
  (``>>> f()[0]["x"]``) would be read as Markdown instead: brackets become reference links,
  which fail the strict build, and the prompt lines run together. Each such block (from a
  ``>>>`` line to the next blank line) is wrapped in a ``pycon`` fence, outside ``Examples``
  sections only.
* **Sphinx roles.** ``:func:`toolkit.pid.PIDConfig``` and the like would show literally. They
  become *optional* autorefs: a link where the target is documented on the site, plain code
  otherwise (an external name such as ``os.replace`` never fails the build). ``~`` keeps the
  last component as the title, as in Sphinx; an unqualified name is looked up in the
  docstring's own module.
* **Literal blocks.** A paragraph ending in ``::`` (reST's "code follows") ends in ``:``
  instead; the indented block after it is already a Markdown code block.
* **Index chains in prose.** ``a[i][j]`` written outside code would be a Markdown reference
  link to ``j`` (an unresolved autoref fails the strict build): ``][`` in prose becomes
  ``]\\[``. Code spans, fences, doctests, ``Examples`` sections and literal blocks are left
  alone.
"""

from __future__ import annotations

import re
from typing import Any

import griffe

_HEADER = re.compile(r"^\s*-{3,}\s*$")
_LITERAL = re.compile(r"(\S)::[ \t]*$", re.MULTILINE)
_ROLE = re.compile(r":(?:py:)?(func|class|meth|mod|data|attr|exc|obj|const):`([^`]+)`")


def sphinx_roles(text: str, module: str = "") -> str:
    """Replace Sphinx cross-reference roles by optional autorefs (see the module docstring)."""

    def repl(m: re.Match) -> str:
        target = m.group(2).strip()
        short = target.startswith("~")
        target = target.lstrip("~").rstrip("()")
        if "<" in target and target.endswith(">"):  # :func:`title <target>`
            title, target = target[:-1].split("<", 1)
            title, target = title.strip(), target.strip()
        else:
            title = target.rsplit(".", 1)[-1] if short else target
        if target.startswith("."):
            target = target.lstrip(".")
        ident = f"{module}.{target}" if "." not in target and module else target
        return f'<autoref identifier="{ident}" optional>`{title}`</autoref>'

    return _ROLE.sub(repl, text)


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


def escape_index_chains(text: str) -> str:
    """Escape ``][`` in prose so that Markdown does not read ``x[i][j]`` as a reference link."""
    out: list[str] = []
    section, in_fence, literal_indent = "", False, None
    lines = text.splitlines()
    for i, line in enumerate(lines):
        stripped = line.strip()
        indent = len(line) - len(line.lstrip())
        if i + 1 < len(lines) and _HEADER.match(lines[i + 1]) and stripped:
            section = stripped.lower()
        if stripped.startswith("```"):
            in_fence = not in_fence
        if literal_indent is not None and stripped and indent <= literal_indent:
            literal_indent = None
        skip = (
            in_fence
            or stripped.startswith("```")
            or section == "examples"
            or stripped.startswith((">>>", "..."))
            or literal_indent is not None
        )
        if stripped.endswith("::"):
            literal_indent = indent
        if skip or "][" not in line:
            out.append(line)
            continue
        parts = line.split("`")
        for k in range(0, len(parts), 2):  # even parts lie outside inline code spans
            parts[k] = parts[k].replace("][", "]\\[")
        out.append("`".join(parts))
    return "\n".join(out)


class DoctestFences(griffe.Extension):
    """Apply :func:`fence_doctests` and :func:`sphinx_roles` to every docstring."""

    def on_object(self, *, obj: Any, **kwargs: Any) -> None:
        doc = getattr(obj, "docstring", None)
        if doc is None:
            return
        text = doc.value
        if ">>>" in text:
            text = fence_doctests(text)
        if "][" in text:
            text = escape_index_chains(text)
        if "::" in text:
            text = _LITERAL.sub(r"\1:", text)
        if ":`" in text:
            module = getattr(getattr(obj, "module", None), "path", "")
            text = sphinx_roles(text, module)
        doc.value = text
