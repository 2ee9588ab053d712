"""The whole-body stance model (toolkit.stance_model, ``contact_mimo``): known values.

Hand-computable cases first (a free 1-DoF joint, two bodies joined by a rigid contact), then
the reduction to the SISO dead-load analysis when the "robot" is one joint, then Solo12's
standing model (6 free coordinates, the dead-load stiffness on its diagonal).
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from toolkit.errors import ToolkitInputError
from toolkit.gait import TrotGait
from toolkit.pid import HAND_TUNED_GAINS, PIDConfig
from toolkit.plants import constrained_inverse_inertia
from toolkit.robots import Robot, load_robot
from toolkit.sim.stance_validation import (
    ONSETS,
    _plant_onset,
    bisect_onset,
    stance_plants,
    stance_predictions,
)
from toolkit.stance_model import (
    ContactStanceModel,
    contact_stance_model,
    contact_stance_predictions,
    dead_load_stiffness_matrix,
    reduced_dynamics,
    spectral_radius,
)


@pytest.fixture(scope="module")
def solo12() -> Robot:
    return load_robot("solo12")


def _tf(a: np.ndarray, b: np.ndarray, c: np.ndarray, s: complex) -> np.ndarray:
    return c @ np.linalg.solve(s * np.eye(a.shape[0]) - a, b)


def test_free_joint_is_its_own_second_order_plant() -> None:
    j, b, k = 2e-3, 1e-2, -0.5
    a, bb, c = reduced_dynamics(np.array([[1 / j]]), np.array([[k]]), np.array([[b]]),
                                np.eye(1))  # fmt: skip
    for s in (0.3j, 2.0 + 5j, 40j):
        assert_allclose(_tf(a, bb, c, s)[0, 0], 1 / (j * s * s + b * s + k), rtol=1e-12)


def test_rigid_contact_joins_two_bodies_into_one() -> None:
    """m1 = 1, m2 = 3 on springs 2 and 6, held at q1 = q2: one mass 4 on a spring 8."""
    m, jc = np.diag([1.0, 3.0]), np.array([[1.0, -1.0]])
    mi = np.linalg.inv(m)
    w = mi - mi @ jc.T @ np.linalg.inv(jc @ mi @ jc.T) @ jc @ mi
    assert_allclose(w, np.full((2, 2), 0.25), atol=1e-15)  # (J M^-1 J^T) eliminated: 1 / 4
    a, b, c = reduced_dynamics(w, np.diag([2.0, 6.0]), np.zeros((2, 2)), np.eye(2))
    assert a.shape == (2, 2) and b.shape == (2, 2) and c.shape == (2, 2)  # one free motion
    assert_allclose(sorted(np.linalg.eigvals(a).imag), [-np.sqrt(2.0), np.sqrt(2.0)])
    # A torque on either body drives both the same: 1 / (4 s^2 + 8).
    s = 0.7j
    assert_allclose(_tf(a, b, c, s), np.full((2, 2), 1 / (4 * s * s + 8)), rtol=1e-12)


def test_one_joint_model_gives_the_siso_dead_load_onsets(solo12) -> None:
    """The MIMO machinery (ZOH by expm, pid_closed_loop) on one joint: the SISO analysis."""
    plant = stance_plants(solo12, "HAA", 0.0)[0]
    a, b, c = reduced_dynamics(np.array([[1 / plant.inertia]]), np.array([[plant.stiffness]]),
                               np.array([[plant.damping]]), np.eye(1))  # fmt: skip
    cfg = PIDConfig(dt=plant.dt)
    # ZOH (the analysis) and PyBullet's semi-implicit Euler at 1 and 3 sub-steps.
    for integrator, substeps in (("zoh", 1), ("euler", 1), ("euler", 3)):
        model = ContactStanceModel.from_continuous(a, b, c, plant.dt, integrator, substeps)
        for i, direction in ONSETS.values():

            def unstable(g: float, i: int = i, model=model) -> bool:
                gains = np.array([HAND_TUNED_GAINS], dtype=float)
                gains[0, i] = g
                return model.unstable(gains, cfg)

            mimo = bisect_onset(unstable, HAND_TUNED_GAINS[i], direction, rel_width=1e-9)
            siso = _plant_onset(plant, HAND_TUNED_GAINS, i, direction, integrator, substeps)
            assert_allclose(mimo, siso, rtol=1e-6)


def test_solo12_standing_model_shape_and_stiffness(solo12) -> None:
    q = TrotGait(solo12).nominal_configuration
    contacts = np.ones(4, dtype=bool)
    k = dead_load_stiffness_matrix(solo12, q, contacts)
    for group in solo12.group_names:
        for plant, j in zip(stance_plants(solo12, group, 0.0), solo12.groups[group], strict=True):
            v = solo12.v_index(j)
            assert_allclose(k[v, v], plant.stiffness, rtol=1e-6)
    model = contact_stance_model(solo12)
    assert model.ad.shape == (12, 12)  # 18 coordinates, 12 contact constraints: 6 motions
    w = constrained_inverse_inertia(solo12, q, contacts)
    assert np.linalg.matrix_rank(w, tol=1e-9 * np.abs(w).max()) == 6
    nominal = np.tile(np.asarray(HAND_TUNED_GAINS, dtype=float), (12, 1))
    assert spectral_radius(model, nominal) < 1.0  # the hand-tuned gains hold the stance


def test_solo12_contact_onsets_known_values(solo12) -> None:
    """Regression on the values docs/how-to/validate-sim.md quotes (group loaded together)."""
    haa = contact_stance_predictions(solo12, "HAA", 0.0)
    assert_allclose([haa["kp_low"], haa["kp_high"], haa["kd_high"]], [0.3892, 216.83, 2.3881],
                    rtol=1e-3)  # fmt: skip
    dead = stance_predictions(solo12, "HAA", 0.0)
    # Loading the four HAA joints together moves the base sideways: a third of the inertia.
    assert haa["kd_high"] < 0.3 * dead["kd_high"] and haa["kp_low"] < 0.4 * dead["kp_low"]
    via = stance_predictions(solo12, "HAA", 0.0, model="contact_mimo")
    assert via == haa


def test_bad_input_is_refused(solo12) -> None:
    model = contact_stance_model(solo12)
    with pytest.raises(ToolkitInputError, match="shape"):
        spectral_radius(model, np.zeros((3, 3)))
    with pytest.raises(ToolkitInputError, match="ki = 0"):
        spectral_radius(model, np.tile([3.0, 1.0, 0.3], (12, 1)))
    with pytest.raises(ToolkitInputError, match="no free motion"):
        reduced_dynamics(np.zeros((2, 2)), np.eye(2), np.eye(2), np.eye(2))
    eye = np.eye(2)
    with pytest.raises(ToolkitInputError, match="integrator"):
        ContactStanceModel.from_continuous(eye, eye[:, :1], eye[:1], 1e-3, "rk4")
    with pytest.raises(ToolkitInputError, match="substeps"):
        ContactStanceModel.from_continuous(eye, eye[:, :1], eye[:1], 1e-3, "euler", 0)
    with pytest.raises(ToolkitInputError, match="model"):
        stance_predictions(solo12, "HAA", 0.0, model="springs")
    with pytest.raises(ToolkitInputError, match="XYZ"):
        contact_stance_predictions(solo12, "XYZ", 0.0)
