"""Legacy gain sets apply only when acknowledged, and the acknowledged use says so (issue 14).

A legacy set (schema 1: margins for fixed gains only, no switching certificate) is kept for the
policies trained in it. The refusals (exit 2, one line, nothing written) are in
``test_hostile.py``; here, the acknowledged uses: a notice on stderr, once, and
``"legacy_gain_set": true`` in what the command writes. Real files, short runs.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

import toolkit.certify.gainset as gainset_module
from toolkit.cli import main

ROOT = Path(__file__).resolve().parents[2]
LEGACY = "data/gainsets/solo12_scheduled.json"


@pytest.fixture(autouse=True)
def _fresh(monkeypatch: pytest.MonkeyPatch) -> None:
    """At the repository root, with no legacy notice given yet in this process."""
    monkeypatch.chdir(ROOT)
    monkeypatch.setattr(gainset_module, "_LEGACY_NOTED", set())


def test_check_legacy_refuses_then_notes_once(capsys: pytest.CaptureFixture[str]) -> None:
    from toolkit.certify.gainset import check_legacy, load_gain_set

    legacy = load_gain_set(LEGACY, verify=False)
    assert (
        legacy.legacy
        and not load_gain_set("data/gainsets/solo12_scheduled_switching.json", verify=False).legacy
    )
    with pytest.raises(gainset_module.ToolkitInputError) as info:
        check_legacy(legacy, LEGACY, acknowledged=False)
    message = str(info.value)
    assert "\n" not in message and LEGACY in message and "--legacy-gain-set" in message
    assert capsys.readouterr().err == ""  # a refusal prints nothing itself
    assert check_legacy(legacy, LEGACY, acknowledged=True, command="sacpid x")
    assert check_legacy(legacy, LEGACY, acknowledged=True, command="sacpid x")
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sacpid x: notice:") and LEGACY in err[0]


def test_simulate_acknowledged_legacy_set_is_noted_and_recorded(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "baseline.json"
    argv = ["simulate", "--baseline", str(out), "--baseline-seeds", "0", "--seconds", "0.2",
            "--gainset", LEGACY, "--legacy-gain-set", "--json"]  # fmt: skip
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert err.count("is a legacy gain set") == 1, err
    prov = json.loads(out.read_text())["provenance"]
    assert prov["legacy_gain_set"] is True and LEGACY in prov["nominal"]
    # The nominal gains run are the legacy file's (the same as the switching set's).
    nominal = json.loads((ROOT / LEGACY).read_text())["nominal"]["HAA"]
    assert prov["gains_per_joint"]["nominal"][0] == nominal


def test_training_config_acknowledgement_reaches_the_policy_metadata() -> None:
    """The shipped scheduled configs acknowledge their legacy set; the policy's env config
    (what ``policy.json`` stores) then records it, and the default config needs nothing."""
    from toolkit.commands._common import config_gain_set_check
    from toolkit.rl.config import load_config
    from toolkit.rl.training_setup import TrainingSetup

    shipped = load_config("configs/sac_solo12_scheduled.toml")
    assert shipped.env.overrides["legacy_gain_set"] is True
    assert config_gain_set_check("train", shipped.env) is True
    assert config_gain_set_check("train", load_config("configs/sac_solo12.toml").env) is False
    stored = TrainingSetup.build(shipped).env_config_json()
    assert stored is not None
    assert stored["gain_set"] == LEGACY and stored["legacy_gain_set"] is True
    off = dataclasses.replace(
        shipped.env, overrides={**shipped.env.overrides, "legacy_gain_set": False}
    )
    with pytest.raises(gainset_module.ToolkitInputError, match="legacy gain set"):
        TrainingSetup.build(dataclasses.replace(shipped, env=off))


def test_evaluate_takes_the_acknowledgement_from_the_metadata(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """The shipped policies and tuned schedules were made in the legacy set: their metadata
    (written before the flag existed) is the acknowledgement, said once and recorded."""
    from toolkit.commands.evaluate import _legacy_sets
    from toolkit.rl.controllers import controller_env_config, load_policy, tuned_controller

    policy = load_policy("sac=data/policies/sac_paper", feedforward=None)
    tuned = tuned_controller("tuned", "data/baselines/tuned_paper_scheduled.json", feedforward=None)
    switching = tuned_controller(
        "sw", "data/baselines/tuned_paper_switching.json", feedforward=None
    )
    assert controller_env_config(policy).legacy_gain_set is True
    assert _legacy_sets([policy, tuned, switching]) == [LEGACY]
    assert capsys.readouterr().err.count("is a legacy gain set") == 1
    assert _legacy_sets([switching]) == []
