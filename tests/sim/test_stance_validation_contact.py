"""Scoring the stance validation against the ``contact_mimo`` model (no simulation here).

:func:`toolkit.sim.stance_scoring.stance_rescore` takes the stored run
(``data/results/stance_validation.json``); scored with the default model it must give the
stored errors back exactly, and ``sacpid validate --stance --measured`` writes the new model's
comparison with the measurements' provenance.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from numpy.testing import assert_allclose

from toolkit.errors import ToolkitInputError
from toolkit.sim.stance_scoring import stance_rescore
from toolkit.sim.stance_validation import StanceConfig

STORED = Path(__file__).resolve().parents[2] / "data" / "results" / "stance_validation.json"


@pytest.fixture(scope="module")
def stored() -> dict:
    return json.loads(STORED.read_text())


def test_default_rescore_reproduces_the_stored_errors(solo12, stored) -> None:
    rows = stance_rescore(solo12, stored)["rows"]
    assert len(rows) == len(stored["rows"]) == 27
    for new, old in zip(rows, stored["rows"], strict=True):
        assert_allclose(new["predicted"], old["predicted"], rtol=1e-9)
        assert new["within_target"] == old["within_target"]
        assert "stance_model" not in new and "predicted_dead_load" not in new


def test_contact_model_scores_the_stored_measurements(solo12, stored) -> None:
    cfg = StanceConfig(stance_model="contact_mimo")
    rows = stance_rescore(solo12, stored, cfg)["rows"]
    assert sum(r["within_target"] for r in rows) == 9  # the dead-load model: 4
    by = {(r["group"], r["payload"], r["onset"]): r for r in rows}
    haa = by[("HAA", 0.0, "kp_low")]
    assert haa["stance_model"] == "contact_mimo"
    assert_allclose(haa["predicted_dead_load"], 1.18560, rtol=1e-4)
    assert_allclose(haa["rel_error"], haa["measured"] / haa["predicted"] - 1, rtol=1e-12)
    assert haa["measured"] == stored["rows"][0]["measured"]
    # The Kd ceiling at 0 and 25%: within 31% and now below PyBullet's (the safe side).
    for g in ("HAA", "HFE", "KFE"):
        for f in (0.0, 0.25):
            assert 0 <= by[(g, f, "kd_high")]["rel_error"] <= 0.31


def test_rescore_refuses_rows_it_cannot_score(solo12) -> None:
    with pytest.raises(ToolkitInputError, match="no rows"):
        stance_rescore(solo12, {"rows": []})
    with pytest.raises(ToolkitInputError, match="lacks"):
        stance_rescore(solo12, {"rows": [{"group": "HAA"}]})
    with pytest.raises(ToolkitInputError, match="unknown onset"):
        stance_rescore(solo12, {"rows": [{"group": "HAA", "payload": 0.0, "onset": "kp_mid",
                                          "measured": 1.0}]})  # fmt: skip
    with pytest.raises(ToolkitInputError, match="stance_model"):
        StanceConfig(stance_model="springs")
    assert "stance_model" not in StanceConfig().as_dict()  # the default run's format is kept
    assert StanceConfig(stance_model="contact_mimo").as_dict()["stance_model"] == "contact_mimo"


def test_cli_measured_writes_the_contact_comparison(stored, tmp_path: Path, run_cli) -> None:
    # HAA's three rows with no payload (one model build, not nine): the file keeps its format.
    src, out = tmp_path / "m.json", tmp_path / "c.json"
    src.write_text(json.dumps({**stored, "rows": stored["rows"][:3]}))
    status, text, err = run_cli(["validate", "--stance", "--stance-model", "contact_mimo",
                              "--measured", str(src), "--out", str(out), "--json"])  # fmt: skip
    assert status == 0, err
    doc = json.loads(out.read_text())
    prov = doc["provenance"]
    assert prov["config"]["stance_model"] == "contact_mimo" and "--measured" in prov["command"]
    assert prov["measured"]["file"] == str(src)
    assert prov["measured"]["provenance"]["command"].startswith("sacpid validate --stance")
    assert [r["within_target"] for r in doc["rows"]] == [True, False, False]  # HAA at 0%
    assert (tmp_path / "c.png").stat().st_size > 0
    assert math.isclose(json.loads(text)["rows"][0]["predicted"], doc["rows"][0]["predicted"])


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["--stance-model", "contact_mimo"], "--stance-model needs --stance"),
        (["--measured", "{stored}"], "--measured needs --stance"),
        (["--stance", "--measured", "{stored}", "--payload", "0"], "do not apply"),
        (["--stance", "--measured", "{tmp}/none.json"], "cannot read"),
        (["--stance", "--measured", "{tmp}/bad.json"], "no rows"),
        (["--stance", "--stance-model", "springs"], "invalid choice"),
    ],
)
def test_cli_bad_options_exit_2_in_one_line(argv, fragment, tmp_path: Path, run_cli) -> None:
    (tmp_path / "bad.json").write_text('{"rows": 3}\n')
    argv = [a.format(tmp=tmp_path, stored=STORED) for a in argv]
    status, _, err = run_cli(["validate", *argv, "--out", str(tmp_path / "v.json")])
    lines = err.strip().splitlines()
    assert status == 2 and len(lines) == 1, err
    assert fragment.lower() in lines[0].lower(), lines[0]
    assert not (tmp_path / "v.json").exists()


def test_cli_refuses_to_overwrite_the_measurements(tmp_path: Path, run_cli) -> None:
    src = tmp_path / "m.json"
    src.write_text(STORED.read_text())
    status, _, err = run_cli(["validate", "--stance", "--measured", str(src), "--out", str(src)])
    assert status == 2 and "--out must differ" in err
    assert src.read_text() == STORED.read_text()
