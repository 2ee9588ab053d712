"""Controllers compared by evaluation: a policy or tuned baseline from another task (gait,
robot, pushes, ...) is refused with a message naming each differing field; controller-side
differences (reward weights, delta bound, grouping) are allowed, since ablations compare them."""

from __future__ import annotations

import json
import re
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


def _sb3_like_zip(path: Path) -> Path:
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("data", "{}")
        zf.writestr("policy.pth", b"weights" * 100)
    return path


def _meta(**changes) -> str:
    meta = {"algo": "sac", "seed": 0, "setting": {"feedforward": None},
            "env_config": EnvConfig().to_dict()}  # fmt: skip
    return json.dumps({**meta, **changes})


def _truncated(path: Path) -> None:
    _sb3_like_zip(path)
    path.write_bytes(path.read_bytes()[:40])


def _crc_broken(path: Path) -> None:
    _sb3_like_zip(path)
    raw = bytearray(path.read_bytes())
    at = raw.index(b"weights")  # stored uncompressed: flip a byte of the member's data
    raw[at] ^= 0xFF
    path.write_bytes(bytes(raw))


def _not_sb3(path: Path) -> None:
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("readme.txt", "a zip, but no model")


@pytest.mark.parametrize(
    ("make_zip", "fragment"),
    [
        (lambda p: p.write_bytes(b"garbage, not a zip"), "not a readable zip"),
        (lambda p: p.write_bytes(b""), "not a readable zip"),
        (_truncated, "not a readable zip"),
        (_crc_broken, "fails its CRC check"),
        (_not_sb3, "not a stable-baselines3 model (no data, policy.pth"),
    ],
    ids=["garbage", "empty", "truncated", "crc", "not-sb3"],
)
def test_corrupt_policy_zip_refused_at_load(tmp_path: Path, make_zip, fragment):
    p = tmp_path / "pol.zip"
    make_zip(p)
    p.with_suffix(".json").write_text(_meta())
    with pytest.raises(ToolkitInputError, match=re.escape(fragment)):
        load_policy(str(p), feedforward=None)


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ('{"algo": ', "is not valid JSON"),
        ("", "is not valid JSON"),
        ("[1, 2]", "must be a JSON object"),
        (_meta(algo="ppo"), "unknown algo 'ppo'"),
        (_meta(algo=None), "unknown algo None"),
        (_meta(env_config=None), "has no 'env_config' table"),
    ],
    ids=["truncated-json", "empty", "list", "unknown-algo", "no-algo", "no-env-config"],
)
def test_malformed_policy_metadata_refused_at_load(tmp_path: Path, text, fragment):
    p = _sb3_like_zip(tmp_path / "pol.zip")
    p.with_suffix(".json").write_text(text)
    with pytest.raises(ToolkitInputError, match=re.escape(fragment)):
        load_policy(str(p), feedforward=None)


def test_shipped_policies_pass_the_checks():
    repo = Path(__file__).resolve().parents[2]
    bundles = sorted(m.parent for m in (repo / "data" / "policies").rglob("manifest.json"))
    assert len(bundles) >= 54  # the 54 converted zips, then the runs shipped since
    for p in bundles:
        meta = json.loads((p / f"{p.name}.json").read_text())
        c = load_policy(str(p), feedforward=meta["setting"]["feedforward"])
        assert c.is_policy and c.meta["algo"] == meta["algo"]
