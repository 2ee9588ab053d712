"""Stage 4b: stance and swing boxes per group, and the dwell-time certificate of switching."""

from __future__ import annotations

import dataclasses
import warnings

import control
import numpy as np
import pytest

from toolkit.certify import FamilyChecker, certify
from toolkit.certify import schedule as schedule_module
from toolkit.certify.gainset import GainSet, _verify_boxes
from toolkit.certify.schedule import phase_samples, schedule_gain_set
from toolkit.errors import ToolkitInputError
from toolkit.pid import PIDConfig, pid_transfer_function
from toolkit.plants import PHASES, LinearizationConfig, linearize
from toolkit.robots import load_robot


@pytest.fixture(scope="module")
def small():
    """KFE of Solo12 over a small family (swing, stance, one gait sample, no payloads)."""
    robot = load_robot("solo12")
    fams = linearize(robot, LinearizationConfig(gait_samples=1, payload_fractions=()))
    gs = certify(robot, families=fams, groups=["KFE"], samples=200, adversarial_starts=1)
    sched = schedule_gain_set(gs, robot, fams, samples=200, adversarial_starts=1, dwell_points=10)
    return robot, fams, gs, sched


def test_phase_boxes_contain_the_nominal_and_widen_the_swing_box(small):
    _, _, gs, sched = small
    nominal = gs.nominal["KFE"]
    for phase in PHASES:
        lo, hi = sched.schedule[phase]["KFE"]
        assert np.all(lo <= nominal) and np.all(nominal <= hi), phase
    common_lo = gs.bounds["KFE"][0]
    swing_lo = sched.schedule["swing"]["KFE"][0]
    # Free of the loaded stance plants, the swing box reaches far lower stiffness and damping.
    assert swing_lo[0] < 0.5 * common_lo[0] and swing_lo[2] < 0.8 * common_lo[2]
    assert sched.bounds["KFE"][0].tolist() == common_lo.tolist()  # common box unchanged
    dwell = sched.evidence["schedule"]["dwell"]["KFE"]
    assert dwell["switching_certified"] and dwell["max_dwell_samples"] <= dwell["phase_samples"]
    assert dwell["phase_samples"] == 225 and dwell["decision_samples"] == 20


def test_swing_box_holds_under_independent_python_control_sampling(small):
    _, fams, _, sched = small
    rng = np.random.default_rng(2024)  # not the certification seed
    lo, hi = sched.schedule["swing"]["KFE"]
    swing = list(fams["KFE"].phase("swing"))
    omega = np.logspace(-1, np.log10(np.pi / 1e-3 * 0.999), 3000)
    for gains in rng.uniform(lo, hi, (6, 3)):
        c = pid_transfer_function(gains, PIDConfig(dt=1e-3))
        for plant in swing[:: max(1, len(swing) // 6)]:
            loop = c * plant.discrete_tf()
            assert np.all(np.abs(control.poles(control.feedback(loop, 1))) < 1.0)
            ms = np.max(np.abs(1.0 / (1.0 + loop(np.exp(1j * omega * 1e-3)))))
            assert ms <= sched.spec.max_ms * 1.01, (gains, plant.operating_point, ms)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                gm, pm, _, _, wgc, _ = control.stability_margins(loop, returnall=True)
            assert np.min(np.abs(20 * np.log10(gm))) >= sched.spec.min_gain_margin_db - 0.05
            pm_min = _min_pm_on_unit_circle(loop, pm, wgc)
            assert pm_min >= sched.spec.min_phase_margin_deg - 0.1


def _min_pm_on_unit_circle(loop, pm: np.ndarray, wgc: np.ndarray) -> float:
    """Smallest phase margin over python-control's gain crossovers where its own evaluation
    gives |L| = 1. Its discrete 'poly' method also keeps roots of |num|^2 = |den|^2 up to
    eps**(1/n) (about 0.03) off the unit circle: at the high-Ki, low-Kp corner of a swing box
    it reports |L| = 1 twice near 17 rad/s at about 44 deg where |L| is 6-8 (see
    tests/test_margins.py::test_solo12_swing_knee_touch_is_python_control_s). A real touch
    (|L| = 1 at a double root) is kept."""
    pm, wgc = np.atleast_1d(pm), np.atleast_1d(wgc)
    mag = np.abs(loop(np.exp(1j * wgc * loop.dt)))
    kept = pm[np.abs(mag - 1) < 1e-6]
    return float(kept.min()) if len(kept) else float("inf")


def test_swing_box_fails_on_the_stance_plants(small):
    """The schedule is what buys the width: the swing box's low corner is not stance-safe."""
    robot, fams, _, sched = small
    lo, _ = sched.schedule["swing"]["KFE"]
    limit = sched.spec.limit_for(float(robot.actuators["KFE"].torque_limit))
    assert FamilyChecker(fams["KFE"].phase("swing"), sched.spec, limit).passes(lo)[0]
    assert not FamilyChecker(fams["KFE"].phase("stance"), sched.spec, limit).passes(lo)[0]


def test_verification_rejects_a_hand_edited_phase_box(small):
    _, fams, _, sched = small
    _verify_boxes(sched, fams, 30, "sched")  # verifies as certified
    lo, hi = sched.schedule["swing"]["KFE"]
    stance_lo, stance_hi = sched.schedule["stance"]["KFE"]
    edited = dataclasses.replace(
        sched,
        schedule={
            "swing": {"KFE": (lo * [0.2, 1, 0.2], hi)},
            "stance": {"KFE": (stance_lo, stance_hi)},
        },
    )
    with pytest.raises(ToolkitInputError, match="swing box of group KFE does not verify"):
        _verify_boxes(edited, fams, 30, "edited")


def test_bad_inputs_are_refused(small, monkeypatch):
    robot, fams, gs, sched = small
    with pytest.raises(ToolkitInputError, match="already scheduled"):
        schedule_gain_set(sched, robot, fams)
    provisional = GainSet.provisional("solo12", ("KFE",))
    with pytest.raises(ToolkitInputError, match="only a certified gain set"):
        schedule_gain_set(provisional, robot, fams)
    other = linearize(robot, LinearizationConfig(gait_samples=2, payload_fractions=()))
    with pytest.raises(ToolkitInputError, match="plant hash"):
        schedule_gain_set(gs, robot, other)
    # A gait whose phases are shorter than the certified dwell: refused, nothing returned.
    monkeypatch.setattr(schedule_module, "phase_samples", lambda families: 1)
    with pytest.raises(ToolkitInputError, match="needs a dwell of"):
        schedule_gain_set(gs, robot, fams, samples=200, adversarial_starts=1, dwell_points=5)


def test_phase_samples_follow_the_gait(small):
    _, fams, _, _ = small
    trot = fams.config.trot
    assert phase_samples(fams) == round(min(trot.duty, 1 - trot.duty) * trot.period / 1e-3)


def test_committed_scheduled_gain_set_loads_and_verifies():
    from toolkit.certify.gainset import load_gain_set

    gs = load_gain_set("data/gainsets/solo12_scheduled.json")  # phase boxes re-verified
    assert gs.certified and gs.scheduled and gs.provenance["command"].startswith("sacpid certify")
    common = load_gain_set("data/gainsets/solo12.json")
    np.testing.assert_array_equal(gs.nominal_array, common.nominal_array)
    np.testing.assert_array_equal(gs.lower, common.lower)
    np.testing.assert_array_equal(gs.upper, common.upper)
    for phase in PHASES:
        assert gs.contains(gs.nominal, phase)
    assert np.all(gs.phase_lower("swing")[:, 0] < gs.lower[:, 0])  # wider where it pays
    for g, cert in gs.evidence["schedule"]["dwell"].items():
        assert cert["switching_certified"], g


def test_certify_command_tables_the_schedule(small):
    from toolkit.commands.certify import _schedule_table, schedule_rows

    _, _, gs, sched = small
    assert schedule_rows(gs) == []  # an unscheduled set has no schedule table
    rows = schedule_rows(sched)
    assert [(r["group"], r["phase"]) for r in rows] == [("KFE", "stance"), ("KFE", "swing")]
    swing = rows[1]
    np.testing.assert_allclose(swing["lower"], sched.schedule["swing"]["KFE"][0])
    cert = sched.evidence["schedule"]["dwell"]["KFE"]
    assert swing["max_dwell_samples"] == cert["max_dwell_samples"]
    text = _schedule_table(rows)
    assert "swing" in text and str(cert["max_dwell_samples"]) in text
