"""The built docs and an HTML report in a real browser: headless Chromium, nothing injected.

Each page is loaded from disk (``file://``, so nothing can come from the network) with
``--dump-dom`` (the DOM after load, scripts run) and ``--screenshot``. The checks: formulas are
MathML elements and no raw TeX delimiter is left for a script to typeset; every ``<img>`` is a
data: URI that decodes as an image or a file of the site that exists and decodes; the
screenshot is not blank. The test is skipped when no Chromium binary is found (CI may have none;
Debian package ``chromium``). The site is the one strict build of the session
(``tests/conftest.py``), shared with ``tests/test_docs.py``.
"""

from __future__ import annotations

import base64
import contextlib
import html
import io
import re
import shutil
import subprocess
from pathlib import Path
from urllib.parse import unquote, urlparse

import pytest

from toolkit.cli import main

BROWSERS = ("chromium", "chromium-browser", "google-chrome")
BROWSER = next((b for b in BROWSERS if shutil.which(b)), None)
pytestmark = pytest.mark.skipif(
    BROWSER is None, reason=f"no Chromium binary on PATH (looked for {', '.join(BROWSERS)})"
)

#: Chromium as root in a container needs --no-sandbox; no GPU; a fixed window for screenshots.
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--hide-scrollbars",
    "--no-first-run",
    "--window-size=1200,900",
    "--virtual-time-budget=5000",
)
IMG_SRC = re.compile(r"<img\b[^>]*?\bsrc=\"([^\"]*)\"", re.IGNORECASE)


def _chromium(page: Path, *args: str, tmp: Path) -> str:
    """Run headless Chromium on ``page``; its stdout (the dumped DOM for ``--dump-dom``)."""
    proc = subprocess.run(
        [BROWSER, *FLAGS, f"--user-data-dir={tmp / 'profile'}", *args, page.as_uri()],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc.stdout


def _dom(page: Path, tmp: Path) -> str:
    dom = _chromium(page, "--dump-dom", tmp=tmp)
    assert "<body" in dom, f"{page}: Chromium dumped no document"
    return dom


def _decodes(data: bytes) -> tuple[int, int]:
    from PIL import Image

    with Image.open(io.BytesIO(data)) as im:
        im.load()  # a truncated or corrupt image raises here
        return im.size


def _check_images(dom: str, page: Path, root: Path) -> int:
    """Every <img> of the DOM is a data: image or a file under ``root``; each decodes."""
    srcs = [html.unescape(s) for s in IMG_SRC.findall(dom)]
    for src in srcs:
        if src.startswith("data:"):
            header, _, payload = src.partition(",")
            assert ";base64" in header, f"{page}: a non-base64 data image"
            width, height = _decodes(base64.b64decode(payload))
        else:
            url = urlparse(src)
            assert url.scheme in ("", "file"), f"{page}: image from elsewhere: {src}"
            path = (page.parent / unquote(url.path)).resolve()
            assert path.is_file(), f"{page}: image {src} not in the site"
            assert root.resolve() in path.parents, f"{page}: image {src} outside the site"
            width, height = _decodes(path.read_bytes())
        assert width > 0 and height > 0, f"{page}: empty image {src[:60]}"
    return len(srcs)


def _check_screenshot(page: Path, tmp: Path) -> None:
    """The page, as drawn, is not blank: many distinct colours, not one background."""
    from PIL import Image

    shot = tmp / f"{page.parent.name or 'page'}-{page.stem}.png"
    _chromium(page, f"--screenshot={shot}", tmp=tmp)
    assert shot.is_file(), f"{page}: no screenshot"
    with Image.open(shot) as im:
        colours = im.convert("RGB").getcolors(maxcolors=1 << 20) or []
        assert im.size == (1200, 900)
    assert len(colours) > 50, f"{page}: the screenshot is (nearly) blank: {len(colours)} colours"


def _check_maths(dom: str, page: Path) -> None:
    assert "<math" in dom, f"{page}: no MathML in the DOM"
    assert "\\(" not in dom and "\\[" not in dom, f"{page}: raw TeX left in the DOM"
    assert 'class="arithmatex"' not in dom, f"{page}: a formula left for MathJax"


def test_docs_home_and_concept_page_render(docs_site, tmp_path: Path):
    """The home page and a concept page: formulas are MathML, every image loads, not blank."""
    site = docs_site.path
    home = site / "index.html"
    dom = _dom(home, tmp_path)
    _check_images(dom, home, site)
    _check_screenshot(home, tmp_path)
    concept = site / "concepts" / "margins" / "index.html"
    dom = _dom(concept, tmp_path)
    _check_maths(dom, concept)
    assert _check_images(dom, concept, site) >= 1, f"{concept}: no figure"
    _check_screenshot(concept, tmp_path)


def test_html_report_renders(tmp_path: Path):
    """A small report (one group, a 4x4 margin map): its verdict is there, every plot loads."""
    out = tmp_path / "r.html"
    with contextlib.redirect_stdout(io.StringIO()):
        argv = ["report", "--robot", "solo12", "--group", "KFE", "--map-points", "4"]
        status = main([*argv, "--out", str(out)])
    assert status == 0 and out.is_file()
    dom = _dom(out, tmp_path)
    assert "\\(" not in dom, "raw TeX in the report"
    assert re.search(r'class="verdict (pass|fail)"', dom), "the report states no verdict"
    assert _check_images(dom, out, tmp_path) >= 4, "the report has fewer plots than expected"
    _check_screenshot(out, tmp_path)
