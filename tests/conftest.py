"""Fixtures shared by test modules: the docs site, built once per test session, and the CLI
run in-process (``run_cli``).

``tests/test_docs.py`` checks the site and ``tests/test_browser.py`` opens it in Chromium; both
use this one strict build (3-10 minutes on the loaded 2-core machine), never two.

The session also guards the committed artefacts: a test that writes into ``data/``,
``configs/``, ``notebooks/`` or the README (once one wrote through a symlink of its temporary
root into ``data/results/suite_paper.json``) fails the run, naming the files it changed.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import pytest

ROOT = Path(__file__).resolve().parents[1]
HOOKS = ROOT / "docs" / "hooks"

#: What no test may change: the committed artefacts, configs and notebooks.
GUARDED = ("data", "configs", "notebooks", "README.md")

#: Budget for the strict build in the test (the target is under 90 s on an idle machine).
BUILD_TIMEOUT_S = 600


def guarded_digests(root: Path = ROOT) -> dict[str, str]:
    """SHA-256 of every file of :data:`GUARDED` under ``root``, by repository-relative path."""
    digests = {}
    for name in GUARDED:
        top = root / name
        files = [top] if top.is_file() else sorted(p for p in top.rglob("*") if p.is_file())
        for path in files:
            if "__pycache__" in path.parts or ".ipynb_checkpoints" in path.parts:
                continue
            digest = hashlib.sha256(path.read_bytes()).hexdigest()
            digests[path.relative_to(root).as_posix()] = digest
    return digests


def pytest_sessionstart(session: pytest.Session) -> None:
    session.config.stash[_DIGESTS] = guarded_digests()


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    before = session.config.stash.get(_DIGESTS, None)
    if before is None:
        return
    after = guarded_digests()
    changed = sorted(k for k in before.keys() | after.keys() if before.get(k) != after.get(k))
    if changed:
        more = f" and {len(changed) - 10} more" if len(changed) > 10 else ""
        print(
            f"\ntests changed committed files (a test writes to its tmp_path only): "
            f"{', '.join(changed[:10])}{more}"
        )
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


_DIGESTS = pytest.StashKey[dict[str, str]]()


class DocsSite(NamedTuple):
    """The built site and what the code held when its build started."""

    path: Path
    modules: list[str]
    commands: list[str]


@pytest.fixture(scope="session")
def docs_site(tmp_path_factory) -> DocsSite:
    """The site built with ``mkdocs build --strict`` into a temporary directory."""
    if str(HOOKS) not in sys.path:
        sys.path.insert(0, str(HOOKS))
    import docs_cli
    import sacpid_docs

    from toolkit.cli import build_parser

    # Colleagues may add modules or commands while the build runs: record them first.
    modules = sacpid_docs.public_modules()
    commands = [n for n, _ in docs_cli.subcommands(build_parser())]
    out = tmp_path_factory.mktemp("site")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1", "OMP_NUM_THREADS": "1"}
    env["OPENBLAS_NUM_THREADS"] = "1"
    start = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(out)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=BUILD_TIMEOUT_S,
    )
    seconds = time.monotonic() - start
    tail = "\n".join((proc.stdout + proc.stderr).splitlines()[-30:])
    assert proc.returncode == 0, f"mkdocs build --strict failed:\n{tail}"
    print(f"docs built in {seconds:.1f} s")
    return DocsSite(out, modules, commands)


@pytest.fixture
def run_cli() -> Callable[[list[str]], tuple[int, str, str]]:
    """``run(argv) -> (status, stdout, stderr)``: ``sacpid`` run in-process, argparse's usage
    errors (``SystemExit``) turned into their status."""
    from toolkit.cli import main

    def run(argv: list[str]) -> tuple[int, str, str]:
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                status = main(argv)
            except SystemExit as exc:
                status = exc.code if isinstance(exc.code, int) else 1
        return status, out.getvalue(), err.getvalue()

    return run
