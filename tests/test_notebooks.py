"""Every ``notebooks/*.ipynb`` runs top to bottom, and is committed with its outputs stripped.

Notebooks are found on disk, so one added later is picked up without editing this file. Each
runs in a fresh kernel of this interpreter (the venv's Python, through a kernel spec written to
a temporary directory, whatever kernels the machine has installed), with the repository root
as working directory and ``SACPID_NOTEBOOK_OUT`` pointing to a temporary directory for what
it writes. No test here has a wall-clock deadline (a loaded machine only makes it slower): a
cell is stopped only by a hang guard of :data:`HANG_GUARD_S`, and the time taken is printed.
"""

from __future__ import annotations

import json
import re
import sys
import time
from pathlib import Path

import nbformat
import pytest
from jupyter_client.kernelspec import KernelSpecManager
from jupyter_client.manager import KernelManager
from nbclient import NotebookClient
from nbclient.exceptions import CellExecutionError

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
#: A cell still running after this long is taken to hang (not a speed requirement), s.
HANG_GUARD_S = 1800
KERNEL = "sacpid-test-venv"
_ANSI = re.compile(r"\x1b\[[0-9;]*m")


def _ids(paths: list[Path]) -> list[str]:
    return [p.stem for p in paths]


@pytest.fixture(scope="module")
def kernel_spec_manager(tmp_path_factory) -> KernelSpecManager:
    """A kernel spec that runs ipykernel with this very interpreter (the venv's)."""
    kernels = tmp_path_factory.mktemp("kernels")
    spec = kernels / KERNEL
    spec.mkdir()
    (spec / "kernel.json").write_text(
        json.dumps(
            {
                "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
                "display_name": "sac-pid-toolkit test kernel",
                "language": "python",
            }
        )
    )
    return KernelSpecManager(kernel_dirs=[str(kernels)])


def test_notebooks_are_found():
    """The runner sees the notebooks this project ships (it globs, so later ones join)."""
    assert "02_bode_and_margin_report" in _ids(NOTEBOOKS)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids(NOTEBOOKS))
def test_outputs_stripped(path: Path):
    """Committed notebooks carry no outputs, execution counts or widget state."""
    nb = json.loads(path.read_text())
    dirty = [
        i
        for i, cell in enumerate(nb["cells"])
        if cell["cell_type"] == "code" and (cell.get("outputs") or cell.get("execution_count"))
    ]
    assert not dirty, f"{path.name}: cells {dirty} have outputs; strip them before committing"
    timed = [i for i, cell in enumerate(nb["cells"]) if "execution" in cell.get("metadata", {})]
    assert not timed, f"{path.name}: cells {timed} carry execution timestamps in their metadata"
    assert "widgets" not in nb.get("metadata", {}), f"{path.name}: widget state in metadata"


def execute(path: Path, ksm: KernelSpecManager) -> tuple[nbformat.NotebookNode, float]:
    """Run a notebook top to bottom; returns it with the seconds taken."""
    nb = nbformat.read(path, as_version=4)
    km = KernelManager(kernel_name=KERNEL, kernel_spec_manager=ksm)
    client = NotebookClient(
        nb,
        km=km,
        timeout=HANG_GUARD_S,
        kernel_name=KERNEL,
        allow_errors=False,
        resources={"metadata": {"path": str(ROOT)}},
    )
    start = time.monotonic()
    with client.setup_kernel(cwd=str(ROOT)):
        for index, cell in enumerate(nb.cells):
            try:
                client.execute_cell(cell, index)
            except CellExecutionError as exc:
                tail = "\n".join(_ANSI.sub("", str(exc)).strip().splitlines()[-12:])
                pytest.fail(f"{path.name}: cell {index} raised:\n{tail}", pytrace=False)
    return nb, time.monotonic() - start


@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids(NOTEBOOKS))
def test_notebook_runs(path: Path, kernel_spec_manager, tmp_path, monkeypatch):
    """Each notebook runs top to bottom without an error."""
    monkeypatch.setenv("SACPID_NOTEBOOK_OUT", str(tmp_path))
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    # One BLAS thread: the analysis works on tiny matrices, where OpenBLAS threads only
    # contend (scipy's expm of a 3x3 was 100x slower with them on the shared 2-core machine).
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        monkeypatch.setenv(var, "1")
    nb, seconds = execute(path, kernel_spec_manager)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert all(c.execution_count for c in code), f"{path.name}: some cells did not run"
    errors = [o for c in code for o in c.outputs if o.output_type == "error"]
    assert not errors, f"{path.name}: {errors[0].ename}: {errors[0].evalue}"
    print(f"{path.name}: {seconds:.1f} s")
    if path.stem == "02_bode_and_margin_report":
        images = [o for c in code for o in c.outputs if "image/png" in o.get("data", {})]
        assert len(images) >= 5, f"expected the 5 plots inline, got {len(images)} images"
        report = tmp_path / "solo12_notebook.html"
        assert report.exists(), "the notebook did not write its HTML report"
        html = report.read_text()
        for group in ("HAA", "HFE", "KFE"):
            assert f'id="{group}-bode"' in html and f'id="{group}-margins-table"' in html


def test_energy_results_notebook_shows_the_latest_results(kernel_spec_manager):
    """Notebook 04 prints the latest round's numbers, the ones the README is generated from."""
    sys.path.insert(0, str(ROOT / "docs" / "hooks"))
    import docs_headline

    path = ROOT / "notebooks" / "04_energy_results.ipynb"
    nb, _ = execute(path, kernel_spec_manager)
    text = "\n".join(
        o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
    )
    assert "rl_eval_ff_tunedinit_48k_confirm.json" in text  # every round listed, the last too
    rows = docs_headline.headline_rows(ROOT)
    lines = [line for line in text.splitlines() if line.startswith(("paper ", "feedforward "))]
    assert len(lines) == len(rows)
    for line, r in zip(lines, rows, strict=True):
        h = r["headline"]
        assert ("one policy" in line) == (h.kind == "shipped policy")
        assert f"{r['values']['avg_mech_power_w']['mean']:10.3f}" in line
        for m in ("avg_mech_power_w", "tracking_rmse_rad", "cot"):
            assert f"{r['relative']['hand'][m][0]:+7.1f}%" in line
    # every committed suite is listed with its table and plot
    suites = sorted(p.name for p in (ROOT / "data" / "results").glob("suite_*.json"))
    for name in suites:
        assert f"== {name}:" in text
    # the figures drew (two bar charts, the gain schedules, one plot per suite), no error output
    images = [o for c in nb.cells for o in c.get("outputs", []) if "image/png" in o.get("data", {})]
    assert len(images) == 3 + len(suites)
