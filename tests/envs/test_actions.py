"""Actions to gains with a scheduled gain set: each phase's groups live in that phase's boxes."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.certify.gainset import GainSet
from toolkit.envs.actions import GainActionMap, GainGrouping, block_phases
from toolkit.rl.train import gain_set_checker
from toolkit.robots import load_robot

GROUPS = ("HAA", "HFE", "KFE")


@pytest.fixture(scope="module")
def robot():
    return load_robot("solo12")


def _scheduled() -> GainSet:
    common = ((4.0, 0.0, 0.2), (5.0, 1.0, 0.3))
    stance = ((4.0, 0.0, 0.2), (6.0, 1.0, 0.8))
    swing = ((1.0, 0.0, 0.05), (5.0, 2.0, 0.3))
    return GainSet(
        robot="solo12",
        groups=GROUPS,
        bounds={g: common for g in GROUPS},
        nominal={g: (4.5, 0.5, 0.25) for g in GROUPS},
        hand_tuned={},
        schedule={"stance": {g: stance for g in GROUPS}, "swing": {g: swing for g in GROUPS}},
    )


def test_stance_swing_grouping_uses_the_phase_boxes(robot):
    gs = _scheduled()
    grouping = GainGrouping.build(robot, gs, "stance_swing")
    assert grouping.block_phases == ("stance", "swing")
    amap = GainActionMap(gs, grouping, "absolute")
    np.testing.assert_allclose(amap.lower[:3], [[4.0, 0.0, 0.2]] * 3)  # stance groups
    np.testing.assert_allclose(amap.lower[3:], [[1.0, 0.0, 0.05]] * 3)  # swing groups
    _, lowest = amap.apply(amap.initial("nominal"), -np.ones(18, dtype=np.float32))
    np.testing.assert_allclose(lowest[3:], [[1.0, 0.0, 0.05]] * 3)
    assert amap.contains(lowest)
    # The same low gains on the stance groups are outside the stance box.
    swapped = lowest.copy()
    swapped[:3] = lowest[3:]
    assert not amap.contains(swapped)
    np.testing.assert_allclose(amap.project(swapped)[:3], [[4.0, 0.0, 0.2]] * 3)
    # The training guard agrees with the env, block by block.
    check = gain_set_checker(gs, block_phases(gs, "stance_swing"))
    assert check(lowest) and not check(swapped)
    assert not gain_set_checker(gs)(lowest)  # against the common boxes it is a violation


def test_other_groupings_keep_the_common_boxes(robot):
    gs = _scheduled()
    for name, n_blocks in (("joint_type", 1), ("leg_joint", 4)):
        grouping = GainGrouping.build(robot, gs, name)
        assert grouping.block_phases == (None,) * n_blocks
        amap = GainActionMap(gs, grouping, "absolute")
        np.testing.assert_allclose(amap.lower, np.tile(gs.lower, (n_blocks, 1)))
        np.testing.assert_allclose(amap.upper, np.tile(gs.upper, (n_blocks, 1)))
