"""The seeded start-pose perturbation: flat episodes differ by seed, repeat by seed, and off it
draws and changes nothing."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.envs import EnvConfig, Solo12GainTuningEnv
from toolkit.envs.config import ADDED_FIELDS, config_from_mapping
from toolkit.envs.episode_setup import draw_episode
from toolkit.envs.scenario import Scenario, simulation_setup
from toolkit.errors import ToolkitInputError

# The provisional box keeps these envs quick to build (no gain-set file to verify).
_FAST = {"gain_set": None, "settle_s": 0.05}


def _episode(env: Solo12GainTuningEnv, seed: int) -> tuple[np.ndarray, float, float]:
    """Joint angles after the reset, and power and tracking after 0.3 s of trot."""
    env.reset(seed=seed)
    q0 = env.sim.world.joint_states()[0].copy()
    zero = np.zeros(env.action_space.shape, np.float32)
    for _ in range(15):
        _, _, _, _, info = env.step(zero)
    m = info["episode_metrics"]
    return q0, float(m["avg_mech_power_w"]), float(m["tracking_rmse_rad"])


def test_with_start_noise_flat_seeds_differ_and_a_seed_repeats_exactly() -> None:
    env = Solo12GainTuningEnv(EnvConfig(**_FAST, start_joint_noise_rad=0.05))
    try:
        _, info = env.reset(seed=20000)
        assert info["scenario"]["start_joint_noise_rad"] == 0.05  # recorded with the episode
        a, b, a2 = _episode(env, 20000), _episode(env, 20001), _episode(env, 20000)
        offsets = env.sim.start_joint_offsets
    finally:
        env.close()
    assert offsets is not None and 0 < np.abs(offsets).max() <= 0.05
    np.testing.assert_array_equal(a[0], a2[0])  # the same seed: the very same episode
    assert a[1:] == a2[1:]
    assert not np.allclose(a[0], b[0], atol=1e-4)  # another seed: another start ...
    assert abs(a[1] - b[1]) > 1e-3 * a[1] and a[2] != b[2]  # ... and another episode
    off = Solo12GainTuningEnv(EnvConfig(**_FAST))
    try:
        c, d = _episode(off, 20000), _episode(off, 20001)
        assert off.sim.start_joint_offsets is None
    finally:
        off.close()
    # Off, nothing depends on the seed on flat ground: the defect the option removes.
    np.testing.assert_array_equal(c[0], d[0])
    assert c[1:] == d[1:]


def test_off_it_draws_nothing_more_so_every_episode_stays_as_it_was() -> None:
    for randomise in (False, True):
        cfg = EnvConfig(randomise_scenario=randomise)
        rng, ref = np.random.default_rng(7), np.random.default_rng(7)
        d = draw_episode(rng, cfg, cfg.scenario.randomisation() if randomise else None, 4, 12)
        assert d.start_offsets is None
        ref.integers(0, 2**31 - 1)  # the terrain seed, then the pushes' (, the scenario's)
        for _ in range(2 if randomise else 1):
            ref.integers(0, 2**63 - 1)
        assert rng.bit_generator.state == ref.bit_generator.state
        on = cfg.replace(start_joint_noise_rad=0.05)
        randomisation = on.scenario.randomisation() if randomise else None
        d2 = draw_episode(np.random.default_rng(7), on, randomisation, 4, 12)
        # The earlier draws are untouched; the offsets come after them.
        assert d2.terrain_seed == d.terrain_seed
        assert d2.scenario.replace(start_joint_noise_rad=0.0) == d.scenario
        assert d2.scenario.start_joint_noise_rad == 0.05 and d2.start_offsets.shape == (12,)
    # Off it stays out of the stored env config, so the config hashes keep their values.
    assert "start_joint_noise_rad" in ADDED_FIELDS
    assert "start_joint_noise_rad" not in EnvConfig().to_dict()
    assert EnvConfig(start_joint_noise_rad=0.05).to_dict()["start_joint_noise_rad"] == 0.05
    assert Scenario.from_config(EnvConfig()) == Scenario()


@pytest.mark.parametrize("value", [-0.01, float("nan"), 0.5, "0.05", True])
def test_bad_start_noise_is_refused_in_one_line(value) -> None:
    with pytest.raises(ToolkitInputError, match="start_joint_noise_rad must lie in") as exc:
        config_from_mapping({"scenario": {"start_joint_noise_rad": value}})
    assert "\n" not in str(exc.value)


def test_simulate_takes_the_start_noise_from_its_seed() -> None:
    from toolkit.pid import PIDGains
    from toolkit.robots import load_robot
    from toolkit.sim import simulate

    robot, gains, s = load_robot("solo12"), PIDGains(3.0, 0.0, 0.3), Scenario(
        start_joint_noise_rad=0.05
    )  # fmt: skip

    def power(seed: int, scenario: Scenario) -> float:
        prep = simulation_setup(scenario, seed=seed)
        res = simulate(robot, gains, "flat", seconds=0.1, skip_s=0.0, seed=seed, prepare=prep)
        return float(res.avg_mech_power_w)

    assert power(1, s) == power(1, s) != power(2, s)  # the env's test covers it off
