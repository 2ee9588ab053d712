"""The plots of ``sacpid evaluate --plots``: each PNG carries the evaluation's provenance."""

from __future__ import annotations

import json

from PIL import Image

from toolkit.cli import main


def test_every_evaluate_plot_carries_the_evaluations_provenance(tmp_path, capsys) -> None:
    """Each PNG's ``Description`` text chunk is the JSON file's provenance (command, seeds,
    version, commit), read back from the written file."""
    out, plots = tmp_path / "r.json", tmp_path / "p"
    argv = ["evaluate", "--baselines", "hand", "--episodes", "1", "--seconds", "0.2",
            "--terrain", "flat", "--json", str(out), "--plots", str(plots), "--quiet"]  # fmt: skip
    assert main(argv) == 0, capsys.readouterr().err
    prov = json.loads(out.read_text())["provenance"]
    pngs = sorted(plots.glob("*.png"))
    assert [p.name for p in pngs] == sorted(
        ["power_traces.png", "gain_schedule.png", "torque_variance.png", "paper_claims.png",
         "learning_curves.png"]
    )  # fmt: skip
    for png in pngs:
        with Image.open(png) as im:
            text = dict(im.info)  # its PNG text chunks among them
        embedded = json.loads(text["Description"])
        assert embedded["command"] == prov["command"], png.name
        assert embedded["command"].startswith("sacpid evaluate --baselines hand")
        assert embedded["eval_seeds"] == prov["eval_seeds"] == [10_000, 10_000]
        assert embedded["version"] == prov["version"] and embedded["commit"] == prov["commit"]
        # The JSON's list of the plots is written after they are drawn: all else is the same.
        assert {k: v for k, v in prov.items() if k != "plots"} == embedded
        assert text["Software"] == f"sacpid {prov['version']}"
