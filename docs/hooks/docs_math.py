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

__all__ = ["EXTERNAL_URL", "drop_external_loaders", "render_math"]

_INLINE = re.compile(r'<span class="arithmatex">\\\((.*?)\\\)</span>', re.S)
_BLOCK = re.compile(r'<div class="arithmatex">\\\[(.*?)\\\]</div>', re.S)


#: An absolute URL in a script, style, font or image reference, or in a dynamic ``import()``.
EXTERNAL_URL = re.compile(
    r"""(?:<(?:script|link|img|iframe|source)\b[^>]*\b(?:src|href)=["']?|@import\s+(?:url\()?["']?"""
    r"""|url\(["']?|import\(\s*["'])(?:https?:)?//""",
    re.I,
)
_NOTEBOOK_LOADERS = (
    # nbconvert's template: an empty MathJax loader and its v2 configuration (the notebooks
    # carry no formulas that need it), and mermaid imported from a CDN (they have no diagrams).
    re.compile(r'<!-- Load mathjax -->\s*<script src="">\s*</script>', re.S),
    re.compile(r"<!-- MathJax configuration -->.*?<!-- End of mathjax configuration -->", re.S),
    re.compile(
        r'<script type="module">(?:(?!</script>).)*?cdnjs\.cloudflare\.com.*?</script>', re.S
    ),
)


def drop_external_loaders(html: str) -> str:
    """Remove the notebook template's CDN loaders (MathJax, mermaid) from a page's HTML.

    Examples
    --------
    >>> page = '<p>x</p><script type="module">import("https://cdnjs.cloudflare.com/m.js")</script>'
    >>> drop_external_loaders(page)
    '<p>x</p>'
    """
    for loader in _NOTEBOOK_LOADERS:
        html = loader.sub("", html)
    return html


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
