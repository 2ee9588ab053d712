"""The suite's oracle: seeded with the tuned schedule (never below it on its training seeds),
its cache key, its check against the tuned schedule, and the suite file's [defaults]."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from toolkit.cli import main
from toolkit.envs.scenario import Scenario
from toolkit.errors import ToolkitInputError
from toolkit.rl.baselines import tune_fixed_gains
from toolkit.rl.config import AgentConfig, CurriculumConfig, EnvSection
from toolkit.rl.suite import load_suite
from toolkit.rl.suite_oracle import ORACLE_SEEDING, OracleBudget, oracle_check, oracle_key
from toolkit.rl.suite_report import print_suite

ROOT = Path(__file__).resolve().parents[2]

#: Gains of the provisional box (joint_type groups) that earn more reward than its nominal
#: (the hand-tuned 3/0/0.3) in 0.5 s flat episodes: the "tuned schedule" the search must keep.
_BETTER = [[2.309, 0.0, 0.155], [3.94, 0.0, 0.332], [3.688, 0.0, 0.431]]


def test_the_search_seeded_with_a_schedule_never_scores_below_it() -> None:
    config = AgentConfig(
        env=EnvSection(overrides={"gain_set": None, "settle_s": 0.05}),
        curriculum=CurriculumConfig(enabled=False),
    )
    t = tune_fixed_gains(
        config, candidates=2, refine=1, seeds=1, seconds=0.5, seed=0,
        extra_candidates={"tuned fixed schedule": _BETTER},
    )  # fmt: skip
    rows = t.candidates
    assert len(rows) == 2 + 1 + 1  # the extra comes on top of the budget
    np.testing.assert_allclose(rows[0]["gains"], [[3.0, 0.0, 0.3]] * 3)  # 0: the nominal
    assert rows[1]["source"] == "tuned fixed schedule" and "source" not in rows[0]
    np.testing.assert_allclose(rows[1]["gains"], _BETTER)  # inside the box: not clipped
    (extra,) = t.provenance["extra_candidates"]
    assert extra == {"index": 1, "source": "tuned fixed schedule", "score": rows[1]["score"],
                     "clipped": False}  # fmt: skip
    assert t.score >= rows[1]["score"] > rows[0]["score"]  # never below it, and it mattered
    assert t.score == max(r["score"] for r in rows)
    with pytest.raises(
        ToolkitInputError, match="extra candidate 'x' must be finite gains of shape"
    ):
        tune_fixed_gains(config, candidates=1, refine=0, seeds=1, seconds=0.1,
                         extra_candidates={"x": [[1.0, 0.0, 0.1]]})  # fmt: skip


def test_the_oracle_key_holds_the_seeding_and_the_tuned_gains() -> None:
    key = oracle_key(Scenario(), {"w_power": 0.1}, OracleBudget(), _BETTER)
    assert re.fullmatch(r"[0-9a-f]{16}", key)
    assert key == oracle_key(Scenario(), {"w_power": 0.1}, OracleBudget(), _BETTER)
    other = np.array(_BETTER) * 1.01
    assert key != oracle_key(Scenario(), {"w_power": 0.1}, OracleBudget(), other)
    assert key != oracle_key(Scenario(start_joint_noise_rad=0.05), {"w_power": 0.1},
                             OracleBudget(), _BETTER)  # fmt: skip
    assert ORACLE_SEEDING.endswith("/1")  # a new rule gets a new tag, and so new keys


def _row(power: float, tracking: float, **vs: dict) -> dict:
    return {"avg_mech_power_w": {"mean": power}, "tracking_rmse_rad": {"mean": tracking},
            "vs_tuned": vs}  # fmt: skip


@pytest.mark.parametrize(
    ("oracle", "status"),
    [
        ((4.8, 0.050), "better"),
        ((5.2, 0.049), "worse"),  # more power, tracking within 5%: worse at equal tracking
        ((5.2, 0.060), "worse"),
        ((5.2, 0.040), "trades power for tracking"),
        ((float("nan"), 0.05), "n/a"),
    ],
)
def test_oracle_check_flags_more_power_at_equal_tracking(oracle, status) -> None:
    prov = {"seeded_with": {"oracle_training_score": 2.0, "tuned_training_score": 1.5}}
    c = oracle_check({"tuned": _row(5.0, 0.05), "oracle": _row(*oracle)}, prov, 0.05)
    assert c["status"] == status and c["worse_than_tuned"] == (status == "worse")
    assert c["training_score"] >= c["tuned_training_score"] and c["seeded_with_tuned"]


def test_the_table_says_what_the_oracle_maximises_and_flags_a_worse_one(capsys) -> None:
    change = {"mean": 4.0, "ci_low": 1.0, "ci_high": 7.0, "n": 10}
    rows = {"tuned": {**_row(5.0, 0.05), "label": "tuned", "falls": 0, "episodes": 10},
            "oracle": {**_row(5.2, 0.05, avg_mech_power_w=change), "label": "o", "falls": 0,
                       "episodes": 10}}  # fmt: skip
    check = oracle_check(rows, {}, 0.05)
    doc = {
        "scenarios": [{"name": "rough3", "controllers": rows, "oracle_check": check}],
        "oracle_objective": {"maximises": "mean episode return", "weights": {"w_power": 0.1}},
    }
    print_suite(doc)
    out = capsys.readouterr().out
    assert "maximising the mean episode return (w_power=0.1; mechanical power)" in out
    assert re.search(r"FLAG rough3: the oracle is worse than tuned .* power \+4\.0%", out)


def test_defaults_apply_to_every_scenario_and_the_shipped_suite_perturbs_every_start(
    tmp_path, capsys
) -> None:
    s = load_suite(ROOT / "configs" / "eval_suite.toml")
    assert all(v.start_joint_noise_rad == 0.05 for _, v in s.scenarios)
    path = tmp_path / "suite.toml"
    text = ('[defaults]\nstart_joint_noise_rad = 0.02\n[[scenario]]\nname = "a"\n'
            '[[scenario]]\nname = "b"\nstart_joint_noise_rad = 0.0\n')  # fmt: skip
    path.write_text(text)
    got = dict(load_suite(path).scenarios)
    assert got["a"].start_joint_noise_rad == 0.02 and got["b"].start_joint_noise_rad == 0.0
    for bad, match in (("-0.1", "must lie in"), ("nan", "must lie in")):
        path.write_text(text.replace("= 0.02", f"= {bad}"))
        assert main(["evaluate", "--suite", str(path), "--no-oracle"]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "[defaults]: start_joint_noise_rad" in err, err
        assert match in err
