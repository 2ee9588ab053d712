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


def test_agent_step_ticks_are_short_enough_to_stay_apart() -> None:
    """A 200k-step run's ticks read 0, 50k, ... (its plain numbers ran into each other)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from toolkit.rl.result_plots import agent_steps_axis, steps_label

    table = {0: "0", 250: "250", 1000: "1k", 2500: "2.5k", 200_000: "200k", 1_200_000: "1.2M"}
    assert {x: steps_label(x) for x in table} == table
    fig, ax = plt.subplots()
    ax.plot([0, 200_000], [0, 1])
    agent_steps_axis(ax)
    fig.canvas.draw()
    labels = [t.get_text() for t in ax.get_xticklabels() if t.get_text()]
    plt.close(fig)
    assert ax.get_xlabel() == "agent steps"
    assert "200k" in labels and all(len(t) <= 5 for t in labels), labels
