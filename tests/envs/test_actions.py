"""Actions to gains with a scheduled gain set: each phase's groups live in that phase's boxes."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.certify.gainset import GainSet
from toolkit.envs.actions import GainActionMap, GainGrouping, block_phases
from toolkit.errors import ToolkitInputError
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


def _per_block_reference(gs: GainSet, gains: np.ndarray, phases) -> bool:
    """Membership written out box by box: each row against its own phase's box."""
    n = len(gs.groups)
    for row, g in enumerate(gains):
        phase = phases[row // n] if phases is not None else None
        lo, hi = gs.phase_lower(phase)[row % n], gs.phase_upper(phase)[row % n]
        if not (np.all(g >= lo - 1e-9) and np.all(g <= hi + 1e-9)):
            return False
    return True


@pytest.mark.parametrize("name", ["joint_type", "leg_joint", "stance_swing"])
def test_one_membership_test_for_env_guard_and_gain_set(robot, name):
    gs = _scheduled()
    grouping = GainGrouping.build(robot, gs, name)
    amap = GainActionMap(gs, grouping, "absolute")
    phases = block_phases(gs, name)
    check = gain_set_checker(gs, phases)
    rng = np.random.default_rng(7)
    outcomes = set()
    for _ in range(300):
        # Gains around the union of all boxes, some exactly on a bound, one NaN now and then.
        g = rng.uniform(0.5, 6.5, amap.shape) * rng.choice([1.0, 0.0], amap.shape, p=[0.9, 0.1])
        g[:, 1] = rng.uniform(-0.2, 2.2, amap.shape[0])
        if rng.random() < 0.3:
            g = amap.project(g)
        if rng.random() < 0.3:
            g[rng.integers(amap.shape[0]), rng.integers(3)] = amap.upper.max() + 5e-10
        if rng.random() < 0.05:
            g[0, 0] = np.nan
        want = _per_block_reference(gs, g, phases)
        outcomes.add(want)
        assert amap.contains(g) is want
        assert check(g) is want
        assert gs.contains(g, grouping.block_phases) is want
    assert outcomes == {True, False}  # both answers were exercised


def test_gain_set_contains_refuses_a_wrong_block_shape():
    gs = _scheduled()
    with pytest.raises(ToolkitInputError, match="block"):
        gs.contains(np.zeros((4, 3)), ("stance", "swing"))
    assert not gain_set_checker(gs, ("stance", "swing"))(np.zeros((4, 3)))  # the guard counts it
