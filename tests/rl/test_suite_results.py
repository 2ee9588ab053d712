"""The committed suite results reproduce: ``sacpid evaluate --suite`` rerun from a file's own
provenance gives the file's numbers (issue 17: "reproduces the shipped suite table for a
shipped policy").

A rerun of one held-out episode per result, the first seed of one scenario (with pushes and
the start-pose noise: most of the scenario machinery), for the shipped policy and the tuned
fixed schedule, compared with that episode's stored values (``per_episode``).
"""

from __future__ import annotations

import contextlib
import json
from pathlib import Path

import pytest
from numpy.testing import assert_allclose

from toolkit.cli import main

ROOT = Path(__file__).resolve().parents[2]
SUITES = sorted((ROOT / "data" / "results").glob("suite_*.json"))
#: The scenario rerun (the first of these the file has).
RERUN = ("push15", "payload50", "nominal")
KEYS = ("avg_mech_power_w", "tracking_rmse_rad")


def _toml_value(v: object) -> str:
    return json.dumps(v) if not isinstance(v, bool) else str(v).lower()


def test_a_suite_result_is_committed_for_each_full_budget_sweep_that_shipped() -> None:
    shipped = sorted((ROOT / "data" / "policies").glob("picked_full_*.json"))
    names = {p.stem.removeprefix("picked_full_") for p in shipped}
    have = {p.stem.removeprefix("suite_") for p in SUITES}
    # picked_full_NAME.json -> suite_SETTING.json: SAC's suites are named by setting; another
    # learner's carry its name (`suite_td3_paper.json` beside SAC's `suite_paper.json`).
    settings = {"sac_paper": "paper", "sac_ff": "ff", "td3_paper": "td3_paper",
                "ddpg_paper": "ddpg_paper"}  # fmt: skip
    # Shipped with its suite not run yet, and said so in data/results/README.md (follow-up 13).
    # An entry must go when its suite file is committed (checked below), so it cannot linger.
    pending = {"ddpg_paper"}
    assert not {settings[n] for n in pending} & have, "suite committed: drop it from pending"
    assert {settings[n] for n in names - pending if n in settings} <= have


@pytest.mark.parametrize("path", SUITES, ids=[p.stem for p in SUITES])
def test_the_shipped_policys_first_episode_reruns_to_the_file(path: Path, tmp_path) -> None:
    doc = json.loads(path.read_text())
    prov, cfg = doc["provenance"], doc["provenance"]["config"]
    shipped = [s.split("=", 1) for s in prov["policies"] if s.startswith("shipped=")]
    assert shipped, f"{path.name} has no shipped policy"
    scenarios = {s["name"]: s for s in prov["scenarios"]}
    name = next(n for n in RERUN if n in scenarios)
    fields = {k: v for k, v in scenarios[name].items() if k != "name"}
    suite = tmp_path / "suite.toml"
    suite.write_text(
        f"[suite]\nepisodes = 1\nseconds = {cfg['seconds']}\nseed = {prov['eval_seeds'][0]}\n"
        f"feedforward = {_toml_value(cfg['feedforward'])}\ntuned = {json.dumps(cfg['tuned'])}\n"
        f'[[scenario]]\nname = "{name}"\n'
        + "".join(f"{k} = {_toml_value(v)}\n" for k, v in fields.items())
    )
    out = tmp_path / "rerun.json"
    argv = ["evaluate", "--suite", str(suite), "--no-oracle", "--quiet", "--json", str(out),
            "--policy", f"shipped={shipped[0][1]}"]  # fmt: skip
    with contextlib.chdir(ROOT):
        assert main(argv) == 0
    rerun = json.loads(out.read_text())["scenarios"][0]["controllers"]
    stored = next(s for s in doc["scenarios"] if s["name"] == name)["controllers"]
    for controller in ("shipped", "tuned"):
        new, old = rerun[controller]["per_episode"], stored[controller]["per_episode"]
        assert new["seeds"] == old["seeds"][:1]
        for key in KEYS:  # the same simulation, seed and actor: the same floats, nearly
            assert_allclose(new[key], old[key][:1], rtol=1e-6, err_msg=f"{controller} {key}")
    assert rerun["shipped"]["falls"] <= stored["shipped"]["falls"]


#: Suites whose oracle files are not committed yet (none now). An entry must go when its
#: folder is committed (checked below), so it cannot linger.
ORACLES_PENDING: set[str] = set()


def _committed_oracle(row: dict) -> Path:
    stored = Path(row["oracle_file"])  # where the run cached it: runs/<dir>/oracle_X.json
    return ROOT / "data" / "baselines" / stored.parent.name / stored.name


@pytest.mark.parametrize("path", SUITES, ids=[p.stem for p in SUITES])
def test_each_suite_oracle_is_committed_as_the_file_it_scored(path: Path) -> None:
    """The oracle of every scenario (its tuned gains) is in ``data/baselines/<oracle dir>/``:
    the same search result (score) that the suite file reports, so that a reader can see the
    gains and ``--oracle-dir data/baselines/...`` reruns the suite without retuning them."""
    doc = json.loads(path.read_text())
    rows = [s for s in doc["scenarios"] if s.get("oracle_file")]
    assert rows, f"{path.name} has no oracle"
    if path.stem in ORACLES_PENDING:
        folder = _committed_oracle(rows[0]).parent
        assert not folder.is_dir(), f"{folder} is committed: drop {path.stem} from pending"
        return
    for row in rows:
        committed = _committed_oracle(row)
        assert committed.is_file(), f"{path.name}: {row['name']}'s oracle is not committed"
        oracle = json.loads(committed.read_text())
        assert oracle["provenance"]["suite"] == row["name"]
        # The same search, the same score: to 1e-14 on flat ground, to ~1e-6 on rough terrain
        # for suite_paper, whose oracles are a retune (their cache was lost with runs/).
        assert_allclose(oracle["score"], row["oracle_check"]["training_score"], rtol=1e-5)
