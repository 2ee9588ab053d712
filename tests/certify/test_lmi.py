"""Switched-system LMI certificate (toolkit.certify.lmi, toolkit.certify.sdp)."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
from numpy.testing import assert_allclose

from toolkit.certify.falsify import falsify_boxes, sequence_growth
from toolkit.certify.lmi import (
    NoCertificateError,
    box_vertices,
    certify_switching,
    largest_certified_box,
    trot_phase_samples,
    verify_certificate,
    vertex_closed_loops,
)
from toolkit.certify.sdp import LyapunovProgram
from toolkit.certify.switching import joint_closed_loops
from toolkit.errors import ToolkitInputError
from toolkit.pid import PIDConfig
from toolkit.plants import JointPlant, PlantFamily

CFG = PIDConfig(dt=0.001)
#: Solo12-like KFE plants: two stance (open-loop unstable, heavy) and two swing (light).
FAMILY = PlantFamily(
    "KFE",
    (
        JointPlant("KFE", "FL_KFE", "stance", 0.0073, -2.0, 2e-3, 3.6e-4, 0.001, True),
        JointPlant("KFE", "FL_KFE", "stance+50%", 0.0092, -0.65, 2e-3, 3.6e-4, 0.001, True),
        JointPlant("KFE", "FL_KFE", "swing", 0.00077, 0.020, 2e-3, 3.6e-4, 0.001),
        JointPlant("KFE", "FL_KFE", "swing_locked", 0.00091, 0.030, 2e-3, 3.6e-4, 0.001),
    ),
    0.001,
)
NOMINAL = (4.6, 13.0, 0.22)
#: Small boxes about the nominal gains, Ki floor well above 0.
BOXES = {"stance": ((4.5, 12.0, 0.215), (4.7, 14.0, 0.225)), "swing": ((4.5, 12.0, 0.215),
         (4.7, 14.0, 0.225))}  # fmt: skip


@pytest.fixture(scope="module")
def cert():
    return certify_switching(FAMILY, BOXES, bisection_steps=3)


@pytest.mark.parametrize("plant", FAMILY.plants[::2], ids=lambda p: p.operating_point)
def test_closed_loop_is_affine_in_the_gains(plant):
    rng = np.random.default_rng(1)
    k1, k2 = rng.uniform((0.5, 0.1, 0.05), (10, 200, 1.0), size=(2, 3))
    lam = 0.3
    a = joint_closed_loops(plant.inertia, plant.damping, plant.stiffness,
                           [k1, k2, lam * k1 + (1 - lam) * k2], CFG)  # fmt: skip
    assert_allclose(a[2], lam * a[0] + (1 - lam) * a[1], rtol=0, atol=1e-12)
    # Hence an interior point is the trilinear blend of the 8 vertex loops.
    lo, hi = np.array([1.0, 2.0, 0.1]), np.array([3.0, 50.0, 0.4])
    t = rng.uniform(size=3)
    verts = vertex_closed_loops([("p", plant.inertia, plant.damping, plant.stiffness)], lo, hi,
                                CFG)[0]  # fmt: skip
    weights = [np.prod([ti if c else 1 - ti for ti, c in zip(t, bits, strict=True)])
               for bits in itertools.product((0, 1), repeat=3)]  # fmt: skip
    inner = joint_closed_loops(plant.inertia, plant.damping, plant.stiffness,
                               [lo + t * (hi - lo)], CFG)[0]  # fmt: skip
    assert_allclose(np.tensordot(weights, verts, axes=1), inner, rtol=0, atol=1e-12)
    assert box_vertices(lo, hi).shape == (8, 3)


def test_certificate_proves_decay_and_records_its_model(cert):
    assert 0 < cert.rho < 1
    assert cert.phases == ("stance", "swing")
    assert 0 < cert.cycle_factor < 1
    samples = trot_phase_samples()
    assert cert.switching["phase_samples"] == samples == {"stance": 225, "swing": 225}
    assert cert.switching["ki_floor"] == {"stance": 12.0, "swing": 12.0}
    assert cert.switching["decision_samples"] == 20
    assert cert.solver == "CLARABEL" and cert.solve_seconds > 0
    # The decay rate is C^(1 / (2 (N + M))) and each phase contracts its own norm.
    assert_allclose(cert.rho, cert.cycle_factor ** (1 / 900), rtol=1e-9)
    for ph in cert.phases:
        assert cert.lyapunov[ph].shape == (2, 6, 6)
        assert np.all(cert.phase_rho[ph] < 1)
        assert cert.residuals[ph].shape == (2, 8) and cert.residuals[ph].min() >= -1e-12
        # No quadratic certificate beats the spectral radius of a vertex.
        mats = vertex_closed_loops(cert.plants[ph], *cert.boxes[ph], CFG)
        assert np.all(cert.phase_rho[ph] >= np.abs(np.linalg.eigvals(mats)).max(axis=(1, 2)))
    verify_certificate(cert)


def test_falsifier_finds_no_growth_faster_than_the_proven_decay(cert):
    worst = falsify_boxes(FAMILY, cert.boxes, CFG, sweeps=1)
    assert set(worst) == {"sample", "decision", "random", "gait"}
    for g in worst.values():
        assert g.growth <= cert.rho * (1 + 1e-9), g


def test_a_wrong_lyapunov_matrix_is_refused(cert):
    lyap = dict(cert.lyapunov)
    wrong = lyap["swing"].copy()
    wrong[0] = np.eye(6)
    bad = dataclasses.replace(cert, lyapunov={**lyap, "swing": wrong})
    with pytest.raises(ToolkitInputError, match="vertex inequality"):
        verify_certificate(bad)
    perturbed = lyap["stance"].copy()
    perturbed[1] = perturbed[1] * np.outer([1, 1, 1, 1, 1.3, 1], [1, 1, 1, 1, 1.3, 1])
    with pytest.raises(ToolkitInputError):
        verify_certificate(dataclasses.replace(cert, lyapunov={**lyap, "stance": perturbed}))
    # The matrices are homogeneous together, not one by one: the coupling lives in their ratio.
    verify_certificate(dataclasses.replace(cert, lyapunov={ph: 10 * p for ph, p in lyap.items()}))
    one = lyap["stance"].copy()
    one[0] = 10 * one[0]
    with pytest.raises(ToolkitInputError, match=r"phase-switching|decay rate"):
        verify_certificate(dataclasses.replace(cert, lyapunov={**lyap, "stance": one}))
    indefinite = lyap["stance"].copy()
    indefinite[0] = -indefinite[0]
    with pytest.raises(ToolkitInputError, match="positive definite"):
        verify_certificate(dataclasses.replace(cert, lyapunov={**lyap, "stance": indefinite}))


@pytest.mark.parametrize("factor", [0.999, 1.001])
def test_an_edited_decay_rate_is_refused(cert, factor):
    with pytest.raises(ToolkitInputError, match="decay rate"):
        verify_certificate(dataclasses.replace(cert, rho=cert.rho * factor))


def test_edited_phase_factors_cycle_bound_or_box_are_refused(cert):
    smaller = {ph: r * 0.9999 for ph, r in cert.phase_rho.items()}
    with pytest.raises(ToolkitInputError, match="vertex inequality"):
        verify_certificate(dataclasses.replace(cert, phase_rho=smaller))
    with pytest.raises(ToolkitInputError, match="phase-switching"):
        verify_certificate(dataclasses.replace(cert, cycle_factor=cert.cycle_factor * 0.99))
    with pytest.raises(ToolkitInputError, match="not in"):
        verify_certificate(dataclasses.replace(cert, rho=1.0))
    wider = {**cert.boxes, "swing": ((0.8, 12.0, 0.1), (4.7, 55.0, 0.225))}
    with pytest.raises(ToolkitInputError):
        verify_certificate(dataclasses.replace(cert, boxes=wider))
    no_floor = {**cert.boxes, "swing": ((4.5, 0.0, 0.215), (4.7, 14.0, 0.225))}
    with pytest.raises(ToolkitInputError, match="Ki floor"):
        verify_certificate(dataclasses.replace(cert, boxes=no_floor))


def test_a_box_without_ki_floor_or_bad_options_is_bad_input():
    with pytest.raises(ToolkitInputError, match="positive Ki floor"):
        certify_switching(FAMILY, {"swing": ((4.5, 0.0, 0.215), (4.7, 14.0, 0.225))})
    with pytest.raises(ToolkitInputError, match="stance"):
        certify_switching(FAMILY, {"flight": BOXES["swing"]})
    with pytest.raises(ToolkitInputError, match="plants"):
        certify_switching(FAMILY, BOXES, plants="some")
    with pytest.raises(ToolkitInputError, match="ki_floor"):
        largest_certified_box(FAMILY, BOXES, {"stance": NOMINAL, "swing": NOMINAL}, ki_floor=0)


def test_single_phase_certificate_is_a_bisected_contraction_for_arbitrary_switching():
    box = {"swing": ((2.0, 10.0, 0.15), (5.0, 30.0, 0.25))}
    cert = certify_switching(FAMILY, box, bisection_steps=4)
    mats = vertex_closed_loops(cert.plants["swing"], *box["swing"], CFG)
    radius = np.abs(np.linalg.eigvals(mats)).max()
    assert cert.cycle_factor == 0 and radius <= cert.rho < 1
    # Any switching among the vertices decays at least as fast as proven.
    rng = np.random.default_rng(0)
    for plant in range(mats.shape[0]):
        seq = [(mats[plant, v], 1) for v in rng.integers(8, size=400)]
        assert sequence_growth(seq) <= cert.rho
    # One fixed loop (a point box): the bisection closes in on its spectral radius.
    point = {"swing": ((4.6, 13.0, 0.22), (4.6, 13.0, 0.22))}
    cert = certify_switching(FAMILY, point, bisection_steps=6)
    radius = np.abs(np.linalg.eigvals(vertex_closed_loops(cert.plants["swing"], *point["swing"],
                                                          CFG))).max()  # fmt: skip
    assert radius <= cert.rho <= radius + (1 - radius) / 2**5


def test_largest_box_certifies_and_a_larger_one_does_not():
    wide = {"swing": ((0.8, 0.0, 0.10), (5.6, 55.0, 0.24))}
    scale, cert = largest_certified_box(FAMILY, wide, {"swing": NOMINAL}, steps=3)
    assert 0 < scale < 1 and cert is not None
    verify_certificate(cert)
    lo, hi = (np.array(b) for b in cert.boxes["swing"])
    assert lo[1] >= 0.2 * 55.0 - 1e-12  # the Ki floor
    assert np.all(lo <= NOMINAL) and np.all(np.array(NOMINAL) <= hi)
    with pytest.raises(NoCertificateError):
        certify_switching(FAMILY, {"swing": ((0.8, 11.0, 0.10), (5.6, 55.0, 0.24))})


def test_many_plants_couple_through_shared_matrices_that_imply_every_pair():
    rng = np.random.default_rng(2)
    mats = {
        ph: np.array(
            [
                [np.diag(rng.uniform(0.3, 0.6, 2)) + np.triu(np.full((2, 2), 0.1), 1)]
                for _ in range(m)
            ]
        )
        for ph, m in (("stance", 5), ("swing", 4))
    }
    prog = LyapunovProgram((("stance", 5), ("swing", 4)), 2, 1)
    samples = {"stance": 3, "swing": 3}
    rho, gamma = {"stance": 0.8, "swing": 0.8}, 0.85
    p = prog.solve(mats, rho, gamma, samples, "CLARABEL")
    assert p is not None
    a = (gamma / 0.8) ** 12
    for pi, pj in itertools.product(p["stance"], p["swing"]):
        assert np.linalg.eigvalsh(pj - pi).min() >= -1e-6
        assert np.linalg.eigvalsh(a * pi - pj).min() >= -1e-6 * a
