"""Sample efficiency from training curves: known values, censoring, refusals, and the CLI on
the committed SAC and DDPG seed policies."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from toolkit.cli import main
from toolkit.errors import ToolkitInputError
from toolkit.rl.curves import (
    Curve,
    learning_curve_response,
    per_seed_efficiency,
    sample_efficiency,
)

ROOT = Path(__file__).resolve().parents[2]
SEEDS = ROOT / "data" / "policies" / "seeds"


def _curve(name, seed, returns, power=None, **env):
    ret = np.asarray(returns, float)
    step = 250.0 * np.arange(1, ret.size + 1)
    pw = np.full(ret.size, 3.0) if power is None else np.asarray(power, float)
    meta = {"seed": seed, "env_config": {"w_power": 0.3, **env}}
    return Curve(name, f"{name}/seed{seed}", step, ret, pw, meta)


def test_per_seed_measures_known_values():
    c = _curve("sac", 0, [-10, -8, -6, -4, -2, 0], power=[4, 4, 3, 3, 2, 2])
    got = per_seed_efficiency(c, window=2, threshold=-5.0)
    # Moving averages -9, -7, -5, -3, -1: -5 is first reached by episodes 3-4 (step 1000).
    np.testing.assert_allclose(
        [got["final_return"], got["mean_return"], got["steps_to_threshold"], got["final_power_w"]],
        [-1.0, -5.0, 1000.0, 2.0],
    )
    assert got["reached"] == 1.0


def test_default_threshold_and_censoring():
    fast = [_curve("fast", s, [-10, 0, 0, 0]) for s in (0, 1)]
    slow = [_curve("slow", 0, [-10, -10, -10, -2]), _curve("slow", 1, [-10, -10, -10, -10])]
    res = sample_efficiency(fast + slow, window=1)
    # The threshold is the lower of the two names' mean final returns: slow's (-2 - 10) / 2.
    assert res["threshold"] == pytest.approx(-6.0)
    eff = res["sample_efficiency"]
    assert eff["fast"]["steps_to_threshold"]["mean"] == pytest.approx(500.0)
    # slow/seed1 never gets there: counted with its whole budget (1000), and not as reached.
    assert res["per_seed"]["slow/seed1"]["steps_to_threshold"] == 1000.0
    assert eff["slow"]["steps_to_threshold"]["mean"] == pytest.approx(1000.0)
    assert eff["slow"]["reached"] == {"mean": 1.0, "n": 2}
    assert eff["fast"]["final_return"]["n"] == 2


def test_unequal_budgets_and_different_rewards_are_refused():
    a = _curve("sac", 0, [-5.0] * 40)
    with pytest.raises(ToolkitInputError, match="equal budgets"):
        sample_efficiency([a, _curve("ddpg", 0, [-5.0] * 20)])
    with pytest.raises(ToolkitInputError, match="different rewards"):
        sample_efficiency([a, _curve("ddpg", 0, [-5.0] * 40, w_power=1.0)])


def test_response_is_on_a_common_grid_with_the_seed_range():
    curves = [_curve("sac", s, np.linspace(-10, 0, 20) + s) for s in (0, 1, 2)]
    r = learning_curve_response(curves, window=5, points=30)["sac"]
    assert r["step"].shape == (30,)
    assert np.all(r["return_min"] <= r["return_mean"]) and np.all(
        r["return_mean"] <= r["return_max"]
    )
    np.testing.assert_allclose(r["return_max"] - r["return_min"], 2.0)  # seeds offset by 0..2


def test_cli_on_the_committed_sac_and_ddpg_seeds(tmp_path, capsys):
    args = ["curves"]
    for algo in ("sac", "ddpg"):
        for s in range(3):
            args += ["--policy", f"{algo}={SEEDS / f'{algo}_sched_paper_delta20_s{s}'}"]
    out_json, out_png = tmp_path / "se.json", tmp_path / "se.png"
    assert main([*args, "--json", str(out_json), "--plot", str(out_png)]) == 0
    res = json.loads(out_json.read_text())
    assert set(res["sample_efficiency"]) == {"sac", "ddpg"}
    assert all(v["final_return"]["n"] == 3 for v in res["sample_efficiency"].values())
    assert res["budget_steps"] == {"sac": 24000.0, "ddpg": 24000.0}
    assert res["provenance"]["policies"]["ddpg/seed2"]["algo"] == "ddpg"
    assert res["provenance"]["policies"]["ddpg/seed2"]["backend"] == "sb3"  # no key: pre-SBX
    assert out_png.stat().st_size > 10_000
    # The plot found on its own says which command drew it, as the JSON beside it does.
    embedded = json.loads(Image.open(out_png).text["Description"])
    assert embedded["command"] == res["provenance"]["command"]
    assert embedded["policies"] == res["provenance"]["policies"]
    assert res["provenance"]["plots"] == [str(out_png)]  # the docs page links plot and file
    assert "reached the threshold" in capsys.readouterr().out


def test_cli_bad_input_exits_2_and_writes_nothing(tmp_path, capsys):
    out_json = tmp_path / "se.json"
    missing = tmp_path / "none.zip"
    assert main(["curves", "--policy", f"sac={missing}", "--json", str(out_json)]) == 2
    assert "no training curve" in capsys.readouterr().err
    assert not out_json.exists()
    assert main(["curves", "--policy", "no-equals-sign"]) == 2


def test_cli_malformed_or_incomplete_curve_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.zip"
    bad.with_suffix(".csv").write_text("step,return,avg_mech_power_w\n250,abc,3.0\n")
    assert main(["curves", "--policy", f"sac={bad}"]) == 2
    assert "is malformed" in capsys.readouterr().err
    short = tmp_path / "short.zip"
    short.with_suffix(".csv").write_text("step,return\n250,-3.0\n")
    assert main(["curves", "--policy", f"sac={short}"]) == 2
    assert "lacks values" in capsys.readouterr().err
