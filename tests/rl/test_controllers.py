"""Controllers compared by evaluation: a policy or tuned baseline from another task (gait,
robot, pushes, ...) is refused with a message naming each differing field; controller-side
differences (reward weights, delta bound, grouping) are allowed, since ablations compare them."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import pytest

from toolkit.envs import EnvConfig
from toolkit.envs.config import FLAT_FIELDS
from toolkit.errors import ToolkitInputError
from toolkit.rl.controllers import (
    SCENARIO_FIELDS,
    Controller,
    check_same_scenario,
    controller_env_config,
    fixed_controller,
    load_policy,
)
from toolkit.rl.evaluate import evaluate


def _tuned_like(**changes) -> Controller:
    cfg = EnvConfig().replace(**changes).to_dict()
    return Controller(
        "tuned", "tuned", initial_gains="nominal", meta={"tuned": "t.json", "env_config": cfg}
    )


def test_scenario_fields_are_env_config_fields():
    names = set(FLAT_FIELDS)
    assert set(SCENARIO_FIELDS) <= names
    # Controller-side choices must stay comparable across an ablation.
    for knob in ("w_power", "max_delta_fraction", "grouping", "decision_hz", "gain_set"):
        assert knob not in SCENARIO_FIELDS


def test_controller_env_config_round_trips_the_metadata():
    c = _tuned_like(trot_speed=0.3, w_power=0.7)
    cfg = controller_env_config(c)
    assert cfg.trot_speed == 0.3 and cfg.w_power == 0.7


def test_same_task_passes_and_controller_knobs_may_differ():
    base = EnvConfig()
    check_same_scenario(
        [fixed_controller("hand"), _tuned_like(w_power=1.0, max_delta_fraction=0.2)], base
    )


def test_another_gait_is_refused_naming_the_fields():
    base = EnvConfig()
    bad = _tuned_like(trot_speed=0.4, push_force_n=5.0)
    with pytest.raises(ToolkitInputError) as err:
        check_same_scenario([fixed_controller("nominal"), bad], base)
    msg = str(err.value)
    assert "tuned baseline tuned (t.json)" in msg
    assert "trot_speed=0.4 (evaluation: 0.25)" in msg
    assert "push_force_n=5.0 (evaluation: 0.0)" in msg
    assert "step_height" not in msg


def test_evaluate_refuses_policies_from_two_gaits(tmp_path: Path):
    # Two policy sidecars of different gaits: the second differs from the first (the base),
    # so evaluation stops before running any episode. The zips need only look like SB3 zips
    # (their members are not read before the check).
    specs = []
    for name, speed in (("a", 0.25), ("b", 0.35)):
        zip_path = tmp_path / f"{name}.zip"
        with zipfile.ZipFile(zip_path, "w") as zf:
            zf.writestr("data", "{}")
            zf.writestr("policy.pth", b"not read before the check")
        meta = {
            "algo": "sac",
            "seed": 0,
            "setting": {"feedforward": None},
            "env_config": EnvConfig(trot_speed=speed).to_dict(),
        }
        zip_path.with_suffix(".json").write_text(json.dumps(meta))
        specs.append(load_policy(f"{name}={zip_path}", feedforward=None))
    with pytest.raises(
        ToolkitInputError, match=r"policy b/seed0 .* trot_speed=0.35 \(evaluation: 0.25\)"
    ):
        evaluate(specs, episodes=1, seed=10_000, levels=[0], feedforward=None, seconds=0.1)
