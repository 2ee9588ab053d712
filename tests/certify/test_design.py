"""Stage 4: margin-optimal design and the certified box, re-checked independently."""

from __future__ import annotations

import json
import warnings

import control
import numpy as np
import pytest

from toolkit.certify import FamilyChecker, certify, design_fixed_gains
from toolkit.certify.gainset import HAND_TUNED, load_gain_set, save_gain_set
from toolkit.certify.spec import MarginSpec
from toolkit.cli import main
from toolkit.errors import ToolkitInputError
from toolkit.pid import PIDConfig, pid_transfer_function
from toolkit.plants import LinearizationConfig, linearize
from toolkit.robots import load_robot


@pytest.fixture(scope="module")
def small():
    """Solo12 with a small family (swing, stance, one gait sample, no payloads) for speed."""
    robot = load_robot("solo12")
    fams = linearize(robot, LinearizationConfig(gait_samples=1, payload_fractions=()))
    gs = certify(robot, families=fams, groups=["KFE", "HFE"], samples=300, adversarial_starts=2)
    return robot, fams, gs


def test_box_holds_under_independent_python_control_sampling(small):
    _, fams, gs = small
    rng = np.random.default_rng(12345)  # not the certification seed
    spec = gs.spec
    omega = np.logspace(-1, np.log10(np.pi / 1e-3 * 0.999), 3000)
    for group in gs.groups:
        lo, hi = gs.bounds[group]
        plants = list(fams[group])
        for gains in rng.uniform(lo, hi, (8, 3)):
            c = pid_transfer_function(gains, PIDConfig(dt=1e-3))
            for plant in plants[:: max(1, len(plants) // 8)]:
                loop = c * plant.discrete_tf()
                closed = control.feedback(loop, 1)
                assert np.all(np.abs(control.poles(closed)) < 1.0), (group, gains, plant)
                resp = loop(np.exp(1j * omega * 1e-3))
                ms = np.max(np.abs(1.0 / (1.0 + resp)))
                assert ms <= spec.max_ms * 1.01, (group, gains, plant.operating_point, ms)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    gm, pm, *_ = control.stability_margins(loop)
                # python-control reports GM as a ratio; |dB| must keep the spec's distance.
                assert abs(20 * np.log10(gm)) >= spec.min_gain_margin_db - 0.05
                assert pm >= spec.min_phase_margin_deg - 0.1


def test_nominal_gains_are_optimal_on_the_design_objective(small):
    robot, fams, gs = small
    for group in gs.groups:
        limit = robot.actuators[group].torque_limit
        chk = FamilyChecker(fams[group], gs.spec, limit)
        nominal = gs.nominal[group]
        assert chk.passes(nominal)[0]
        # The hand-tuned gains have Ki = 0; within the same spec the design must do as well.
        assert nominal[1] >= HAND_TUNED[1]
        # No verified random candidate beats it by more than a few percent on Ki.
        rng = np.random.default_rng(7)
        pool = rng.uniform([0, 0, 0], [27.0, 2.0 * nominal[1] + 5.0, 1.35], (1500, 3))
        ok = chk.passes(pool)
        if ok.any():
            assert pool[ok, 1].max() <= 1.05 * nominal[1] + 1e-9


def test_evidence_is_recorded(small):
    _, fams, gs = small
    for group in gs.groups:
        ev = gs.evidence[group]
        assert ev["passed"] and ev["samples"] >= 300 and ev["plants"] == len(fams[group])
        worst = ev["worst"]
        assert worst["ms"]["value"] <= gs.spec.max_ms
        assert abs(worst["gain_margin_db"]["value"]) >= gs.spec.min_gain_margin_db
        assert worst["phase_margin_deg"]["value"] >= gs.spec.min_phase_margin_deg
        assert ev["adversarial"]["worst_ms"] <= gs.spec.max_ms
        assert set(worst["ms"]) == {"value", "gains", "plant"}


def test_round_trip_and_tampering(small, tmp_path):
    gs = small[2]
    path = save_gain_set(gs, tmp_path / "gs.json")
    back = load_gain_set(path, check_plants=False, verify=False)
    np.testing.assert_allclose(back.lower, gs.lower)
    np.testing.assert_allclose(back.nominal_array, gs.nominal_array)
    # Certified on a small family: the full family of the robot has another hash.
    with pytest.raises(ToolkitInputError, match="hash"):
        load_gain_set(path)
    data = json.loads(path.read_text())
    data["schema_version"] = 99
    (tmp_path / "bad_schema.json").write_text(json.dumps(data))
    with pytest.raises(ToolkitInputError, match="schema_version 99"):
        load_gain_set(tmp_path / "bad_schema.json", check_plants=False)
    (tmp_path / "broken.json").write_text("{not json")
    with pytest.raises(ToolkitInputError, match="cannot read"):
        load_gain_set(tmp_path / "broken.json")


def test_hand_edited_bound_is_rejected(tmp_path):
    data = json.loads(open("data/gainsets/solo12.json").read())
    data["bounds"]["KFE"]["upper"][2] = 0.6  # hand-edited Kd bound, past the Ms spec
    edited = tmp_path / "edited.json"
    edited.write_text(json.dumps(data))
    load_gain_set(edited, verify=False)  # parses, and the hash still matches...
    with pytest.raises(ToolkitInputError, match="box of group KFE does not verify"):
        load_gain_set(edited)  # ...but the box no longer meets the spec


def test_infeasible_spec_fails_cleanly(tmp_path, capsys):
    spec = tmp_path / "tight.toml"
    spec.write_text("[spec]\nmax_ms = 1.05\n")
    out = tmp_path / "never.json"
    rc = main(["certify", "--group", "KFE", "--spec", str(spec), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2
    assert "no gains meet the spec for group KFE: best Ms" in err and "> 1.05" in err
    assert not out.exists() and list(tmp_path.iterdir()) == [spec]


def test_design_error_names_group_and_best_ms():
    robot = load_robot("solo12")
    fam = linearize(robot, LinearizationConfig(gait_samples=1, payload_fractions=()))["HAA"]
    with pytest.raises(ToolkitInputError, match=r"group HAA: best Ms [0-9.]+ > 1.1"):
        design_fixed_gains(fam, MarginSpec(max_ms=1.1), grid=(6, 2, 6))


def test_committed_gain_set_loads_and_verifies():
    gs = load_gain_set("data/gainsets/solo12.json")
    assert gs.certified and gs.groups == ("HAA", "HFE", "KFE")
    assert gs.provenance["command"].startswith("sacpid certify")
    assert gs.contains(gs.nominal)
