"""Formulas rendered to MathML at build time, so the site needs no script, font or CDN.

``pymdownx.arithmatex`` (generic mode) leaves each formula as ``<span class="arithmatex">\\(...\\)
</span>`` or ``<div class="arithmatex">\\[...\\]</div>``; :func:`render_math` replaces each by
the MathML that :mod:`latex2mathml` writes, which browsers draw natively. A formula that cannot
be converted fails the build, naming the page and the formula.

Examples
--------
>>> html = '<p><span class="arithmatex">\\\\(x^2\\\\)</span></p>'
>>> out = render_math(html, "page.md")
>>> "<math" in out and "arithmatex" not in out
True
"""

from __future__ import annotations

import html as html_lib
import re

from latex2mathml.converter import convert

__all__ = ["render_math"]

_INLINE = re.compile(r'<span class="arithmatex">\\\((.*?)\\\)</span>', re.S)
_BLOCK = re.compile(r'<div class="arithmatex">\\\[(.*?)\\\]</div>', re.S)


def render_math(html: str, page: str) -> str:
    """Replace every arithmatex formula of a page's HTML by MathML."""

    def to_mathml(tex: str, display: str) -> str:
        source = html_lib.unescape(tex).strip()
        try:
            return convert(source, display=display)
        except Exception as exc:  # latex2mathml raises several types for bad TeX
            raise ValueError(f"{page}: cannot render formula {source!r}: {exc}") from exc

    html = _BLOCK.sub(lambda m: to_mathml(m.group(1), "block"), html)
    return _INLINE.sub(lambda m: to_mathml(m.group(1), "inline"), html)
