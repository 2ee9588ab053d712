"""The evaluation suite: the shipped file, its statistics, bad files, and a tiny real run."""

from __future__ import annotations

import json
import re
from importlib import metadata
from pathlib import Path

import pytest

from tests.rl.conftest import HEAVY_SCENARIO, TINY_SUITE
from toolkit.cli import main
from toolkit.rl.suite import gap_closed, load_suite, oracle_file, paired_change

ROOT = Path(__file__).resolve().parents[2]

#: Two scenarios: the nominal one and a heavier, faster one.
_TINY = TINY_SUITE + HEAVY_SCENARIO


def test_the_shipped_suite_is_one_factor_at_a_time_on_held_out_seeds() -> None:
    s = load_suite(ROOT / "configs" / "eval_suite.toml")
    scen = dict(s.scenarios)
    assert 11 <= len(scen) <= 12
    assert s.episodes >= 10 and s.seconds == 10.0 and s.seed >= 10000
    assert {v.terrain_level for v in scen.values()} == set(range(5))
    assert {v.payload_fraction for v in scen.values()} == {0.0, 0.25, 0.5}
    assert {v.speed_mps for v in scen.values()} == {0.15, 0.25, 0.35}
    assert {v.push_force_n > 0 for v in scen.values()} == {True, False}
    nominal = scen["nominal"]
    for name, v in scen.items():  # each differs from the nominal in one field at most
        diff = [k for k, x in v.to_dict().items() if x != nominal.to_dict()[k]]
        assert len(diff) <= 1, (name, diff)
    assert Path(ROOT / s.tuned).is_file()


def test_paired_change_is_the_mean_difference_over_the_baseline() -> None:
    r = paired_change([1.1, 2.2, 3.3], [1.0, 2.0, 3.0])
    assert r["mean"] == pytest.approx(10.0) and r["n"] == 3
    assert r["ci_low"] < 10.0 < r["ci_high"]
    # Pairing removes the between-episode spread: a constant offset has a zero-width interval.
    c = paired_change([2.0, 5.0, 9.0], [1.0, 4.0, 8.0])
    assert c["ci_low"] == c["ci_high"] == pytest.approx(100 * 1.0 / (13 / 3))
    assert paired_change([float("nan")], [1.0])["n"] == 0


def test_gap_closed() -> None:
    assert gap_closed(10.0, 8.0, 8.0) == pytest.approx(1.0)
    assert gap_closed(10.0, 11.0, 8.0) == pytest.approx(-0.5)
    assert gap_closed(10.0, 9.0, 10.5) is None  # the oracle is no better: no gap to close


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (_TINY.replace("episodes = 1", "episodez = 1"), "unknown key 'suite.episodez'"),
        (_TINY.replace("seed = 20000", "seed = 5"), "overlaps the training terrain seeds"),
        (
            _TINY.replace("payload_fraction = 0.5", "payload_fraction = 0.9"),
            r"scenario 'heavy': payload_fraction must lie in \[0, 0.5\]",
        ),
        (_TINY.replace("speed_mps = 0.35", "speed = 0.35"), "scenario 'heavy': unknown key"),
        (_TINY[: _TINY.index("[[scenario]]")], "no scenario list"),
        (_TINY.replace("candidates = 1", "candidates = 0"), "oracle.candidates must be"),
        (_TINY + "[extra]\n", "unknown key 'extra'"),
        ("[suite\n", "not valid TOML"),
    ],
)
def test_bad_suite_files_exit_2_with_one_line(tmp_path, capsys, text, match) -> None:
    path = tmp_path / "suite.toml"
    path.write_text(text)
    assert main(["evaluate", "--suite", str(path), "--no-oracle"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert re.search(match, err), err


def test_a_tiny_suite_runs_end_to_end_and_reuses_its_oracles(tmp_path, capsys) -> None:
    suite = tmp_path / "suite.toml"
    suite.write_text(_TINY)
    oracles, out, plots = tmp_path / "oracles", tmp_path / "suite.json", tmp_path / "plots"
    argv = ["evaluate", "--suite", str(suite), "--oracle-dir", str(oracles), "--json", str(out),
            "--plots", str(plots)]  # fmt: skip
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "oracle heavy: tuning" in err
    doc = json.loads(out.read_text())
    assert doc["format"] == "sacpid-eval-suite/1"
    prov = doc["provenance"]
    assert prov["eval_seeds"] == [20000, 20000] and prov["command"].startswith("sacpid evaluate")
    assert [s["name"] for s in prov["scenarios"]] == ["nominal", "heavy"]
    assert prov["version"] and prov["config"]["oracle"]["candidates"] == 1
    assert prov["versions"]["pybullet"] == metadata.version("pybullet")
    heavy = doc["scenarios"][1]
    assert heavy["scenario"]["payload_fraction"] == 0.5 and heavy["scenario"]["speed_mps"] == 0.35
    rows = heavy["controllers"]
    assert set(rows) == {"hand", "nominal", "tuned", "oracle"}
    assert "vs_tuned" not in rows["tuned"] and rows["hand"]["vs_tuned"]["avg_mech_power_w"]["n"]
    for row in rows.values():  # every episode's values kept, in seed order
        per = row["per_episode"]
        assert per["seeds"] == [20000]
        for key in ("avg_mech_power_w", "tracking_rmse_rad"):
            assert per[key] == pytest.approx([row[key]["mean"]], rel=1e-12)
    # The heavy, faster scenario costs the same fixed gains more power than the nominal one.
    nominal = doc["scenarios"][0]["controllers"]
    assert rows["hand"]["avg_mech_power_w"]["mean"] > nominal["hand"]["avg_mech_power_w"]["mean"]
    tuned_file = json.loads(oracle_file(oracles, "heavy").read_text())
    assert tuned_file["provenance"]["scenario"]["payload_fraction"] == 0.5
    assert all(lv < 10000 for lv in tuned_file["provenance"]["episode_seeds"])  # disjoint seeds
    assert tuned_file["provenance"]["episode_levels"] == [0]
    # Seeded with the tuned schedule: on its own training seeds it never scores below it.
    seeded = tuned_file["provenance"]["seeded_with"]
    assert seeded["tuned_file"] == "data/baselines/tuned_paper_scheduled.json"
    assert seeded["oracle_training_score"] >= seeded["tuned_training_score"]
    assert tuned_file["candidates"][1]["source"].startswith("tuned fixed schedule")
    weights = {k: v for k, v in tuned_file["env_config"].items() if k.startswith("w_")}
    assert tuned_file["provenance"]["objective"]["weights"] == weights  # the env's weights
    assert doc["oracle_objective"]["maximises"].startswith("mean episode return")
    assert doc["oracle_objective"]["weights"] == weights
    check = heavy["oracle_check"]
    assert check["seeded_with_tuned"] and check["status"] in (
        "better",
        "worse",
        "trades power for tracking",
    )
    assert (heavy["name"] in doc["oracle_worse_than_tuned"]) == check["worse_than_tuned"]
    assert (plots / "suite.png").is_file()
    # A rerun (of the heavy scenario alone, for time) finds its oracle cached: same key.
    mtime = oracle_file(oracles, "heavy").stat().st_mtime_ns
    suite.write_text(_TINY.replace('[[scenario]]\nname = "nominal"\n', ""))
    assert main(argv[:5]) == 0
    err = capsys.readouterr().err
    assert "oracle heavy: reusing" in err and "tuning" not in err
    assert oracle_file(oracles, "heavy").stat().st_mtime_ns == mtime


def test_certificate_violations_are_counted_where_there_is_a_certificate() -> None:
    """In a switching-certified set the episode counts decisions outside the certified boxes
    (none for a tuned schedule inside them); in a margin-only set there is nothing to count."""
    from toolkit.rl.controllers import tuned_controller
    from toolkit.rl.evaluate import base_env_config, run_episode

    for name, expect in (("tuned_paper_switching", 0), ("tuned_paper_scheduled", None)):
        c = tuned_controller("tuned", ROOT / "data" / "baselines" / f"{name}.json",
                             feedforward=None)  # fmt: skip
        r = run_episode(c, base_env_config([c], None), 0, 20000, 0.1)
        assert r.certificate_violations == expect, name
        assert r.scenario is not None and r.scenario["payload_fraction"] == 0.0
