"""Adversarial switching search (toolkit.certify.falsify) and its regression sequences."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from toolkit.certify.falsify import (
    Growth,
    gait_search,
    random_search,
    sequence_growth,
    vertex_search,
)
from toolkit.certify.gainset import load_gain_set
from toolkit.certify.lmi import NoCertificateError, box_vertices, certify_switching
from toolkit.certify.switching import joint_closed_loops
from toolkit.errors import ToolkitInputError
from toolkit.pid import PIDConfig
from toolkit.plants import linearize
from toolkit.robots import load_robot

CFG = PIDConfig(dt=0.001)
GAIN_SET = "data/gainsets/solo12_scheduled.json"
#: The issue's fixed HFE schedule, rounded: corners of the stance and swing boxes (Ki floor 1%).
HFE_STANCE, HFE_SWING = (7.602, 0.051, 0.626), (2.298, 198.8, 0.441)
#: Two vertices of the KFE swing box (Ki floor 1%), 160 then 100 samples, rounded.
KFE_A, KFE_B = (0.805, 0.554, 0.106), (0.805, 55.35, 0.233)


@pytest.fixture(scope="module")
def solo():
    fams = linearize(load_robot("solo12"))
    gs = load_gain_set(GAIN_SET, check_plants=False, verify=False)
    assert gs.plant_hash == fams.hash()  # the file's boxes were certified on these plants
    return fams, gs


def _floored(gs, group: str, phase: str, fraction: float = 0.01):
    """The file's box with a Ki floor of ``fraction`` of its upper Ki (it has 0)."""
    lo, hi = (np.array(b, dtype=float) for b in gs.schedule[phase][group])
    assert lo[1] == 0.0
    lo[1] = fraction * hi[1]
    return lo, hi


def _corner(box, bits, rounded):
    """The box corner ``bits`` (0 lower, 1 upper per gain), checked against its rounding."""
    point = np.where(np.array(bits) == 1, box[1], box[0])
    assert_allclose(point, rounded, rtol=5e-3)  # printed to 3-4 significant digits
    return point


def _schedules(gs):
    hfe = {ph: _floored(gs, "HFE", ph) for ph in ("stance", "swing")}
    kfe = _floored(gs, "KFE", "swing")
    return (
        hfe,
        _corner(hfe["stance"], (0, 0, 0), HFE_STANCE),
        _corner(hfe["swing"], (0, 1, 0), HFE_SWING),
        kfe,
        _corner(kfe, (0, 0, 0), KFE_A),
        _corner(kfe, (0, 1, 1), KFE_B),
    )


def _extreme(family):
    idx = {int(f(a)) for f in (np.argmin, np.argmax) for a in (family.inertia, family.stiffness)}
    return [family.plants[i] for i in sorted(idx)]


def _loop(plant, gains):
    return joint_closed_loops(plant.inertia, plant.damping, plant.stiffness, [gains], CFG)[0]


def test_sequence_growth_is_the_spectral_radius_of_the_period_product():
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(2, 4, 4)) * 0.6
    prod = np.linalg.matrix_power(b, 2) @ np.linalg.matrix_power(a, 3)
    direct = np.abs(np.linalg.eigvals(prod)).max() ** (1 / 5)
    assert_allclose(sequence_growth([(a, 3), (b, 2)]), direct, rtol=1e-12)
    # Renormalised: a long product of a contracting mode neither underflows nor loses it.
    assert_allclose(sequence_growth([(np.diag([0.5, 0.1]), 2000)]), 0.5, rtol=1e-12)
    with pytest.raises(ToolkitInputError):
        sequence_growth([])


def test_fixed_hfe_schedule_grows_although_each_mode_is_stable(solo):
    fams, gs = solo
    _, stance, swing, *_ = _schedules(gs)
    fam = fams["HFE"]
    for ps in _extreme(fam.phase("stance")):
        for pw in _extreme(fam.phase("swing")):
            a, b = _loop(ps, stance), _loop(pw, swing)
            assert np.abs(np.linalg.eigvals([a, b])).max() < 1
            assert sequence_growth([(a, 225), (b, 225)]) > 1.00005, (ps, pw)


def test_two_kfe_swing_vertices_alternated_at_decisions_grow(solo):
    fams, gs = solo
    *_, (lo, hi), va, vb = _schedules(gs)
    fam = fams["KFE"]
    plant = fam.plants[fam.labels.index("FL_KFE@swing_locked")]
    growth = sequence_growth([(_loop(plant, va), 160), (_loop(plant, vb), 100)])
    assert growth > 1.003
    # The vertex search finds that sequence (or a worse one) in the box, at decision blocks.
    mats = joint_closed_loops(plant.inertia, plant.damping, plant.stiffness,
                              box_vertices(lo, hi), CFG)  # fmt: skip
    found = vertex_search(mats, block_samples=20)
    assert isinstance(found, Growth) and found.growth >= growth * (1 - 1e-9)
    assert all(n % 20 == 0 for _, n in found.sequence)
    verts = [int(label.split()[1]) for label, _ in found.sequence]
    again = sequence_growth([(mats[v], n) for v, (_, n) in zip(verts, found.sequence, strict=True)])
    assert_allclose(again, found.growth, rtol=1e-9)
    assert found.per_period > 1
    rand = random_search(mats, trials=30)
    assert rand.samples == 240 and len(rand.sequence) == 12
    verts = [int(label.split()[1]) for label, _ in rand.sequence]
    assert_allclose(sequence_growth([(mats[v], 20) for v in verts]), rand.growth, rtol=1e-9)


def test_gait_aware_search_within_the_rate_bound_grows_for_hfe(solo):
    fams, gs = solo
    fam = fams["HFE"]
    boxes, stance, swing, *_ = _schedules(gs)
    ps, pw = _extreme(fam.phase("stance"))[0], _extreme(fam.phase("swing"))[0]
    plants = {
        "stance": (ps.inertia, ps.damping, ps.stiffness),
        "swing": (pw.inertia, pw.damping, pw.stiffness),
    }
    fixed = sequence_growth([(_loop(ps, stance), 225), (_loop(pw, swing), 225)])
    found = gait_search(boxes, plants, CFG, max_delta=0.2, sweeps=1)
    assert found.samples == 900 and sum(n for _, n in found.sequence) == 900
    assert found.growth > 1 and found.growth >= fixed * (1 - 1e-6)
    with pytest.raises(ToolkitInputError, match="max_delta"):
        gait_search(boxes, plants, CFG, max_delta=0.0)


def test_certifier_refuses_the_boxes_that_contain_growing_sequences(solo):
    fams, gs = solo
    hfe, *_, kfe_box, _, _ = _schedules(gs)  # the corners above are these boxes' vertices
    with pytest.raises(NoCertificateError, match="HFE"):
        certify_switching(fams["HFE"], hfe, bisection_steps=0)
    kfe = {"swing": kfe_box}
    with pytest.raises(NoCertificateError, match="KFE"):
        certify_switching(fams["KFE"], kfe, bisection_steps=0)
    # The shipped boxes themselves (Ki from 0) are refused as bad input: no decay at Ki = 0.
    with pytest.raises(ToolkitInputError, match="Ki floor"):
        certify_switching(fams["KFE"], {"swing": gs.schedule["swing"]["KFE"]})
