"""Sim-versus-model validation (toolkit.sim.validation): PyBullet against the discrete analysis.

Tolerances (see the module docstring of toolkit.sim.validation for the derivation):

* 3% between a measured stability limit and the prediction for PyBullet's own integrator:
  0.5% bisection width, 1e-3 inertia agreement of the rotor model, about 1% finite-window
  bias of the oscillation test. Measured agreement is better than 0.2%.
* The ZOH analysis is *conservative* against PyBullet at one substep (semi-implicit Euler has
  half a sample less lag): predicted <= measured, and by a known margin (Kd +28%, Kp +50-60%).
* At 8 substeps PyBullet is within half a substep of the ZOH plant: the measured limits lie
  within the residual integrator bias (computed, 3.7-5.9%) plus 3% of the analysis.
* With the leg's other joints free, the simulator is checked against its own mass matrix (3%);
  with geared rotors (default) that is within 3% of the armature model, with the ``"links"``
  rotor model the knee is 22% lighter and the analysis' error is the documented -19%.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from toolkit.cli import main
from toolkit.errors import ToolkitInputError
from toolkit.plants import JointPlant
from toolkit.sim.validation import (
    ValidationConfig,
    oscillates,
    plant_polynomials,
    predicted_limit,
    predicted_step,
    step_metrics,
    validate,
    validation_plants,
)

HAND = (3.0, 0.0, 0.3)


@pytest.fixture(scope="module")
def plants(solo12_robot):
    return validation_plants(solo12_robot)


@pytest.fixture(scope="module")
def solo12_robot():
    from toolkit.robots import load_robot

    return load_robot("solo12")


def test_plants_are_the_locked_swing_plants_with_rotor_inertia(plants) -> None:
    for group, plant in plants.items():
        assert plant.operating_point == "swing_locked" and plant.joint == f"FL_{group}"
        assert plant.rotor_inertia == pytest.approx(3.645e-4)
        assert plant.inertia > plant.rotor_inertia
    # notes: M_ii at standing 5.43e-4 (KFE) + N^2 J_r
    assert plants["KFE"].inertia == pytest.approx(5.43e-4 + 3.645e-4, rel=2e-3)


def test_euler_plant_converges_to_zoh(plants) -> None:
    plant = plants["KFE"]
    zoh = np.concatenate(plant_polynomials(plant))
    errors = [
        np.abs(np.concatenate(plant_polynomials(plant, "euler", n)) - zoh).max() for n in (1, 8, 64)
    ]
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 0.02 * errors[0]
    with pytest.raises(ToolkitInputError, match="integrator"):
        plant_polynomials(plant, "rk4")


def test_gain_margin_limit_equals_schur_cohn_bisection(plants) -> None:
    """Kp * 10^(GM/20) of the loop seen by one gain is the exact stability boundary."""
    for plant in plants.values():
        for which in ("kp", "kd"):
            r = predicted_limit(plant, HAND, which)
            assert r["gm_db"] > 0
            assert r["limit_from_gm"] == pytest.approx(r["limit_schur_cohn"], rel=1e-6)
    # The discrete analysis with the control delay puts the KFE chatter boundary at Kd 0.70.
    assert predicted_limit(plants["KFE"], HAND, "kd")["limit_schur_cohn"] == pytest.approx(
        0.703, abs=0.005
    )
    with pytest.raises(ToolkitInputError):
        predicted_limit(plants["KFE"], (3.0, 1.0, 0.3), "kp")


def test_predicted_step_and_metrics() -> None:
    plant = JointPlant("g", "j", "op", 1e-3, 0.0, 2e-3, 0.0, 1e-3)
    y = predicted_step(plant, (3.0, 0.0, 0.03), 0.05, 2000)
    m = step_metrics(y, 1e-3)
    assert m["final"] == pytest.approx(0.05, rel=1e-3)
    # continuous 2nd order (D on the measurement: no zero): zeta = (Kd + b) / (2 sqrt(Kp J))
    # = 0.29 -> 38% overshoot; the delay and filter add lag (less damping), so a little more.
    assert 38.0 < m["overshoot_pct"] < 50.0
    assert 18e-3 < m["rise_time_s"] < 26e-3  # (1 - 0.42 zeta + 2.92 zeta^2) / w_n = 20.6 ms


def test_oscillation_test_is_objective() -> None:
    t = np.arange(400) * 1e-3
    slow = 0.01 * (1 - np.exp(-3 * t))  # a slow step transient alone: not an oscillation
    assert not oscillates(slow + 1e-6 * np.exp(-1 * t) * np.sin(2000 * t), 1e-3, 0.1)[0]
    osc, sigma = oscillates(slow + 1e-6 * np.exp(2 * t) * np.sin(2000 * t), 1e-3, 0.1)
    assert osc and sigma == pytest.approx(2.0, abs=0.1)
    assert oscillates(slow, 1e-3, 0.1, saturated=True)[0]


def test_knee_validation_against_pybullet(solo12_robot) -> None:
    """KFE, the group with the lowest limits: the full check at 1 and 8 substeps."""
    res = validate(solo12_robot, ValidationConfig(groups=("KFE",), step_gains=((3.0, 0.0, 0.03),)))
    kfe = res["groups"]["KFE"]
    assert res["passed"] and kfe["passed"]
    by_sub = {r["substeps"]: r for r in kfe["runs"]}
    for sub, run in by_sub.items():
        for which, lim in run["limits"].items():
            assert abs(lim["rel_error_sim_integrator"]) <= 0.03, (sub, which)
            assert lim["sigma_at_stable"] < 0 <= lim["sigma_at_oscillating"]
        for step in run["steps"]:
            assert not step["saturated"]
            # PyBullet = the integrator-matched linear model, to 1e-4 rad on a 0.05 rad step.
            assert step["max_abs_deviation_sim_integrator_rad"] < 1e-4
    one, eight = by_sub[1]["limits"], by_sub[8]["limits"]
    # One substep: the ZOH analysis is conservative, by the integrator's half-sample lead.
    assert one["kd"]["predicted"] < one["kd"]["measured"]
    assert 0.2 < one["kd"]["rel_error"] < 0.35  # Kd chatter: 0.70 predicted, 0.90 in PyBullet
    assert 0.4 < one["kp"]["rel_error"] < 0.7
    # Eight substeps: PyBullet is close to ZOH and the analysis to within the residual bias.
    for which in ("kp", "kd"):
        lim = eight[which]
        assert abs(lim["rel_error"]) <= lim["integrator_bias"] + 0.03
        assert abs(lim["rel_error"]) < 0.1
    # Free leg (other joints free): PyBullet matches its own mass matrix; with geared rotors
    # the free knee is within 3% of the armature model's (the physical N J_r coupling), so the
    # analysis stays conservative and, near ZOH (8 substeps), close.
    for sub, run in by_sub.items():
        free = run["free_leg"]["kd"]
        assert abs(free["rel_error_sim_integrator"]) <= 0.03, sub
        assert abs(free["rel_error_model_sim_integrator"]) <= 0.03, sub
        assert 0.97 < free["inertia_sim"] / free["inertia_model"] < 1.03
        assert free["analysis_conservative"]
    assert 0.0 < by_sub[8]["free_leg"]["kd"]["rel_error"] < 0.06
    # The hand gains lie far inside every limit.
    assert one["kd"]["predicted"] > 2 * HAND[2] and one["kp"]["predicted"] > 30 * HAND[0]


def test_links_rotor_model_lightens_the_free_knee(solo12_robot) -> None:
    """The ``"links"`` rotor model: the free knee is 22% lighter than the armature model's,
    and near ZOH the simulator chatters ~19% below the analysis' Kd (documented, sim.world)."""
    cfg = ValidationConfig(groups=("KFE",), substeps=(8,), rotor_inertia="links",
                           step_gains=((3.0, 0.0, 0.3),))  # fmt: skip
    free = validate(solo12_robot, cfg)["groups"]["KFE"]["runs"][0]["free_leg"]["kd"]
    assert abs(free["rel_error_sim_integrator"]) <= 0.03  # PyBullet = its own mass matrix
    assert 0.74 < free["inertia_sim"] / free["inertia_model"] < 0.82
    assert free["rel_error"] == pytest.approx(-0.19, abs=0.03)
    assert not free["analysis_conservative"]


def test_validate_command_writes_json(tmp_path, capsys) -> None:
    out = tmp_path / "v.json"
    args = ["validate", "--group", "HAA", "--substeps", "1", "--out", str(out), "--json"]
    assert main(args) == 0
    printed = json.loads(capsys.readouterr().out)
    doc = json.loads(out.read_text())
    assert printed["passed"] and doc["passed"]
    prov = doc["provenance"]
    assert {"command", "config", "seed", "toolkit_version", "date"} <= set(prov)
    assert prov["config"]["substeps"] == [1]
    rows = doc["summary"]
    assert {r["check"] for r in rows} >= {"kp limit", "kd limit", "step rise_time_s"}
    for r in rows:
        assert r["group"] == "HAA" and isinstance(r["passed"], bool)
        assert math.isfinite(r["measured"]) and math.isfinite(r["predicted"])
    assert main(["validate", "--group", "XYZ", "--out", str(out)]) == 2
