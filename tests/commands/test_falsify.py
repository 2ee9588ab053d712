"""``sacpid falsify``: the schedules it walks are the ones asked for, through the real env and
PyBullet, and its JSON and plot carry their provenance (short runs: about 1 s of gait each)."""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

from toolkit.cli import main
from toolkit.envs.falsify_runs import RunSchedule, run_schedule

ROOT = Path(__file__).resolve().parents[2]
GAIN_SET = "data/gainsets/solo12_scheduled_switching.json"
#: The measures every run reports.
MEASURES = (
    "fell",
    "fell_at_s",
    "blowup",
    "walked_forward",
    "distance_m",
    "speed_m_s",
    "commanded_speed_m_s",
    "speed_ratio",
    "avg_mech_power_w",
    "tracking_rmse_rad",
)


@pytest.fixture(autouse=True)
def _at_root(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ROOT)


def _corner(box: dict, vertex: int) -> list[float]:
    """Vertex ``4 bKp + 2 bKi + bKd`` of a ``{lower, upper}`` box, from the file itself."""
    bits = ((vertex >> 2) & 1, (vertex >> 1) & 1, vertex & 1)
    return [box["upper" if b else "lower"][i] for i, b in enumerate(bits)]


def test_command_walks_the_vertices_asked_for_and_records_provenance(tmp_path: Path) -> None:
    out, plot = tmp_path / "f.json", tmp_path / "f.png"
    argv = ["falsify", "--gainset", GAIN_SET, "--seconds", "1", "--pairs", "6:1",
            "--no-bang-bang", "--json", str(out), "--plot", str(plot), "--quiet"]  # fmt: skip
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        assert main(argv) == 0
    doc = json.loads(out.read_text())
    prov = doc["provenance"]
    assert prov["gain_set"] == {
        "path": GAIN_SET,
        "sha256": hashlib.sha256((ROOT / GAIN_SET).read_bytes()).hexdigest(),
    }
    assert prov["command"].startswith("sacpid falsify") and "--pairs 6:1" in prov["command"]
    assert prov["seed"] == 0 and prov["terrain"] == "flat" and prov["version"]
    assert prov["versions"]["casadi"] == metadata.version("casadi")
    assert "commit" in prov and prov["max_delta_fraction"] == 0.2
    assert [r["name"] for r in doc["runs"]] == ["nominal", "vertex s6/w1"]
    schedule = json.loads((ROOT / GAIN_SET).read_text())["schedule"]
    nominal, vertex = doc["runs"]
    for group in ("HAA", "HFE", "KFE"):
        # Stance vertex 6 = (upper Kp, upper Ki, lower Kd); swing vertex 1 = (lower, lower, upper).
        assert vertex["start_gains"][f"stance_{group}"] == _corner(schedule["stance"][group], 6)
        assert vertex["start_gains"][f"swing_{group}"] == _corner(schedule["swing"][group], 1)
    applied = vertex["applied"]
    assert applied["off_schedule"] == 0.0 and applied["max_step_fraction"] == 0.0
    # The PID ran both phases' gains (stance and swing legs), never anything else.
    assert applied["pid_rows_stance"] > 0 and applied["pid_rows_swing"] > 0
    assert applied["pid_rows_off"] == 0
    for run in doc["runs"]:
        assert set(MEASURES) <= set(run)
        assert run["decisions"] == 50 and run["fallbacks"] == 0 and run["terrain_level"] == 0
        assert run["commanded_speed_m_s"] == 0.25
        assert run["speed_m_s"] == pytest.approx(run["distance_m"] / run["duration_s"])
    assert vertex["walked_forward"] == (not vertex["fell"] and vertex["distance_m"] > 0)
    assert nominal["distance_m"] > 0 and not nominal["fell"]
    summary = doc["summary"]
    assert summary["verdict"] in stdout.getvalue()
    assert summary["all_walk_forward"] == (summary["failed"] == [])
    from PIL import Image

    with Image.open(plot) as img:
        assert (
            json.loads(img.info["Description"])["gain_set"]["sha256"] == prov["gain_set"]["sha256"]
        )


@pytest.mark.parametrize(("kind", "swept"), [("sweep", 1.0), ("flip", 0.2)])
def test_bang_bang_moves_by_the_bound_through_the_action_map(kind: str, swept: float) -> None:
    """Each decision moves every gain by the env's bound (20% of its box), as the delta rule
    says; the sweep crosses the whole box, the flip stays within one step of its corner."""
    row = run_schedule(RunSchedule(kind, 2, 2), gain_set=GAIN_SET, seconds=0.5, max_delta=0.2)
    applied = row["applied"]
    assert applied["off_schedule"] == 0.0
    assert applied["max_step_fraction"] == pytest.approx(0.2, abs=1e-12)
    assert applied["min_swept_fraction"] == pytest.approx(swept, abs=1e-12)
    assert applied["pid_rows_off"] == 0 and row["decisions"] == 25
    start = np.array(list(row["start_gains"].values()))
    assert start.shape == (6, 3) and row["name"] == f"{kind} 2<->5"


def test_a_go1_set_walks_in_go1s_env_and_needs_it(tmp_path: Path) -> None:
    """A Go1 set runs in the env of ``--env-config configs/env_go1.toml`` (its trot's commanded
    speed, its robot's gains); in the default (Solo12) env it is refused, naming the option."""
    go1_set = "data/gainsets/go1_scheduled_switching.json"
    out = tmp_path / "go1.json"
    argv = ["falsify", "--gainset", go1_set, "--env-config", "configs/env_go1.toml",
            "--seconds", "0.4", "--pairs", "7:0", "--no-bang-bang", "--json", str(out),
            "--quiet"]  # fmt: skip
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(argv) == 0
    doc = json.loads(out.read_text())
    assert doc["provenance"]["env_config"] == "configs/env_go1.toml"
    nominal, vertex = doc["runs"]
    assert vertex["name"] == "vertex s7/w0"
    assert set(vertex["start_gains"]) == {
        f"{phase}_{g}" for phase in ("stance", "swing") for g in ("hip", "thigh", "calf")
    }
    assert nominal["commanded_speed_m_s"] == 0.29  # Go1's trot, not Solo12's 0.25 m/s
    assert vertex["applied"]["pid_rows_off"] == 0 and vertex["applied"]["off_schedule"] == 0.0
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert main(["falsify", "--gainset", go1_set, "--seconds", "0.4"]) == 2
    assert "robot 'go1'" in err.getvalue() and "--env-config" in err.getvalue()
    assert len(err.getvalue().strip().splitlines()) == 1
