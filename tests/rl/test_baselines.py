"""Tuned fixed-gain baseline on the real env (tiny searches): the search, its file, per-group
``initial_gains``, and evaluation against a ``tuned=FILE`` baseline."""

from __future__ import annotations

import json
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import toolkit.envs  # noqa: F401
from toolkit.cli import main
from toolkit.envs import EnvConfig
from toolkit.errors import ToolkitInputError
from toolkit.rl.baselines import load_tuned_gains, save_tuned_gains, tune_fixed_gains
from toolkit.rl.config import TRAIN_SEED_LIMIT, load_config
from toolkit.rl.evaluate import METRICS, evaluate, fixed_controller, tuned_controller

ROOT = Path(__file__).resolve().parents[2]
TINY = {"candidates": 3, "refine": 1, "seeds": 1, "seconds": 0.5}


@pytest.fixture(scope="module")
def config():
    """The shipped training config (stance_swing grouping, certified gain set)."""
    return load_config(ROOT / "configs" / "sac_solo12.toml")


@pytest.fixture(scope="module")
def tuned(config):
    return tune_fixed_gains(config, **TINY, seed=1)


@pytest.fixture(scope="module")
def tuned_file(tuned, tmp_path_factory) -> Path:
    return save_tuned_gains(tuned, tmp_path_factory.mktemp("tune") / "tuned.json")


def _action_map(env_cfg: EnvConfig):
    env = gym.make("toolkit/Solo12GainTuning-v0", config=env_cfg)
    try:
        return env.unwrapped.action_map
    finally:
        env.close()


def test_search_starts_at_nominal_and_stays_in_the_box(config, tuned):
    env_cfg = EnvConfig(**{**tuned.env_config, "initial_gains": "nominal"})
    amap = _action_map(env_cfg)
    assert env_cfg.grouping == "stance_swing" and tuned.labels == amap.grouping.labels
    assert len(tuned.candidates) == TINY["candidates"] + TINY["refine"]
    np.testing.assert_allclose(tuned.candidates[0]["gains"], amap.nominal)
    assert tuned.score >= tuned.candidates[0]["score"]
    assert tuned.score == max(c["score"] for c in tuned.candidates)
    for c in tuned.candidates:
        g = np.asarray(c["gains"])
        assert g.shape == (6, 3)
        assert np.all(g >= amap.lower) and np.all(g <= amap.upper)
        assert amap.contains(g)
        for key in ("score", "power_w", "tracking_rmse_rad"):
            assert math.isfinite(c[key]), key
    assert tuned.power_w > 0 and tuned.tracking_rmse_rad > 0
    assert all(s < TRAIN_SEED_LIMIT for s in tuned.provenance["episode_seeds"])
    assert tuned.feedforward is None and tuned.provenance["seconds"] == 0.5


def test_save_load_round_trip(tuned, tuned_file):
    back = load_tuned_gains(tuned_file)
    np.testing.assert_array_equal(back.gains, tuned.gains)
    assert back.labels == tuned.labels
    assert (back.score, back.power_w, back.tracking_rmse_rad) == (
        tuned.score,
        tuned.power_w,
        tuned.tracking_rmse_rad,
    )
    assert back.candidates == json.loads(json.dumps(tuned.candidates))
    assert back.env_config == tuned.env_config
    assert back.provenance["episode_seeds"] == tuned.provenance["episode_seeds"]


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: "{not json", "not valid JSON"),
        (lambda d: {**d, "format": "other"}, "not a tuned-gains file"),
        (lambda d: {**d, "gains": d["gains"][:2]}, "shape (6, 3)"),
        (lambda d: {**d, "gains": [[-1, 0, 0]] * 6}, "finite and >= 0"),
        (lambda d: {k: v for k, v in d.items() if k != "env_config"}, "'env_config'"),
        (lambda d: {**d, "score": "high"}, "'score' must be a number"),
    ],
)
def test_malformed_file_is_refused(tuned_file, tmp_path, edit, message):
    doc = json.loads(tuned_file.read_text())
    bad = edit(doc)
    p = tmp_path / "bad.json"
    p.write_text(bad if isinstance(bad, str) else json.dumps(bad))
    with pytest.raises(ToolkitInputError, match=message.replace("(", r"\(").replace(")", r"\)")):
        load_tuned_gains(p)
    with pytest.raises(ToolkitInputError, match="not found"):
        load_tuned_gains(tmp_path / "missing.json")


def test_per_group_initial_gains_run_exactly(tuned):
    rows = np.asarray(tuned.gains).tolist()  # lists, as from TOML or JSON
    cfg = EnvConfig(grouping="stance_swing", initial_gains=rows, fallback=False)
    assert cfg.initial_gains == tuple(tuple(r) for r in rows)
    env = gym.make("toolkit/Solo12GainTuning-v0", config=cfg, max_episode_steps=3)
    try:
        _, info = env.reset(seed=5)
        np.testing.assert_array_equal(info["gains"], tuned.gains)
        _, _, _, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        np.testing.assert_array_equal(info["gains"], tuned.gains)
        assert info["in_gain_set"]
    finally:
        env.close()


def test_bad_per_group_initial_gains():
    with pytest.raises(ToolkitInputError, match=r"shape \(n_groups, 3\)"):
        EnvConfig(initial_gains=[[3.0, 0.0], [3.0, 0.0, 0.3]])
    with pytest.raises(ToolkitInputError, match="finite and >= 0"):
        EnvConfig(initial_gains=[[3.0, 0.0, 0.3], [3.0, math.nan, 0.3]])
    cfg = EnvConfig(grouping="stance_swing", initial_gains=[[3.0, 0.0, 0.3]] * 3)
    with pytest.raises(ToolkitInputError, match=r"shape \(6, 3\) for grouping 'stance_swing'"):
        gym.make("toolkit/Solo12GainTuning-v0", config=cfg)


def test_evaluate_with_tuned_baseline(tuned_file):
    tuned = tuned_controller("tuned", tuned_file, feedforward=None)
    controllers = [fixed_controller("nominal"), tuned]
    summary, results = evaluate(
        controllers, episodes=1, seed=10_000, levels=[0], feedforward=None, seconds=0.3
    )
    m = summary["controllers"]["tuned"]
    for key in METRICS:
        assert key in m and math.isfinite(m[key]["mean"]), key
    assert m["gain_violations"]["mean"] == 0.0 and m["fallbacks"]["mean"] == 0.0
    trace = next(r for r in results if r.label == "tuned").trace
    np.testing.assert_allclose(trace["gains"], np.broadcast_to(tuned.initial_gains, (15, 6, 3)))
    rel = summary["relative_change"]
    assert set(rel["nominal"]["vs_tuned"]) == set(summary["controllers"]["nominal"])
    assert "vs_nominal" in rel["tuned"]


def test_tuned_baseline_setting_and_name_checked(tuned_file):
    with pytest.raises(ToolkitInputError, match="refusing to evaluate them with feedforward"):
        tuned_controller("tuned", tuned_file, feedforward="static")
    with pytest.raises(ToolkitInputError, match="not hand or nominal"):
        tuned_controller("hand", tuned_file, feedforward=None)


def test_cli_tune_and_evaluate(tmp_path, capsys):
    out = tmp_path / "t.json"
    args = ["tune", "--config", str(ROOT / "configs" / "sac_solo12.toml"), "--candidates", "2"]
    args += ["--refine", "0", "--seeds", "1", "--seconds", "0.2", "--out", str(out)]
    assert main([*args, "--env-override", "grouping=joint_type", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert len(doc["gains"]) == 3 and load_tuned_gains(out).labels == ("HAA", "HFE", "KFE")
    assert main(["tune", "--config", args[2], "--seeds", "0", "--out", str(out)]) == 2
    assert "--seeds must be an integer in 1..10000, got 0" in capsys.readouterr().err
    res = tmp_path / "ev.json"
    ev = ["evaluate", "--baselines", f"hand,best={out}", "--episodes", "1", "--seconds", "0.2"]
    assert main([*ev, "--terrain", "flat", "--json", str(res), "--quiet"]) == 0
    summary = json.loads(res.read_text())
    assert "vs_best" in summary["relative_change"]["hand"]
    assert summary["provenance"]["tuned_baselines"]["best"]["grouping"] == "joint_type"
    assert main([*ev[:2], f"x={tmp_path / 'none.json'}", "--quiet"]) == 2
