"""``sacpid export``: the bundle, and its refusals (one line, exit 2, nothing written)."""

from __future__ import annotations

import json
import shutil
from importlib import metadata
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from tests.deploy.conftest import GAIN_SET, POLICY, POLICY_META, ROOT, export
from toolkit.cli import main
from toolkit.deploy import SafeGainScheduler, file_sha256, load_manifest
from toolkit.errors import ToolkitInputError


def test_bundle_holds_the_actor_the_certified_set_and_a_manifest(paper_bundle: Path) -> None:
    assert sorted(p.name for p in paper_bundle.iterdir()) == [
        "actor.onnx",
        "gainset.json",
        "manifest.json",
    ]
    assert (paper_bundle / "gainset.json").read_bytes() == GAIN_SET.read_bytes()
    m = load_manifest(paper_bundle)
    meta = json.loads(POLICY_META.read_text())
    # The trained zip's SHA-256, which the shipped bundle recorded when it was converted.
    shipped = json.loads((POLICY / "manifest.json").read_text())
    assert m["policy"]["sha256"] == shipped["policy"]["sha256"]
    assert m["policy"]["source"] == str(POLICY) and m["policy"]["metadata"] == str(POLICY_META)
    assert file_sha256(paper_bundle / "actor.onnx") == file_sha256(POLICY / "actor.onnx")
    assert m["gain_set"]["sha256"] == meta["gain_set"]["sha256"] == file_sha256(GAIN_SET)
    assert m["env_config"] == meta["env_config"] and m["setting"]["feedforward"] is None
    assert m["provenance"]["command"].startswith("sacpid export --policy")
    assert m["toolkit_version"] and m["provenance"]["seed"] == meta["seed"]
    assert m["versions"]["onnxruntime"] == metadata.version("onnxruntime")
    # The observation layout covers the vector once, in the env's order.
    obs = m["observation"]
    names = [p["name"] for p in obs["parts"]]
    assert names == ["q", "qdot", "tau", "power", "gait_phase", "base", "gains"]
    stops = [p["stop"] for p in obs["parts"]]
    assert [p["start"] for p in obs["parts"]] == [0, *stops[:-1]] and stops[-1] == obs["size"]
    assert obs["size"] == 61 and obs["clip"] == 10.0
    act = m["action"]
    assert act["size"] == 18 and act["mode"] == "delta" and act["max_delta_fraction"] == 0.2
    assert np.all(np.array(act["lower"]) <= np.array(act["initial"]))
    assert np.all(np.array(act["initial"]) <= np.array(act["upper"]))
    assert m["rates"] == {"decision_hz": 50.0, "joint_hz": 1000.0, "dt": 0.001,
                          "samples_per_decision": 20}  # fmt: skip
    ph = m["phase_schedule"]
    assert ph["period"] == 0.45 and ph["offsets"] == [0.0, 0.5, 0.5, 0.0]
    assert not ph["certificate_active"] and ph["min_samples"] is None  # a schema-1 set
    assert m["fallback"]["hold_decisions"] == 25


def _refused(capsys, argv: list[str], out: Path) -> str:
    before = sorted(out.parent.iterdir()) if out.parent.is_dir() else None
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("sacpid: error: ") and err.count("\n") == 1
    if before is not None:  # nothing half-written: no bundle, no temporary folder left
        assert sorted(out.parent.iterdir()) == before
    return err


def test_refuses_a_gain_set_the_policy_did_not_train_in(capsys, tmp_path: Path) -> None:
    out = tmp_path / "b"
    other = ROOT / "data/gainsets/solo12.json"
    argv = ["export", "--policy", str(POLICY), "--gainset", str(other), "--out", str(out)]
    assert "is not the one policy" in _refused(capsys, argv, out)
    assert not out.exists()


@pytest.mark.parametrize(
    ("policy", "gainset", "why"),
    [
        ("data/policies/no_such.zip", str(GAIN_SET), "policy not found"),
        (str(POLICY), "data/gainsets/no_such.json", "gain-set file not found"),
    ],
)
def test_refuses_missing_inputs(capsys, tmp_path: Path, policy: str, gainset: str, why: str):
    out = tmp_path / "b"
    argv = ["export", "--policy", policy, "--gainset", gainset, "--out", str(out)]
    assert why in _refused(capsys, argv, out)


def test_refuses_a_non_empty_output_folder_and_a_missing_parent(capsys, tmp_path: Path) -> None:
    out = tmp_path / "b"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    argv = ["export", "--policy", str(POLICY), "--gainset", str(GAIN_SET), "--out", str(out)]
    assert "not empty" in _refused(capsys, argv, out)
    assert [p.name for p in out.iterdir()] == ["keep.txt"]
    deep = tmp_path / "no" / "such" / "b"
    argv[-1] = str(deep)
    assert "does not exist" in _refused(capsys, argv, deep)


def _sbx_policy(tmp_path: Path, algo: str, sb3_model) -> Path:
    """An SBX model with the shipped policy's spaces (its initial weights are as good as any
    for parity), saved with the shipped metadata but ``backend = "sbx"``."""
    from toolkit.rl.algorithms import algorithm_class

    env = gym.make("Pendulum-v1")  # only to build the model; the spaces are replaced below
    env.observation_space, env.action_space = sb3_model.observation_space, sb3_model.action_space
    model = algorithm_class(algo, "sbx")(
        "MlpPolicy", env, seed=0, policy_kwargs={"net_arch": [64, 32]}
    )
    policy = tmp_path / f"sbx_{algo}.zip"
    model.save(str(policy))
    meta = json.loads(POLICY_META.read_text())
    policy.with_suffix(".json").write_text(json.dumps({**meta, "algo": algo, "backend": "sbx"}))
    return policy


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_sbx_actor_exports_and_matches_sbx_predict(tmp_path: Path, sb3_model, algo: str) -> None:
    """An SBX (flax) actor exports from its parameters: the ONNX action equals SBX's
    deterministic ``predict`` within 1e-5 on observations across the observation box."""
    from toolkit.deploy import SafeGainScheduler
    from toolkit.rl.algorithms import algorithm_class

    policy = _sbx_policy(tmp_path, algo, sb3_model)
    bundle = export(policy, GAIN_SET, tmp_path / "bundle")
    model = algorithm_class(algo, "sbx").load(str(policy), device="cpu")
    obs = np.random.default_rng(0).uniform(-3, 3, (32, sb3_model.observation_space.shape[0]))
    obs = obs.astype(np.float32)
    want, _ = model.predict(obs, deterministic=True)
    sched = SafeGainScheduler(bundle)
    got = np.stack([sched.act(o) for o in obs])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-5)
    assert np.ptp(want, axis=0).max() > 0.05  # the actions vary: not a vacuous comparison
    assert json.loads((bundle / "manifest.json").read_text())["policy"]["backend"] == "sbx"


def test_refuses_an_sbx_actor_that_is_not_an_mlp(capsys, tmp_path: Path, sb3_zip) -> None:
    policy = tmp_path / "sbx_policy.zip"
    shutil.copyfile(sb3_zip, policy)
    meta = json.loads(POLICY_META.read_text())
    policy.with_suffix(".json").write_text(json.dumps({**meta, "algo": "crossq", "backend": "sbx"}))
    out = tmp_path / "b"
    argv = ["export", "--policy", str(policy), "--gainset", str(GAIN_SET), "--out", str(out)]
    assert "SBX 'crossq' actors are not exported" in _refused(capsys, argv, out)


def test_runtime_refuses_a_tampered_bundle_and_bad_input(paper_bundle: Path, tmp_path) -> None:
    bad = tmp_path / "b"
    shutil.copytree(paper_bundle, bad)
    text = (bad / "gainset.json").read_text()
    (bad / "gainset.json").write_text(text.replace('"certified": true', '"certified": false'))
    with pytest.raises(ToolkitInputError, match=r"gainset\.json does not match"):
        SafeGainScheduler(bad)
    shutil.copyfile(paper_bundle / "gainset.json", bad / "gainset.json")
    manifest = json.loads((bad / "manifest.json").read_text())
    del manifest["fallback"]
    (bad / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ToolkitInputError, match=r"malformed manifest\.json \(KeyError: 'fallback'"):
        SafeGainScheduler(bad)
    sched = SafeGainScheduler(paper_bundle)
    with pytest.raises(ToolkitInputError, match="call reset"):
        sched.decide(np.zeros(61, np.float32))
    sched.reset()
    with pytest.raises(ToolkitInputError, match="observation must have 61 values, got 60"):
        sched.decide(np.zeros(60, np.float32))
    with pytest.raises(ToolkitInputError, match=r"sample must be in 0\.\.19"):
        sched.decide(np.zeros(61, np.float32)) is not None and sched.joint_gains(20)
    # NaN reads as 0 (as the env builds its observation): the same action.
    obs = np.full(61, 0.1, np.float32)
    nan = obs.copy()
    nan[3] = np.nan
    obs[3] = 0.0
    assert np.array_equal(sched.act(nan), sched.act(obs))
