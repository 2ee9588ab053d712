"""Go1 end to end at small size: robots.toml data, linearise, margins, certify, simulate.

Also that moving Solo12's gait and design-grid constants into ``robots.toml`` kept them.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from toolkit.certify import certify
from toolkit.certify.box import _gain_scale
from toolkit.certify.checker import FamilyChecker
from toolkit.certify.spec import MarginSpec
from toolkit.gait import TrotConfig, TrotGait
from toolkit.loops import family_margins
from toolkit.pid import PIDGains
from toolkit.plants import LinearizationConfig, linearize, same_plant_parameters
from toolkit.robots import load_robot
from toolkit.sim.runner import simulate

SMALL = LinearizationConfig(gait_samples=1, payload_fractions=())


def test_solo12_gait_and_grid_constants_unchanged() -> None:
    solo = load_robot("solo12")
    trot = TrotConfig.for_robot(solo)
    default = TrotConfig()
    assert (trot.period, trot.duty, trot.speed, trot.step_height) == (
        default.period, default.duty, default.speed, default.step_height,
    )  # fmt: skip
    assert trot.pairs == (("FL", "HR"), ("FR", "HL"))
    assert TrotGait(solo).config == trot
    # The first release's grid: Kd up to 0.05 x Kp_max = 1.35, Ki unit 50 x Kp_max.
    scale = _gain_scale(2.7, MarginSpec(), solo.design)
    assert_allclose(scale, [27.0, 1350.0, 1.35])
    assert_allclose(scale, _gain_scale(2.7, MarginSpec(), None))
    assert solo.design.hand_tuned == (3.0, 0.0, 0.3)


def test_go1_gait_uses_its_own_legs_and_size() -> None:
    go1 = load_robot("go1")
    gait = TrotGait(go1)
    assert gait.pairs == (("FL", "RR"), ("FR", "RL"))
    assert gait.config.period == 0.52 and gait.config.step_height == 0.06
    # The first pair (FL, RR) swings at t = 0; the diagonal legs share a phase.
    assert gait.contacts(0.0).tolist() == [False, True, True, False]
    assert gait.contacts(0.5 * 0.52 + 1e-3).tolist() == [True, False, False, True]
    assert gait.joint_reference(0.1).shape == (12,)
    # Solo12's default pairs would name legs Go1 does not have.
    with pytest.raises(Exception, match="unknown leg 'HR'"):
        TrotGait(go1, TrotConfig(pairs=(("FL", "HR"), ("FR", "HL"))))


def test_go1_pipeline_small() -> None:
    robot = load_robot("go1")
    families = linearize(robot, SMALL)
    assert list(families) == ["hip", "thigh", "calf"]
    assert families.trot.period == 0.52  # the Go1 trot was sampled, not Solo12's
    calf = families["calf"]
    assert calf.dt == robot.control_period == 0.001
    # Rotor inertia N^2 J_r is in every plant: (6.33 x 1.5)^2 x 1.118e-4 kg m^2.
    assert bool(calf.inertia.min() > 9.495**2 * 1.11842e-4)
    # Margins of the hand-tuned (20, 0, 0.5) on the calf: stable on every plant.
    m = family_margins(np.array([robot.design.hand_tuned]), calf)
    assert bool(m.stable.all())
    # A small certified set: its nominal gains and box meet the spec on every plant.
    gs = certify(robot, families=families, groups=["calf"], samples=150, adversarial_starts=1)
    lo, hi = gs.bounds["calf"]
    limit = MarginSpec().limit_for(robot.actuators["calf"].torque_limit)
    checker = FamilyChecker(calf, MarginSpec(), limit)
    corners = np.array([[a, b, c] for a in (lo[0], hi[0]) for b in (lo[1], hi[1])
                        for c in (lo[2], hi[2])])  # fmt: skip
    assert bool(checker.passes(np.vstack([gs.nominal["calf"], corners])).all())
    assert gs.robot == "go1" and tuple(gs.hand_tuned["calf"]) == (20.0, 0.0, 0.5)
    # The nominal Kd is inside Go1's grid (0.05 s x Kp_max), not on its edge.
    kd_top = robot.design.kd_time * limit / MarginSpec().step_size_rad
    assert 0 < gs.nominal["calf"][2] < 0.9 * kd_top
    # One second of trot in PyBullet with the certified nominal gains: it does not fall.
    kp, ki, kd = gs.nominal["calf"]
    res = simulate(robot, PIDGains(kp, ki, kd), "flat", seconds=1.0, skip_s=0.0, settle_s=0.1)
    assert not res.fell
    assert res.steps == 1000
    assert np.isfinite(res.avg_elec_power_w) and res.avg_elec_power_w > 0


@pytest.mark.parametrize("name", ["go1_switching", "go1_scheduled_switching"])
def test_shipped_go1_sets_load_and_match_the_robot(name: str) -> None:
    from pathlib import Path

    from toolkit.certify.gainset import load_gain_set

    path = Path(__file__).resolve().parents[1] / "data" / "gainsets" / f"{name}.json"
    gs = load_gain_set(path)  # full validation: plant hash, boxes, the switching proof
    assert gs.robot == "go1" and gs.groups == ("hip", "thigh", "calf")
    assert gs.certified and gs.switching_certified
    # The plants the proof was solved on are the robot's (to PLANT_RTOL: pin 4.1 moved two
    # parameters across a rounding digit of the hash, so the hash itself may differ).
    families = linearize(load_robot("go1"))
    for g, cert in gs.switching.items():
        for phase, rows in cert["plants"].items():
            sub = families[g].phase(phase)
            for row in rows:
                i = sub.labels.index(row["label"])
                assert same_plant_parameters(
                    [row["inertia"], row["damping"], row["stiffness"]],
                    [sub.inertia[i], sub.damping[i], sub.stiffness[i]],
                ), row["label"]
        assert sorted(r["label"] for rows in cert["plants"].values() for r in rows) == sorted(
            families[g].labels
        )
    assert gs.provenance["command"].startswith("sacpid certify --robot go1")
    assert (gs.schedule is not None) == ("scheduled" in name)
    assert gs.contains(dict(gs.nominal))
    assert all(tuple(gs.hand_tuned[g]) == (20.0, 0.0, 0.5) for g in gs.groups)


def test_go1_training_config_trains_a_short_run(tmp_path) -> None:
    """configs/sac_go1_switching.toml, cut to a few hundred steps of 1 s episodes, trains on
    the Go1 env in its scheduled switching set with no gain-set violation."""
    import dataclasses
    import json
    from pathlib import Path

    from toolkit.rl.config import load_config
    from toolkit.rl.train import train

    cfg = load_config(Path(__file__).resolve().parents[1] / "configs" / "sac_go1_switching.toml")
    assert cfg.env.overrides["gain_set"] == "data/gainsets/go1_scheduled_switching.json"
    learning = dataclasses.replace(
        cfg.learning, learning_starts=64, batch_size=32, buffer_size=1000, net_arch=(32, 32)
    )
    small = dataclasses.replace(
        cfg,
        steps=160,
        workers=1,
        learning=learning,
        env=dataclasses.replace(cfg.env, max_episode_steps=50),
        checkpoint=dataclasses.replace(cfg.checkpoint, interval=80),
    )
    res = train(small, tmp_path / "run")
    assert res.gain_violations == 0
    meta = json.loads(Path(res.policy_path).with_suffix(".json").read_text())
    assert meta["env_config"]["robot"] == "go1"
    assert meta["env_config"]["gain_set"].endswith("go1_scheduled_switching.json")
    episodes = (tmp_path / "run" / "episodes.csv").read_text().splitlines()
    assert len(episodes) > 1  # at least one finished Go1 episode was logged
