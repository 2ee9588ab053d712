"""Training callbacks: the curriculum's fall/length gate, the gain-set guard, both alone and
inside a real (short) SB3 run on the Solo12 env."""

from __future__ import annotations

import csv
import dataclasses

import numpy as np
import pytest

from toolkit.envs import EnvConfig
from toolkit.envs.actions import block_phases, resolve_gain_set
from toolkit.rl.callbacks import (
    Curriculum,
    CurriculumCallback,
    GainGuard,
    GainGuardCallback,
    TrainingLogCallback,
)
from toolkit.rl.config import LearningConfig
from toolkit.rl.env_factory import env_config
from toolkit.rl.train import build_model, gain_set_checker, make_vec_env
from toolkit.robots import load_robot


def _curriculum(**kw) -> Curriculum:
    args = dict(window=3, max_fall_rate=1 / 3, min_length_fraction=0.8, episode_steps=100)
    return Curriculum(0, 2, **{**args, **kw})


def test_curriculum_climbs_only_when_falls_and_lengths_pass() -> None:
    c = _curriculum()
    # Too many falls (2 of 3 > 1/3), though every episode ran its full length: no climb.
    assert [c.record(fell=f, length=100, step=s) for s, f in enumerate((True, True, False))] == [
        False,
        False,
        False,
    ]
    assert c.level == 0
    c = _curriculum()
    # No falls, but too short on average (0.7 of the limit < 0.8): no climb.
    assert not any(c.record(fell=False, length=70, step=s) for s in range(3))
    assert c.level == 0 and c.history == [[0, 0]]
    # Exactly at both limits (1 fall of 3, mean length 0.8): climbs, judged on the window.
    c = _curriculum()
    ups = [c.record(fell=f, length=n, step=s) for s, (f, n) in enumerate(
        [(True, 100), (False, 40), (False, 100)]
    )]  # fmt: skip
    assert ups == [False, False, True]
    assert c.level == 1 and c.history == [[0, 0], [2, 1]]
    assert len(c.recent) == 0  # the next level is judged on its own episodes


def test_curriculum_window_slides_and_stops_at_the_top() -> None:
    c = _curriculum(max_fall_rate=0.0)
    c.record(fell=True, length=100, step=0)
    c.record(fell=False, length=100, step=1)
    assert not c.record(fell=False, length=100, step=2)  # the fall is still in the window
    assert c.record(fell=False, length=100, step=3)  # it has slid out
    for s in range(4, 7):
        c.record(fell=False, length=100, step=s)
    assert c.level == 2 and not c.record(fell=False, length=100, step=7)  # max_level
    restored = _curriculum(max_fall_rate=0.0)
    restored.load_state(c.state())
    assert (restored.level, restored.history, list(restored.recent)) == (
        c.level,
        c.history,
        list(c.recent),
    )


@pytest.fixture(scope="module")
def gain_set():
    return resolve_gain_set(EnvConfig().gain_set, load_robot("solo12"))


def test_gain_guard_against_the_certified_set(gain_set) -> None:
    contains = gain_set_checker(gain_set, block_phases(gain_set, "joint_type"))
    guard = GainGuard(contains)
    nominal = np.array([gain_set.nominal[g] for g in gain_set.groups])
    above = nominal.copy()
    above[0, 0] = float(gain_set.bounds[gain_set.groups[0]][1][0]) * 1.01  # Kp past the box
    nan = nominal.copy()
    nan[1, 2] = np.nan
    infos = [
        {"gains": nominal},
        {"gains": nominal, "in_gain_set": True},
        {"power_mech_w": 1.0},  # no gains: not checked
        {"gains": above, "in_gain_set": True},  # the guard does not trust the env's flag
        {"gains": nan},
        {"gains": nominal, "in_gain_set": False},  # nor does it overrule it
    ]
    assert guard.check(infos) == 3
    assert (guard.violations, guard.checked) == (3, 5)
    assert guard.first_violation == above.tolist()
    assert not contains(nominal[:2])  # a wrong number of rows is never inside
    fresh = GainGuard(contains)
    fresh.load_state(guard.state())
    assert fresh.state() == {"violations": 3, "checked": 5}
    # Without a checker, only the env's flag and finiteness count.
    assert GainGuard(None).check(infos) == 2


@pytest.fixture(scope="module")
def short_episode_config(tiny_config):
    """Episodes of 5 decisions, no gradient step in a 20-step run (only the callbacks work)."""
    cfg = tiny_config()
    return dataclasses.replace(
        cfg,
        learning=dataclasses.replace(cfg.learning, learning_starts=10_000),
        env=dataclasses.replace(cfg.env, max_episode_steps=5),
    )


def _run(config, curriculum: Curriculum, guard: GainGuard, csv_path) -> tuple[list[dict], list]:
    """Episode rows of a 20-step run, and the worker env's (knob, ground) at its end."""
    vec_env = make_vec_env(config, curriculum.level)
    try:
        model = build_model(config, vec_env)
        callbacks = [
            CurriculumCallback(curriculum),
            GainGuardCallback(guard),
            TrainingLogCallback(csv_path),
        ]
        model.learn(total_timesteps=20, callback=callbacks)
        # After 4 episodes of 5 steps the worker has reset into its 5th episode.
        level = vec_env.get_attr("terrain_level")[0]
        rough = vec_env.get_attr("sim")[0].world.terrain.heights is not None
    finally:
        vec_env.close()
    with open(csv_path, newline="") as fh:
        return list(csv.DictReader(fh)), [level, rough]


def test_real_run_climbs_after_stable_episodes_and_guard_sees_every_step(
    short_episode_config, gain_set, tmp_path
) -> None:
    cfg = short_episode_config
    assert isinstance(cfg.learning, LearningConfig)
    env_cfg = env_config(cfg.env)
    guard = GainGuard(gain_set_checker(gain_set, block_phases(gain_set, env_cfg.grouping)))
    cur = Curriculum(0, 1, window=2, max_fall_rate=0.0, min_length_fraction=0.8, episode_steps=5)
    rows, env_state = _run(cfg, cur, guard, tmp_path / "episodes.csv")
    # Episodes 1 and 2 are stable and full length: the level goes up when the second ends,
    # and the callback pushes it to the worker, whose later resets build rough ground.
    assert [int(r["length"]) for r in rows] == [5, 5, 5, 5]
    assert [int(r["fell"]) for r in rows] == [0, 0, 0, 0]
    assert [int(r["terrain_level"]) for r in rows[:2]] == [0, 0]
    assert cur.level == 1 and cur.history == [[0, 0], [10, 1]]
    assert env_state == [1, True]
    # Every applied gain was checked against the certified set on its own; none left it.
    assert (guard.checked, guard.violations) == (20, 0)


def test_real_run_short_episodes_do_not_climb(short_episode_config, tmp_path) -> None:
    # The same stable episodes judged against a 10-step limit are only half long: no climb.
    cur = Curriculum(0, 1, window=2, max_fall_rate=0.0, min_length_fraction=0.8, episode_steps=10)
    refuse_all = GainGuard(lambda gains: False)
    rows, env_state = _run(short_episode_config, cur, refuse_all, tmp_path / "episodes.csv")
    assert [int(r["terrain_level"]) for r in rows] == [0, 0, 0, 0]
    assert env_state == [0, False]
    assert cur.level == 0 and cur.history == [[0, 0]]
    assert refuse_all.violations == refuse_all.checked == 20
