"""Tests of ``sacpid simulate`` (toolkit.commands.simulate): real PyBullet runs, short horizons."""

from __future__ import annotations

import json

import numpy as np
import pytest

from toolkit.certify.gainset import GainSet, save_gain_set
from toolkit.cli import main
from toolkit.commands.simulate import JSON_KEYS, joint_gains, parse_gains
from toolkit.errors import ToolkitInputError
from toolkit.robots import load_robot


def _run_json(capsys, *args: str) -> dict:
    assert main(["simulate", *args, "--json"]) == 0
    out = capsys.readouterr().out
    return json.loads(out)


def test_json_has_exactly_the_issue_keys(capsys) -> None:
    d = _run_json(capsys, "--seconds", "0.5", "--seed", "3")
    assert tuple(d) == JSON_KEYS
    assert d["fell"] is False
    assert 0.5 < d["avg_mech_power_w"] < 20.0
    assert d["avg_elec_power_w"] > d["avg_mech_power_w"]  # copper losses dominate on Solo12
    assert 0.05 < d["tracking_rmse_rad"] < 0.25  # pure PD sags (prototype: 0.137 rad)
    assert d["distance_m"] > 0.01 and d["cot"] > 0
    assert 1.0 < d["id_floor_power_w"] < 3.0


def test_explicit_gains_and_feedforward_on_rough_ground(capsys) -> None:
    d = _run_json(
        capsys, "--gains", "3,0,0.3", "--terrain", "rough:2", "--seconds", "0.5",
        "--feedforward", "static",
    )  # fmt: skip
    assert d["fell"] is False
    assert d["tracking_rmse_rad"] < 0.05  # the static feedforward carries the load


def test_human_output_names_every_figure(capsys) -> None:
    assert main(["simulate", "--seconds", "0.2"]) == 0
    out = capsys.readouterr().out
    for label in ("mechanical power", "electrical power", "cost of transport", "RMSE",
                  "roll-pitch variance", "distance", "fell", "inverse-dynamics floor"):  # fmt: skip
        assert label in out


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--gains", "3,nan,0.3"], "ki must be finite, got nan"),
        (["--gains", "3,0,-0.3"], "kd must be >= 0, got -0.3"),
        (["--gains=-1,0,0.3"], "kp must be >= 0, got -1"),
        (["--gains", "3,0"], "'3,0'"),
        (["--gains", "fast"], "'fast'"),
        (["--terrain", "ice"], "'ice'"),
        (["--terrain", "rough:9"], "got 9"),
        (["--seconds", "nan"], "--seconds"),
        (["--seconds", "-1"], "--seconds"),
        (["--gains", "nominal", "--gainset", "/nonexistent/gs.json"], "/nonexistent/gs.json"),
        (["--gif", "out.png"], "out.png"),
    ],
)
def test_bad_input_exits_2_naming_the_value(capsys, args, needle) -> None:
    assert main(["simulate", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sacpid: error:") and needle in err[0]


def test_parse_gains() -> None:
    assert parse_gains(" HAND ") == "hand"
    assert parse_gains("1, 0.5, 0.1") == (1.0, 0.5, 0.1)
    with pytest.raises(ToolkitInputError, match="inf"):
        parse_gains("inf,0,0")


def test_per_group_gains_map_to_joints() -> None:
    robot = load_robot("solo12")
    g = joint_gains(robot, {"HAA": (1, 0, 0.1), "HFE": (2, 0.5, 0.2), "KFE": (3, 0, 0.3)})
    for j, name in enumerate(robot.joint_names):
        expected = {"HAA": (1, 0, 0.1), "HFE": (2, 0.5, 0.2), "KFE": (3, 0, 0.3)}
        assert g.as_array()[j].tolist() == list(map(float, expected[robot.group_of(name)]))
    with pytest.raises(ToolkitInputError, match="KFE"):
        joint_gains(robot, {"HAA": (1, 0, 0.1), "HFE": (2, 0, 0.2)})


def test_nominal_gains_from_a_gain_set_file(tmp_path, capsys) -> None:
    from toolkit.plants import linearize

    robot = load_robot("solo12")
    groups = robot.group_names
    nominal = {"HAA": [3.0, 0.0, 0.3], "HFE": [4.0, 0.0, 0.35], "KFE": [3.0, 0.0, 0.25]}
    gs = GainSet(
        robot="solo12", groups=groups,
        bounds={g: (np.array(v) * [0.5, 1, 0.5], np.array(v) * [1.5, 1, 1.5])
                for g, v in nominal.items()},
        nominal=nominal, hand_tuned={g: [3.0, 0.0, 0.3] for g in groups},
        plant_hash=linearize(robot).hash(), certified=False,
    )  # fmt: skip
    path = save_gain_set(gs, tmp_path / "solo12.json")
    # An uncertified file needs --uncertified (issue 14), and the run says so on stderr.
    assert main(["simulate", "--gains", "nominal", "--gainset", str(path), "--seconds", "0.3"]) == 2
    assert "--uncertified" in capsys.readouterr().err
    args = ["simulate", "--gains", "nominal", "--gainset", str(path), "--uncertified"]
    assert main([*args, "--seconds", "0.3", "--json"]) == 0
    out, err = capsys.readouterr()
    d = json.loads(out)
    assert d["fell"] is False and tuple(d) == JSON_KEYS
    assert "UNCERTIFIED" in err


def test_gif_is_written(tmp_path, capsys) -> None:
    from PIL import Image

    out = tmp_path / "trot.gif"
    assert main(["simulate", "--seconds", "0.2", "--gif", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    with Image.open(out) as im:
        # 0.3 s standing is not filmed; 1 s skip + 0.2 s measured at 20 fps: 24 frames
        assert im.n_frames == 24 and im.size == (320, 240)
        frame = np.asarray(im.convert("RGB"))
        assert frame.std() > 10  # a rendered scene, not a blank image
    assert not list(tmp_path.glob(".trot.gif.*"))  # no temporary left behind


def test_baseline_writes_runs_summary_and_provenance(tmp_path, capsys) -> None:
    out = tmp_path / "baseline.json"
    args = ["simulate", "--baseline", str(out), "--baseline-seeds", "0", "1", "--seconds", "0.3"]
    assert main([*args, "--gainset", str(tmp_path / "absent.json"), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    doc = json.loads(out.read_text())
    assert printed["out"] == str(out)
    prov = doc["provenance"]
    assert prov["seeds"] == [0, 1] and prov["terrains"] == ["flat", "rough:2"]
    assert {"command", "toolkit_version", "date"} <= set(prov) and "not found" in prov["nominal"]
    assert len(doc["runs"]) == 4 and {r["seed"] for r in doc["runs"]} == {0, 1}
    for row in doc["summary"]:
        assert row["gains"] == "hand" and row["falls"] == 0 and row["walked_forward"]
        assert row["avg_mech_power_w"]["min"] <= row["avg_mech_power_w"]["mean"]
