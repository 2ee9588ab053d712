"""The trot reference: IK reaches the foot targets, contacts alternate by diagonal pairs."""

import numpy as np
import pinocchio as pin
import pytest
from numpy.testing import assert_allclose

from toolkit.errors import ToolkitInputError
from toolkit.gait import TrotConfig, TrotGait
from toolkit.robots import load_robot


@pytest.fixture(scope="module")
def gait():
    return TrotGait(load_robot("solo12"))


def test_ik_reaches_foot_targets(gait):
    robot = gait.robot
    data = robot.data()
    for t in (0.0, 0.07, 0.2, 0.31):
        q = gait.configuration(t)
        pin.framesForwardKinematics(robot.model, data, q)
        feet = np.array(
            [data.oMf[robot.model.getFrameId(f)].translation for f in robot.foot_frames]
        )
        # Table lookup interpolates between 1 ms samples: within a fraction of a millimetre.
        assert_allclose(feet, gait.foot_targets(t), atol=3e-4)


def test_diagonal_pairs_alternate(gait):
    assert gait.contacts(0.0).tolist() == [False, True, True, False]
    assert gait.contacts(0.3).tolist() == [True, False, False, True]


def test_reference_is_periodic_and_smooth(gait):
    assert_allclose(gait.joint_reference(0.05), gait.joint_reference(0.05 + 0.45), atol=1e-9)
    rate = gait.joint_reference_rate(0.1)
    assert np.all(np.abs(rate) < 20)


def test_swing_foot_lifts_by_step_height(gait):
    lift = max(gait.foot_targets(t)[0, 2] for t in np.linspace(0, 0.225, 50))
    assert lift - gait.nominal_feet[0, 2] == pytest.approx(0.045, rel=1e-2)


def test_bad_trot_config():
    with pytest.raises(ToolkitInputError, match="duty"):
        TrotConfig(duty=1.5)
    with pytest.raises(ToolkitInputError, match="unknown leg"):
        TrotGait(load_robot("solo12"), TrotConfig(pairs=(("FL", "XX"), ("FR", "HL"))))
