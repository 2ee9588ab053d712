"""``sacpid notebooks``: executed copies of the notebooks, for the docs site to render.

Executing the notebooks while the site builds takes minutes (notebook 03 trains), so the site
renders committed copies instead, written by this command: each notebook of ``--src`` (default
``notebooks/``) runs top to bottom in a fresh kernel of this interpreter (``allow_errors`` off,
a per-cell timeout), from the current directory, with ``SACPID_NOTEBOOK_OUT`` pointing to a
scratch folder that is removed afterwards. The copy is written atomically to ``--out`` (default
``docs/notebooks/``) with the volatile parts removed, so that a rerun diffs little:
no execution timestamps in the cell metadata, no widget state, and the scratch folder written
as ``$SACPID_NOTEBOOK_OUT`` in the outputs. The notebook metadata ``sacpid`` records the
provenance: the command, the toolkit version, the git commit, the date and the source file.
The outputs are what Python printed and displayed: writes of C libraries and subprocesses to
the kernel's stdout (PyBullet's ``argv[0]=`` at every connect) are not recorded.

Examples
--------
>>> import nbformat
>>> src = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("1 + 1")])
>>> done = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("1 + 1")])
>>> source_mismatch(src, done) is None
True
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import os
import shlex
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from toolkit.commands._common import outputs
from toolkit.errors import ToolkitInputError

__all__ = [
    "DEFAULT_OUT",
    "DEFAULT_SRC",
    "PROVENANCE_KEY",
    "SCRATCH_PLACEHOLDER",
    "cmd_notebooks",
    "execute_notebook",
    "normalise",
    "register",
    "select_notebooks",
    "source_mismatch",
]

#: Where the notebooks are read from, and where their executed copies go (the docs site's).
DEFAULT_SRC = "notebooks"
DEFAULT_OUT = "docs/notebooks"
#: The key of the provenance in an executed copy's notebook metadata.
PROVENANCE_KEY = "sacpid"
#: What the scratch folder (``SACPID_NOTEBOOK_OUT``) reads as in the outputs of a copy.
SCRATCH_PLACEHOLDER = "$SACPID_NOTEBOOK_OUT"
#: A cell still running after this long is taken to hang (the tests' guard too), s.
DEFAULT_CELL_TIMEOUT_S = 1800.0
_KERNEL = "sacpid-notebooks"


def register(subparsers) -> argparse.ArgumentParser:
    """Add the ``notebooks`` subcommand to an ``argparse`` subparsers object.

    Examples
    --------
    >>> p = argparse.ArgumentParser(); sub = p.add_subparsers(); _ = register(sub)
    >>> p.parse_args(["notebooks"]).out
    'docs/notebooks'
    """
    p = subparsers.add_parser(
        "notebooks",
        help="execute the notebooks and write their executed copies (rendered by the docs site)",
        description="Run each notebook of --src top to bottom in a fresh kernel of this "
        "interpreter, from the current directory (allow_errors off, a per-cell timeout), and "
        "write its executed copy atomically to --out, without execution timestamps and with "
        "its provenance (command, toolkit version, commit, date) in the notebook metadata. "
        "Stops at the first cell that raises (exit status 1; that copy is not written).",
    )
    p.add_argument(
        "names",
        nargs="*",
        metavar="NAME",
        help="notebooks to run, by name with or without .ipynb (default: every one in --src)",
    )
    p.add_argument("--src", default=DEFAULT_SRC, help=f"folder of the notebooks ({DEFAULT_SRC})")
    p.add_argument(
        "--out", default=DEFAULT_OUT, help=f"folder of the executed copies ({DEFAULT_OUT})"
    )
    p.add_argument(
        "--cell-timeout",
        type=float,
        default=DEFAULT_CELL_TIMEOUT_S,
        help=f"seconds a cell may run before it counts as hung ({DEFAULT_CELL_TIMEOUT_S:g})",
    )
    p.add_argument("--json", action="store_true", help="print what was written as JSON")
    outputs(p, out="dir")
    p.set_defaults(handler=cmd_notebooks)
    return p


def select_notebooks(src: str | os.PathLike[str], names: Sequence[str] = ()) -> list[Path]:
    """The notebooks of ``src`` to run: those named (in the order given), else all, sorted.

    Raises
    ------
    ToolkitInputError
        ``src`` is not a folder, holds no notebook, or a name is not one of its notebooks.

    Examples
    --------
    >>> [p.name for p in select_notebooks("notebooks", ["02_bode_and_margin_report"])]
    ['02_bode_and_margin_report.ipynb']
    >>> select_notebooks("notebooks", ["nosuch"])  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    toolkit.errors.ToolkitInputError: unknown notebook 'nosuch' in notebooks; known: 01_gain...
    """
    folder = Path(src)
    if not folder.is_dir():
        raise ToolkitInputError(f"--src {src}: not a folder")
    found = {p.stem: p for p in sorted(folder.glob("*.ipynb"))}
    if not found:
        raise ToolkitInputError(f"--src {src}: holds no .ipynb notebook")
    chosen = []
    for name in names:
        stem = name.removesuffix(".ipynb")
        if stem not in found:
            raise ToolkitInputError(
                f"unknown notebook {name!r} in {src}; known: {', '.join(found)}"
            )
        if found[stem] not in chosen:
            chosen.append(found[stem])
    return chosen or list(found.values())


def source_mismatch(source: Any, executed: Any) -> str | None:
    """Why an executed copy does not match its source notebook, or None when it does.

    They match when they hold the same cells, of the same types and with the same sources, in
    the same order (outputs and metadata aside). Both are notebook dicts (``nbformat`` nodes or
    plain JSON, where a source may be a list of lines).

    Examples
    --------
    >>> a = {"cells": [{"cell_type": "code", "source": ["x = 1\\n", "x"]}]}
    >>> b = {"cells": [{"cell_type": "code", "source": "x = 1\\nx", "outputs": []}]}
    >>> source_mismatch(a, b) is None
    True
    >>> source_mismatch(a, {"cells": [{"cell_type": "code", "source": "x = 2"}]})
    'cell 0 (code) differs from the source'
    """

    def cells(nb: Any) -> list[tuple[str, str]]:
        out = []
        for cell in nb.get("cells", []):
            text = cell.get("source", "")
            out.append(
                (cell.get("cell_type", ""), "".join(text) if isinstance(text, list) else text)
            )
        return out

    mine, theirs = cells(source), cells(executed)
    for i, (a, b) in enumerate(zip(mine, theirs, strict=False)):
        if a != b:
            return f"cell {i} ({a[0]}) differs from the source"
    if len(mine) != len(theirs):
        return f"{len(theirs)} cells, the source has {len(mine)}"
    return None


def normalise(nb: Any, *, scratch: Sequence[str] = (), provenance: dict[str, Any]) -> Any:
    """Strip the volatile parts of an executed notebook and record its provenance, in place.

    Removes the execution timestamps of the cell metadata and any widget state, writes the
    scratch folder (each spelling of it given) as :data:`SCRATCH_PLACEHOLDER` in text outputs
    and stores ``provenance`` under :data:`PROVENANCE_KEY` in the notebook metadata; returns
    the notebook.

    Examples
    --------
    >>> import nbformat
    >>> nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("print(OUT)")])
    >>> nb.cells[0].metadata["execution"] = {"iopub.status.idle": "2026-01-01T00:00:00Z"}
    >>> nb.cells[0].outputs = [nbformat.v4.new_output("stream", text="/tmp/s1/r.html\\n")]
    >>> nb = normalise(nb, scratch=["/tmp/s1"], provenance={"command": "sacpid notebooks"})
    >>> nb.cells[0].outputs[0].text, dict(nb.cells[0].metadata), nb.metadata["sacpid"]
    ('$SACPID_NOTEBOOK_OUT/r.html\\n', {}, {'command': 'sacpid notebooks'})
    """

    # The longest spelling first: a resolved path may contain the literal one.
    spellings = sorted({s for s in scratch if s}, key=len, reverse=True)

    def scrub(text: Any) -> Any:
        if isinstance(text, list):
            return [scrub(t) for t in text]
        if isinstance(text, str):
            for s in spellings:
                text = text.replace(s, SCRATCH_PLACEHOLDER)
        return text

    for cell in nb.cells:
        cell.metadata.pop("execution", None)
        for out in cell.get("outputs", []):
            if "text" in out:
                out["text"] = scrub(out["text"])
            for mime, value in out.get("data", {}).items():
                if mime.startswith("text/"):
                    out["data"][mime] = scrub(value)
    nb.metadata.pop("widgets", None)
    nb.metadata[PROVENANCE_KEY] = provenance
    return nb


def execute_notebook(
    path: str | os.PathLike[str],
    *,
    cwd: str | os.PathLike[str] = ".",
    cell_timeout: float = DEFAULT_CELL_TIMEOUT_S,
    env: dict[str, str] | None = None,
    progress: Callable[[str], None] | None = None,
) -> Any:
    """Run a notebook top to bottom in a fresh kernel of this interpreter; return it executed.

    Parameters
    ----------
    path : path-like
        The notebook.
    cwd : path-like
        Working directory of the kernel (the notebooks find the repository from it).
    cell_timeout : float
        Seconds a cell may run (nbclient's ``timeout``).
    env : dict, optional
        Environment of the kernel (default: this process's).
    progress : callable, optional
        Called with a line after each code cell.

    Raises
    ------
    nbclient.exceptions.CellExecutionError
        A cell raised (``allow_errors`` is off).
    nbclient.exceptions.CellTimeoutError
        A cell ran past ``cell_timeout``.

    Examples
    --------
    >>> import nbformat, tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "t.ipynb"
    >>> nbformat.write(nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("6 * 7")]), p)
    >>> execute_notebook(p).cells[0].outputs[0]["data"]["text/plain"]  # doctest: +SKIP
    '42'
    """
    import nbformat
    from jupyter_client.kernelspec import KernelSpecManager
    from jupyter_client.manager import KernelManager
    from nbclient import NotebookClient

    nb = nbformat.read(os.fspath(path), as_version=4)
    with tempfile.TemporaryDirectory(prefix="sacpid-kernel-") as kernels:
        # A kernel spec of this very interpreter: the notebooks run the toolkit (and the
        # packages) that this command records, whatever kernels the machine has installed.
        # C-level writes (PyBullet's "argv[0]=" at every connect, its build-time banner) stay
        # out of the outputs, as the CLI keeps them off its own: the kernel does not capture
        # its file descriptors, and its stdout goes nowhere (stderr stays, for a crash).
        spec = Path(kernels) / _KERNEL
        spec.mkdir()
        argv = [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}",
                "--IPKernelApp.capture_fd_output=False"]  # fmt: skip
        kernel = {"argv": argv, "display_name": "sac-pid-toolkit", "language": "python"}
        (spec / "kernel.json").write_text(json.dumps(kernel))
        ksm = KernelSpecManager(kernel_dirs=[kernels])
        km = KernelManager(kernel_name=_KERNEL, kernel_spec_manager=ksm)
        client = NotebookClient(
            nb,
            km=km,
            timeout=math.ceil(cell_timeout),
            kernel_name=_KERNEL,
            allow_errors=False,
            record_timing=False,
            resources={"metadata": {"path": os.fspath(cwd)}},
        )
        code = [i for i, c in enumerate(nb.cells) if c.cell_type == "code"]
        kernel_io = {"stdout": subprocess.DEVNULL}
        with client.setup_kernel(cwd=os.fspath(cwd), env=env or dict(os.environ), **kernel_io):
            for index, cell in enumerate(nb.cells):
                start = time.monotonic()
                client.execute_cell(cell, index)
                if progress and cell.cell_type == "code":
                    n = code.index(index) + 1
                    seconds = time.monotonic() - start
                    progress(f"cell {index} ({n}/{len(code)} code cells) {seconds:.1f} s")
    # The kernel spec was temporary: name the interpreter's kernel as Jupyter installs it.
    nb.metadata["kernelspec"] = {
        "display_name": "Python 3 (ipykernel)",
        "language": "python",
        "name": "python3",
    }
    return nb


def cmd_notebooks(args: argparse.Namespace) -> int:
    """Handler of ``sacpid notebooks``; returns the exit status (1 when a notebook failed)."""
    from toolkit._io import atomic_write_text
    from toolkit._provenance import __version__, dependency_versions

    if not (math.isfinite(args.cell_timeout) and args.cell_timeout > 0):
        raise ToolkitInputError(f"--cell-timeout must be > 0 s, got {args.cell_timeout:g}")
    paths = select_notebooks(args.src, args.names)
    if Path(args.out).resolve() == Path(args.src).resolve():
        raise ToolkitInputError(
            f"--out {args.out} is the --src folder: the sources stay without outputs"
        )
    try:  # the dev extra's packages, checked before the minutes of work
        import ipykernel  # noqa: F401  (the kernel runs it)
        import nbformat
        from nbclient.exceptions import CellExecutionError, CellTimeoutError, DeadKernelError
    except ImportError as exc:
        raise ToolkitInputError(
            f"sacpid notebooks needs nbclient, nbformat and ipykernel ({exc.name} is missing): "
            "pip install -e '.[dev]'"
        ) from exc
    for p in paths:  # every source readable before the first one runs
        try:
            nbformat.read(os.fspath(p), as_version=4)
        except (OSError, ValueError, KeyError, AttributeError) as exc:
            raise ToolkitInputError(f"{p}: not a readable notebook ({exc})") from exc
    commit = _git_commit()  # the code that runs, read before it runs (see toolkit._provenance)
    argv = sys.argv[1:] if sys.argv[1:] and sys.argv[1] == "notebooks" else None
    command = "sacpid " + shlex.join(argv) if argv else _command(args)
    written: list[dict[str, Any]] = []
    for k, path in enumerate(paths, start=1):
        say = _printer(f"sacpid notebooks: [{k}/{len(paths)}] {path.stem}:")
        say("running")
        started = _dt.datetime.now(_dt.UTC)
        start = time.monotonic()
        with tempfile.TemporaryDirectory(prefix="sacpid-notebook-out-") as scratch:
            try:
                nb = execute_notebook(
                    path,
                    cwd=os.getcwd(),
                    cell_timeout=args.cell_timeout,
                    env=_kernel_env(scratch),
                    progress=say,
                )
            except CellTimeoutError:
                _fail(f"{path}: a cell ran past --cell-timeout {args.cell_timeout:g} s")
                return 1
            except (CellExecutionError, DeadKernelError) as exc:
                _fail(f"{path}: {_last_line(exc)}")
                return 1
            seconds = time.monotonic() - start
            provenance = {
                "command": command,
                "source": path.as_posix(),
                "toolkit_version": __version__,
                "versions": dependency_versions(),
                "git_commit": commit,
                "date": started.isoformat(timespec="seconds"),
                "python": ".".join(map(str, sys.version_info[:3])),
                "cell_timeout_s": args.cell_timeout,
                "seconds": round(seconds, 1),
            }
            normalise(nb, scratch=[scratch, os.path.realpath(scratch)], provenance=provenance)
        nbformat.validate(nb)
        target = Path(args.out) / path.name
        atomic_write_text(target, nbformat.writes(nb) + "\n")
        size = target.stat().st_size
        say(f"wrote {target} ({size / 1e3:.0f} kB) in {seconds:.1f} s")
        written.append({"source": path.as_posix(), "out": target.as_posix(), "bytes": size,
                        "seconds": round(seconds, 1)})  # fmt: skip
    if args.json:
        print(json.dumps({"command": command, "git_commit": commit, "notebooks": written}))
    else:
        width = max(len(w["out"]) for w in written)
        for w in written:
            print(f"{w['out']:{width}}  {w['bytes'] / 1e3:6.0f} kB  {w['seconds']:7.1f} s")
    return 0


# ----------------------------------------------------------------------------- helpers


def _printer(prefix: str) -> Callable[[str], None]:
    """A progress printer: ``prefix line`` on stderr, flushed (a pipe shows it at once)."""

    def say(line: str) -> None:
        print(f"{prefix} {line}", file=sys.stderr, flush=True)

    return say


def _fail(message: str) -> None:
    print(f"sacpid: error: {message}", file=sys.stderr, flush=True)


def _last_line(exc: BaseException) -> str:
    """The exception line of a cell's traceback (nbclient's message is the whole cell)."""
    import re

    text = re.sub(r"\x1b\[[0-9;]*m", "", str(exc)).strip()
    ename, evalue = getattr(exc, "ename", None), getattr(exc, "evalue", None)
    if ename:
        return f"a cell raised {ename}: {evalue}".splitlines()[0]
    return text.splitlines()[-1] if text else type(exc).__name__


def _kernel_env(scratch: str) -> dict[str, str]:
    """The kernel's environment: this one, the scratch folder and this toolkit first on the path.

    One BLAS thread: the analysis works on tiny matrices, where OpenBLAS threads only contend.
    The toolkit's own folder goes first on ``PYTHONPATH`` so that the kernel imports the code
    whose version and commit the copy records, not another installed copy.
    """
    root = str(Path(__file__).resolve().parents[2])
    env = dict(os.environ)
    env["SACPID_NOTEBOOK_OUT"] = scratch
    env["MPLBACKEND"] = "module://matplotlib_inline.backend_inline"
    path = [root, *[p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p and p != root]]
    env["PYTHONPATH"] = os.pathsep.join(path)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(var, "1")
    return env


def _git_commit() -> str | None:
    """The commit of the toolkit's checkout, ``-dirty`` with uncommitted changes; None outside
    git."""
    try:
        res = subprocess.run(
            ["git", "describe", "--always", "--dirty", "--abbrev=12"],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=10,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return res.stdout.strip() or None if res.returncode == 0 else None


def _command(args: argparse.Namespace) -> str:
    parts = ["sacpid", "notebooks", *args.names, "--src", args.src, "--out", args.out]
    if args.cell_timeout != DEFAULT_CELL_TIMEOUT_S:
        parts += ["--cell-timeout", f"{args.cell_timeout:g}"]
    return shlex.join(parts)
