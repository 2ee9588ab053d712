"""Evaluation on the real env: every metric from one short episode, held-out seeds, the
training-setting check, the CLI's JSON and plots; and the gain-set guard."""

from __future__ import annotations

import json
import math

import gymnasium as gym
import numpy as np
import pytest

import toolkit.envs  # noqa: F401
from toolkit.cli import main
from toolkit.envs import EnvConfig
from toolkit.envs.actions import resolve_gain_set
from toolkit.errors import ToolkitInputError
from toolkit.rl.callbacks import GainGuard
from toolkit.rl.evaluate import (
    METRICS,
    aggregate,
    base_env_config,
    fixed_controller,
    load_policy,
    relative_change,
    run_episode,
    summarize,
)
from toolkit.rl.train import gain_set_checker
from toolkit.robots import load_robot


def test_one_short_episode_yields_every_metric():
    res = run_episode(fixed_controller("hand"), EnvConfig(), 0, 10_000, 0.6, trace=True)
    assert set(METRICS) <= set(res.metrics)
    for key in METRICS:
        assert math.isfinite(res.metrics[key]), key
    assert res.metrics["avg_mech_power_w"] > 0 and res.metrics["torque_var"] > 0
    assert res.metrics["fell"] == 0.0
    # The hand-tuned gains run unprojected: every decision counts as a violation exactly when
    # they lie outside the gain set in use (the certified one does not contain them).
    gs = resolve_gain_set(EnvConfig().gain_set, load_robot("solo12"))
    outside = not gs.contains(gs.hand_tuned_array)
    assert res.metrics["gain_violations"] == (30.0 if outside else 0.0)
    assert res.metrics["id_floor_power_w"] > 0
    assert res.trace["gains"].shape == (30, 3, 3)  # 0.6 s at 50 Hz, 3 groups
    np.testing.assert_allclose(res.trace["gains"][:, :, 0], 3.0)  # the fixed hand Kp
    assert list(res.trace["group_labels"]) == ["HAA", "HFE", "KFE"]  # the plot legend


def test_policy_episode_and_aggregate(trained_run):
    _, train_res = trained_run
    pol = load_policy(f"sac={train_res.policy_path}", feedforward=None)
    hand = fixed_controller("hand")
    eps = [
        run_episode(c, EnvConfig(grouping="joint_type"), 0, 10_000 + i, 0.3)
        for c in (hand, pol)
        for i in range(2)
    ]
    summary = aggregate([hand, pol], eps)
    assert set(summary["controllers"]) == {"hand", "sac"}
    power = summary["controllers"]["sac"]["avg_mech_power_w"]
    assert power["ci_low"] <= power["mean"] <= power["ci_high"] and power["n"] == 2
    assert summary["totals"]["sac"]["gain_violations"] == 0
    rel = relative_change(summary, ["hand"])["sac"]["vs_hand"]["avg_mech_power_w"]
    h = summary["controllers"]["hand"]["avg_mech_power_w"]["mean"]
    assert rel == pytest.approx(100 * (power["mean"] - h) / h)


def test_setting_mismatch_refused(trained_run):
    _, train_res = trained_run
    with pytest.raises(ToolkitInputError, match="trained without feedforward"):
        load_policy(str(train_res.policy_path), feedforward="static")


def test_cli_json_plots_and_held_out_seed(tmp_path, capsys):
    out = tmp_path / "r.json"
    argv = ["evaluate", "--baselines", "hand,nominal", "--episodes", "2", "--seconds", "0.3",
            "--terrain", "flat", "--json", str(out), "--plots", str(tmp_path / "p")]  # fmt: skip
    assert main(argv) == 0
    doc = json.loads(out.read_text())
    for name in ("hand", "nominal"):
        for key in METRICS:
            assert set(doc["controllers"][name][key]) >= {"mean", "ci_low", "ci_high"}
    assert doc["provenance"]["eval_seeds"] == [10_000, 10_001]
    assert "sacpid evaluate" in doc["provenance"]["command"]
    assert len(list((tmp_path / "p").glob("*.png"))) == 5
    assert "P mech W" in capsys.readouterr().out
    assert main(["evaluate", "--baselines", "hand", "--seed", "5", "--episodes", "1"]) == 2
    assert "overlaps the training terrain seeds" in capsys.readouterr().err


def test_summarize_t_interval():
    s = summarize([1.0, 2.0, 3.0, float("inf")])
    assert s["n"] == 3 and s["mean"] == 2.0
    assert s["ci_high"] - s["mean"] == pytest.approx(4.302653 / math.sqrt(3), rel=1e-5)


def test_guard_counts_out_of_set_gains_from_the_env():
    """An out-of-set gain applied by the real env (projection off) is counted."""
    env = gym.make(
        "toolkit/Solo12GainTuning-v0",
        config=EnvConfig(initial_gains=(9.0, 0.0, 0.3), project_gains=False, fallback=False),
    )
    base = env.unwrapped
    guard = GainGuard(gain_set_checker(base.gain_set))
    trusting = GainGuard(None)  # the env's own flag only
    try:
        env.reset(seed=10_000)
        infos = [env.step(np.zeros(env.action_space.shape, np.float32))[-1] for _ in range(3)]
    finally:
        env.close()
    assert guard.check(infos) == 3 and trusting.check(infos) == 3
    inside = {"gains": base.gain_set.nominal_array, "in_gain_set": True}
    assert guard.check([inside]) == 0
    lying = {"gains": np.full((3, 3), 99.0), "in_gain_set": True}  # a wrong flag is caught
    assert guard.check([lying]) == 1 and trusting.check([lying]) == 0
    assert guard.violations == 4 and guard.first_violation[0] == [9.0, 0.0, 0.3]


def test_baselines_run_fixed_gains_whatever_the_policy_action_mode(trained_run):
    """An absolute-action policy must not turn the baselines' zero actions into box centres."""
    import dataclasses

    _, train_res = trained_run
    pol = load_policy(str(train_res.policy_path), feedforward=None)
    meta = {**pol.meta, "env_config": {**pol.meta["env_config"], "action_mode": "absolute"}}
    pol = dataclasses.replace(pol, meta=meta)
    base = base_env_config([fixed_controller("hand"), pol], None)
    assert base.action_mode == "delta"
    res = run_episode(fixed_controller("hand"), base, 0, 10_000, 0.2, trace=True)
    np.testing.assert_allclose(res.trace["gains"][:, :, 0], 3.0)


def test_relative_change_over_seeds_on_a_committed_evaluation():
    """On a real 3-seed evaluation: the seeds' mean change is the change of the mean (the
    baseline is one number), and the interval is the t-interval of the three per-seed changes."""
    from pathlib import Path

    from toolkit.rl.evaluate import relative_change_over_seeds

    path = Path(__file__).resolve().parents[2] / "data/results/rl_eval_ff_tunedinit.json"
    summary = json.loads(path.read_text())
    over = relative_change_over_seeds(summary, ["hand", "tuned"])
    assert set(over) == {"sac_tunedinit"}  # the only name with several seeds
    for base in ("hand", "tuned"):
        got = over["sac_tunedinit"][f"vs_{base}"]["avg_mech_power_w"]
        want = summary["relative_change"]["sac_tunedinit"][f"vs_{base}"]["avg_mech_power_w"]
        assert got["n"] == 3
        np.testing.assert_allclose(got["mean"], want, rtol=1e-12)
        b = summary["controllers"][base]["avg_mech_power_w"]["mean"]
        per_seed = [
            100
            * (summary["per_seed"][f"sac_tunedinit/seed{s}"]["avg_mech_power_w"]["mean"] - b)
            / b
            for s in range(3)
        ]
        np.testing.assert_allclose(
            [got["ci_low"], got["ci_high"]],
            [summarize(per_seed)["ci_low"], summarize(per_seed)["ci_high"]],
        )
        assert got["ci_low"] < min(per_seed) and max(per_seed) < got["ci_high"]


#: Student-t quantiles t(0.975, dof) for the known-value tables below.
_T1, _T3 = 12.706204736174694, 3.182446305284263


def _episode(label: str, level: int, seed: int, power: float, falls: int = 0):
    from toolkit.rl.evaluate import EpisodeResult

    return EpisodeResult(label, level, seed, {"avg_mech_power_w": power, "falls": falls})


def test_aggregate_over_seeds_and_terrains_known_values():
    """Two training seeds of one name are aggregated over the seeds' means; ``per_terrain``
    pools the episodes of every seed at each level: checked against hand-worked values."""
    from pathlib import Path

    from toolkit.rl.controllers import Controller
    from toolkit.rl.evaluate import relative_change_over_seeds

    hand = fixed_controller("hand")
    s0 = Controller("sac", "sac/seed0", policy_path=Path("s0.zip"))
    s1 = Controller("sac", "sac/seed1", policy_path=Path("s1.zip"))
    # (label, level, power) of each episode: two seeds per level.
    table = [
        ("hand", 0, 2.0), ("hand", 0, 4.0), ("hand", 1, 6.0), ("hand", 1, 8.0),
        ("sac/seed0", 0, 1.0), ("sac/seed0", 0, 1.0), ("sac/seed0", 1, 1.0), ("sac/seed0", 1, 1.0),
        ("sac/seed1", 0, 2.0), ("sac/seed1", 0, 2.0), ("sac/seed1", 1, 3.0), ("sac/seed1", 1, 3.0),
    ]  # fmt: skip
    eps = [
        _episode(lb, lv, 10_000 + i % 2, p, falls=int(lb == "hand" and p == 8.0))
        for i, (lb, lv, p) in enumerate(table)
    ]
    out = aggregate([hand, s0, s1], eps)

    def row(d):
        return [d["mean"], d["ci_low"], d["ci_high"], d["n"]]

    p = "avg_mech_power_w"
    # hand: 4 episodes, mean 5, sample sd sqrt(20/3).
    h = _T3 * math.sqrt(20 / 3) / 2
    np.testing.assert_allclose(row(out["controllers"]["hand"][p]), [5, 5 - h, 5 + h, 4])
    # sac: over the seed means 1 and 2.5 (n = 2 seeds, not 8 episodes), sd 1.5/sqrt(2).
    h = _T1 * (1.5 / math.sqrt(2)) / math.sqrt(2)
    np.testing.assert_allclose(row(out["controllers"]["sac"][p]), [1.75, 1.75 - h, 1.75 + h, 2])
    assert out["controllers"]["sac"][p]["over"] == "seeds"
    np.testing.assert_allclose(row(out["per_seed"]["sac/seed0"][p]), [1, 1, 1, 4])
    h = _T3 * math.sqrt(1 / 3) / 2
    np.testing.assert_allclose(row(out["per_seed"]["sac/seed1"][p]), [2.5, 2.5 - h, 2.5 + h, 4])
    # per terrain: hand [2, 4] and [6, 8]; sac pooled [1, 1, 2, 2] and [1, 1, 3, 3].
    np.testing.assert_allclose(row(out["per_terrain"]["hand"]["0"][p]), [3, 3 - _T1, 3 + _T1, 2])
    np.testing.assert_allclose(row(out["per_terrain"]["hand"]["1"][p]), [7, 7 - _T1, 7 + _T1, 2])
    h0, h1 = _T3 * math.sqrt(1 / 3) / 2, _T3 * math.sqrt(4 / 3) / 2
    np.testing.assert_allclose(row(out["per_terrain"]["sac"]["0"][p]), [1.5, 1.5 - h0, 1.5 + h0, 4])
    np.testing.assert_allclose(row(out["per_terrain"]["sac"]["1"][p]), [2, 2 - h1, 2 + h1, 4])
    assert out["totals"]["hand"] == {"episodes": 4, "seeds": 1, "falls": 1, "fallbacks": 0,
                                     "gain_violations": 0}  # fmt: skip
    assert out["totals"]["sac"]["episodes"] == 8 and out["totals"]["sac"]["seeds"] == 2
    # Changes against hand: of the mean (-65%), and over the seeds (-80% and -50%).
    assert relative_change(out, ["hand"])["sac"]["vs_hand"][p] == pytest.approx(-65.0)
    over = relative_change_over_seeds(out, ["hand"])["sac"]["vs_hand"][p]
    h = _T1 * (30 / math.sqrt(2)) / math.sqrt(2)
    np.testing.assert_allclose(row(over), [-65, -65 - h, -65 + h, 2])


def test_two_workers_give_the_numbers_of_one(trained_run):
    """``--workers 2`` runs the same episodes in other processes: every number is the same."""
    from toolkit.rl.evaluate import evaluate

    _, train_res = trained_run
    ctrls = [fixed_controller("hand"), load_policy(str(train_res.policy_path), feedforward=None)]
    kw = dict(episodes=2, seed=10_000, levels=[0, 1], feedforward=None, seconds=0.3)
    one, eps1 = evaluate(ctrls, workers=1, **kw)
    two, eps2 = evaluate(ctrls, workers=2, **kw)
    assert [(e.label, e.terrain_level, e.seed) for e in eps1] == [
        (e.label, e.terrain_level, e.seed) for e in eps2
    ]
    for a, b in zip(eps1, eps2, strict=True):
        assert a.metrics == b.metrics
    assert json.dumps(one, sort_keys=True) == json.dumps(two, sort_keys=True)
    assert one["totals"]["sac"]["episodes"] == 4


def test_parse_terrains_follows_simulate():
    """One rule for both commands: ``rough:0`` is flat, levels beyond the maximum refused."""
    from toolkit.rl.evaluate import parse_terrains

    assert parse_terrains("flat,rough:0,rough:2") == [0, 0, 2]
    for bad in ("rough:9", "rough:-1", "bumpy", ""):
        with pytest.raises(ToolkitInputError, match="terrain"):
            parse_terrains(bad)


@pytest.mark.parametrize("shape", [(2,), (9, 2), (4, 3), (0,)])
def test_wrong_shape_action_names_the_expected_shape(shape):
    env = gym.make("toolkit/Solo12GainTuning-v0", config=EnvConfig(grouping="joint_type"))
    try:
        env.reset(seed=10_000)
        with pytest.raises(ToolkitInputError, match=r"action must have 9 values .*\(3, 3\)"):
            env.step(np.zeros(shape, np.float32))
        env.step(np.zeros((3, 3), np.float32))  # the gain layout itself is accepted
    finally:
        env.close()


def test_baselines_of_another_robot_keep_its_gain_set() -> None:
    """The default gain set is Solo12's: Go1's fixed baselines take the set its tuned
    baseline (or policy) was made in, and Solo12's keep the default."""
    from pathlib import Path

    from toolkit.rl.controllers import tuned_controller

    root = Path(__file__).resolve().parents[2]
    go1 = tuned_controller(
        "tuned", root / "data/baselines/tuned_go1_switching.json", feedforward=None
    )
    base = base_env_config([fixed_controller("hand"), go1], None)
    assert base.robot == "go1"
    assert base.gain_set == "data/gainsets/go1_scheduled_switching.json"
    solo = tuned_controller(
        "tuned", root / "data/baselines/tuned_paper_switching.json", feedforward=None
    )
    assert base_env_config([solo], None).gain_set == EnvConfig().gain_set
