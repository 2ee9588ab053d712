"""Stance boxes on the contact stance model (toolkit.certify.contact_certificate).

The real Solo12 contact model and real cvxpy; the runs are the cheapest that test each claim
(a degenerate or small box, one payload; the 36-state SDP itself, about two minutes on the
2-core machine, runs only in the shipped results, which are checked here for provenance).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from toolkit.certify.contact_certificate import (
    ASSUMPTIONS,
    common_lyapunov,
    contact_certificate,
    cutting_plane_lyapunov,
    lyapunov_bound,
    motion_loops,
)
from toolkit.certify.gainset import GainSet
from toolkit.certify.sdp import box_vertices
from toolkit.certify.switching import joint_closed_loops
from toolkit.pid import PIDConfig
from toolkit.pid_ss import pid_closed_loop
from toolkit.robots import load_robot
from toolkit.stance_model import contact_stance_model, contact_stance_predictions

ROOT = Path(__file__).resolve().parents[2]
GROUPS = ("HAA", "HFE", "KFE")


@pytest.fixture(scope="module")
def solo():
    robot = load_robot("solo12")
    return robot, contact_stance_model(robot)


def test_motion_loops_keep_every_eigenvalue_but_the_internal_force_ones(solo) -> None:
    robot, model = solo
    gains = np.array([[[10.0, 20.0, 0.44], [8.3, 3.0, 0.68], [4.5, 0.8, 0.23]]])
    reduced, info = motion_loops(model, robot, GROUPS, gains)
    joint = np.zeros((12, 3))
    for i, g in enumerate(GROUPS):
        joint[list(robot.groups[g])] = gains[0, i]
    full, _ = pid_closed_loop(model.ad, model.bd, joint, PIDConfig(dt=model.dt), cy=model.cy)
    ev_full = np.linalg.eigvals(full)
    ev_red = np.linalg.eigvals(reduced[0])
    # The six internal-force integrals sit at exactly 1 and are what the reduction drops.
    assert info["internal_force_directions"] == 6 and reduced.shape == (1, 36, 36)
    assert np.sum(np.abs(ev_full - 1.0) < 1e-9) == 6
    assert info["invariance_residual"] < 1e-9 and info["internal_force_residual"] < 1e-12
    rest = np.sort(np.abs(ev_full[np.abs(ev_full - 1.0) >= 1e-9]))
    assert np.isclose(np.abs(ev_red).max(), rest.max(), rtol=0, atol=1e-9)
    # Every motion eigenvalue is one of the full loop's.
    gaps = np.abs(ev_red[:, None] - ev_full[None, :]).min(axis=1)
    assert gaps.max() < 1e-6


def test_centre_loops_match_the_stance_models_own_radius(solo) -> None:
    # Ki = 0 (no integral state): the reduced loop's radius is spectral_radius's.
    from toolkit.stance_model import spectral_radius

    robot, model = solo
    reduced, info = motion_loops(model, robot, GROUPS, np.array([[[3.0, 0.0, 0.3]] * 3]))
    assert not info["integral"]
    expected = spectral_radius(model, np.tile([3.0, 0.0, 0.3], (12, 1)))
    assert np.isclose(np.abs(np.linalg.eigvals(reduced[0])).max(), expected, atol=1e-9)


def test_a_kd_box_beyond_the_contact_onset_is_not_certified(solo) -> None:
    robot, _ = solo
    kd_high = contact_stance_predictions(robot, "KFE", 0.0)["kd_high"]
    gs = GainSet.provisional("solo12", GROUPS, lower=(3.0, 0.0, 0.3), upper=(3.0, 0.0, 0.3))
    box = (np.array([3.0, 0.0, 0.3]), np.array([3.0, 0.0, 3.0 * kd_high]))
    gs = GainSet(**{**gs.__dict__, "bounds": {**gs.bounds, "KFE": box}})
    res = contact_certificate(gs, robot, payloads=(0.0,), lmi_groups=("KFE",))
    assert res.vertices.shape == (2, 3, 3)  # only KFE's Kd spans a range
    assert not res.fixed_certified and res.fixed[0]["worst_radius"] > 1.0
    assert res.fixed[0]["worst_vertex"]["KFE"][2] == pytest.approx(3.0 * kd_high)
    assert res.fixed[0]["centre_radius"] > 1.0  # 1.5 kd_high at the centre: unstable too
    one = [v for v in res.lmi if v.varying == ("KFE",)]
    assert len(one) == 1 and not one[0].certified and one[0].bound is None
    assert not res.as_dict()["switching"]["certified_all_at_once"]
    everything = [v for v in res.lmi if v.varying == GROUPS]
    assert len(everything) == 1 and everything[0].vertices == 2 and not everything[0].certified
    assert res.affine_error < 1e-9


def test_gains_below_the_onset_are_stable_at_every_payload(solo) -> None:
    robot, _ = solo
    gs = GainSet.provisional("solo12", GROUPS, lower=(2.5, 0.0, 0.25), upper=(3.5, 0.0, 0.35))
    res = contact_certificate(gs, robot, payloads=(0.0, 0.5), lmi_groups=(), all_groups=False)
    # Ki is fixed (lower == upper): 4 vertices per group, each combination once.
    assert res.vertices.shape == (64, 3, 3) and res.radii.shape == (2, 65)
    assert res.fixed_certified and all(r["worst_radius"] < 1 for r in res.fixed)
    assert res.affine_error < 1e-9  # A(K) affine in the gains: the vertices cover the box


def test_common_lyapunov_certifies_a_small_box_and_refuses_a_large_one() -> None:
    # A Solo12-like KFE swing joint (as the repo's LMI tests), the real SDP and its re-check.
    cfg = PIDConfig(dt=0.001)
    small = joint_closed_loops(
        7.7e-4, 2e-3, 0.02, box_vertices((4.5, 0, 0.21), (4.7, 0, 0.23)), cfg, integral=False
    )
    radius = np.abs(np.linalg.eigvals(small)).max()
    p = common_lyapunov(small, 1 - 0.1 * (1 - radius))
    assert p is not None and lyapunov_bound(p, small) < 1.0
    big = joint_closed_loops(
        7.7e-4, 2e-3, 0.02, box_vertices((0.5, 0, 0.01), (40, 0, 1.5)), cfg, integral=False
    )
    assert np.abs(np.linalg.eigvals(big)).max() > 1.0  # a vertex is unstable: no P can exist
    p_big = common_lyapunov(big, 0.999)
    assert p_big is None or lyapunov_bound(p_big, big) >= 1.0


def test_cutting_planes_prove_every_vertex_from_a_subset() -> None:
    # A KFE-like swing joint on an 8 x 8 grid of (Kp, Kd): 64 loops, a few of them in the SDP;
    # the state scaled by the centre loop's Lyapunov matrix, as contact_certificate does.
    import scipy.linalg as sl

    cfg = PIDConfig(dt=0.001)
    grid = [[kp, 0.0, kd] for kp in np.linspace(4.4, 4.8, 8) for kd in np.linspace(0.2, 0.24, 8)]
    mats = joint_closed_loops(7.7e-4, 2e-3, 0.02, np.array(grid), cfg, integral=False)
    centre = joint_closed_loops(
        7.7e-4, 2e-3, 0.02, np.array([[4.6, 0, 0.22]]), cfg, integral=False
    )[0]
    lt = np.linalg.cholesky(sl.solve_discrete_lyapunov(centre.T, np.eye(5))).T
    scaled = lt @ mats @ np.linalg.inv(lt)
    radius = np.abs(np.linalg.eigvals(scaled)).max()
    rounds: list[tuple[int, float]] = []
    p, bound, used = cutting_plane_lyapunov(
        scaled, 1 - 0.1 * (1 - radius), add=2, on_round=lambda n, b: rounds.append((n, b))
    )
    assert p is not None and bound < 1.0 and used < len(mats)
    assert lyapunov_bound(p, scaled) == pytest.approx(bound, abs=1e-12)  # holds at all 64
    # Progress: one report per round, the subset growing, the last one the answer.
    assert rounds and rounds[-1] == (used, bound)
    assert [n for n, _ in rounds] == sorted({n for n, _ in rounds})


def test_progress_reports_each_check_as_it_runs(solo) -> None:
    robot, _ = solo
    gs = GainSet.provisional("solo12", GROUPS, lower=(3, 0, 0.3), upper=(3, 0, 0.3))
    said: list[str] = []
    contact_certificate(
        gs, robot, payloads=(0.0, 0.25), lmi_groups=(), all_groups=False, progress=said.append
    )
    assert len(said) == 2
    assert said[0].startswith("payload 0.00: fixed gains, worst vertex radius 0.")
    assert said[1].startswith("payload 0.25: fixed gains")


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["--contact-certificate"], "needs --gainset"),
        (["--contact-certificate", "--gainset", "{tmp}/none.json"], "no such file"),
        (["--gainset", "data/gainsets/solo12_switching.json"], "needs --contact-certificate"),
        (["--solver", "SCS"], "needs --contact-certificate"),
        (["--all-groups-sdp"], "needs --contact-certificate"),
        (["--contact-certificate", "--stance", "--gainset", "x"], "not allowed with"),
        (
            [
                "--contact-certificate",
                "--gainset",
                "data/gainsets/solo12_switching.json",
                "--payload",
                "3",
            ],
            "[0, 2]",
        ),
        (
            [
                "--contact-certificate",
                "--gainset",
                "data/gainsets/solo12_switching.json",
                "--group",
                "XYZ",
            ],
            "XYZ",
        ),
        (
            [
                "--contact-certificate",
                "--gainset",
                "data/gainsets/solo12_switching.json",
                "--substeps",
                "8",
            ],
            "--substeps",
        ),
        (
            [
                "--contact-certificate",
                "--gainset",
                "data/gainsets/solo12_switching.json",
                "--onset",
                "kd_high",
            ],
            "--onset needs --stance",
        ),
    ],
)
def test_bad_contact_options_exit_2_in_one_line(argv, fragment, tmp_path: Path, run_cli) -> None:
    argv = [a.format(tmp=tmp_path) for a in argv]
    status, _, err = run_cli(["validate", *argv, "--out", str(tmp_path / "c.json")])
    lines = err.strip().splitlines()
    assert status == 2 and len(lines) == 1, err
    assert "Traceback" not in err and fragment.lower() in lines[0].lower(), lines[0]
    assert not (tmp_path / "c.json").exists()


@pytest.mark.parametrize("name", ["switching", "scheduled_switching"])
def test_shipped_results_name_their_gain_set_and_assumptions(name: str) -> None:
    doc = json.loads((ROOT / f"data/results/contact_certificate_solo12_{name}.json").read_text())
    prov = doc["provenance"]
    gainset = ROOT / prov["gain_set"]["path"]
    assert gainset.name == f"solo12_{name}.json"
    assert prov["gain_set"]["sha256"] == hashlib.sha256(gainset.read_bytes()).hexdigest()
    assert prov["command"].startswith("sacpid validate --contact-certificate")
    assert prov["toolkit_version"] and doc["assumptions"] == list(ASSUMPTIONS)
    stored = json.loads(gainset.read_text())["switching_certificate"]
    for g in GROUPS:  # the stance boxes checked are the gain set's own
        box = stored[g]["boxes"]["stance"]
        assert doc["stance_boxes"][g] == {"lower": box["lower"], "upper": box["upper"]}
    radii = np.array(doc["vertex_radii"])
    assert radii.shape == (3, len(doc["vertices"]) + 1)  # every vertex and the centre
    worst = [r["worst_radius"] for r in doc["fixed_gains"]["per_payload"]]
    assert np.allclose(worst, radii[:, :-1].max(axis=1))
    assert doc["fixed_gains"]["certified"] == bool(np.all(radii < 1))
    for v in doc["switching"]["verdicts"]:  # a certified verdict has its re-checked bound < 1
        assert not v["certified"] or v["bound"] < 1.0
    assert (ROOT / prov["plots"][0]).is_file()
