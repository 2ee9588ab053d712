"""Shipped policies as ONNX actor bundles: ``sacpid export --ship``, and evaluation from them.

Real parts throughout: an SB3 zip (the shipped actor's weights in SB3, ``conftest.sb3_zip``),
PyBullet episodes, onnxruntime.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from tests.deploy.conftest import GAIN_SET, POLICY, POLICY_META, ROOT, export
from toolkit.cli import main
from toolkit.deploy.policy import load_policy_manifest, policy_source
from toolkit.errors import ToolkitInputError

SHIPPED = sorted((ROOT / "data" / "policies").rglob("manifest.json"))


def test_data_policies_ships_small_onnx_bundles_and_no_zip() -> None:
    """Every shipped policy is a bundle whose actor is small and was checked against its zip;
    no model zip is left (resuming uses the git-ignored run folders)."""
    assert len(SHIPPED) >= 54  # 54 converted from the zips, then the runs shipped since
    assert not list((ROOT / "data" / "policies").rglob("*.zip"))
    total = 0
    for manifest in SHIPPED:
        root = manifest.parent
        m = load_policy_manifest(root)  # every file's SHA-256 checked
        assert sorted(p.name for p in root.iterdir()) == sorted(
            ["actor.onnx", "manifest.json", f"{root.name}.json", f"{root.name}.csv"]
        )
        assert (root / "actor.onnx").stat().st_size < 200_000
        par = m["parity"]
        assert par["observations"] >= 100 and par["max_abs_error"] <= 1e-5
        assert par["max_abs_action"] > 0.1  # a policy that acts: not a comparison of zeros
        # Converted from the zip that lay here, or shipped from a training run's folder.
        source = m["policy"]["source"]
        assert source == f"{root.relative_to(ROOT)}.zip" or (
            source.startswith("runs/") and source.endswith("/policy.zip")
        ), source
        assert m["provenance"]["command"].startswith("sacpid export --ship --policy")
        total += sum(p.stat().st_size for p in root.iterdir())
    # About 130 kB a policy (62 MB of zips for the first 54): no more megabytes per policy.
    assert total < 160_000 * len(SHIPPED)


@pytest.mark.parametrize("manifest", SHIPPED[:1] + SHIPPED[-1:], ids=lambda p: p.parent.name)
def test_a_shipped_bundle_evaluates_like_a_zip(manifest: Path) -> None:
    """``load_policy`` takes a bundle's metadata from its ``NAME.json`` (the zip's sidecar):
    the same setting, env config and seed, and the same refusal of the other setting."""
    from toolkit.rl.controllers import controller_env_config, load_policy

    root = manifest.parent
    meta = json.loads((root / f"{root.name}.json").read_text())
    ff = meta["setting"]["feedforward"]
    c = load_policy(f"x={root}", feedforward=ff)
    assert c.is_policy and c.onnx_path == root / "actor.onnx" and c.meta == meta
    assert c.label == f"x/seed{meta['seed']}"
    assert controller_env_config(c).gain_set == meta["env_config"]["gain_set"]
    with pytest.raises(ToolkitInputError, match="refusing to evaluate it"):
        load_policy(str(root), feedforward=None if ff else "static")


def test_onnx_controller_matches_the_zip_predict_in_an_episode(sb3_zip: Path) -> None:
    """The evaluation's ONNX model gives the zip's deterministic actions within 1e-5 on the
    observations of a real episode, and the episode's metrics agree."""
    from toolkit.rl.controllers import controller_env_config, load_policy
    from toolkit.rl.evaluate import _model, run_episode

    zip_c = load_policy(f"sac={sb3_zip}", feedforward=None)
    onnx_c = load_policy(f"sac={POLICY}", feedforward=None)
    assert zip_c.meta == onnx_c.meta and zip_c.onnx_path is None
    zip_m, onnx_m = _model(zip_c), _model(onnx_c)
    base = controller_env_config(zip_c)
    r_zip = run_episode(zip_c, base, 1, 10_000, 0.4, trace=True)
    r_onnx = run_episode(onnx_c, base, 1, 10_000, 0.4, trace=True)
    assert r_zip.trace is not None and r_onnx.trace is not None
    obs = np.random.default_rng(0).uniform(-2, 2, (16, 61)).astype(np.float32)
    want = np.stack([zip_m.predict(o, deterministic=True)[0] for o in obs])
    got = np.stack([onnx_m.predict(o, deterministic=True)[0] for o in obs])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-5)
    # Each decision moves a gain by its action times 20% of its box width (Ki's is about 60):
    # float32 action differences of ~1e-6 accumulate to ~1e-5 of the gains in 20 decisions.
    np.testing.assert_allclose(r_onnx.trace["gains"], r_zip.trace["gains"], rtol=1e-5, atol=1e-4)
    for k in ("avg_mech_power_w", "tracking_rmse_rad", "distance_m"):
        assert r_onnx.metrics[k] == pytest.approx(r_zip.metrics[k], rel=1e-4, abs=1e-9), k


def test_ship_writes_the_bundle_and_checks_parity(sb3_zip: Path, tmp_path: Path, capsys) -> None:
    """``sacpid export --ship``: four files, the sidecar and curve byte for byte, the actor
    that the repository ships for these weights, and the recorded parity with the zip."""
    out = tmp_path / "sac_x"
    assert main(["export", "--ship", "--policy", str(sb3_zip), "--out", str(out)]) == 0
    assert "max |error|" in capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == [
        "actor.onnx", "manifest.json", "sac_x.csv", "sac_x.json",
    ]  # fmt: skip
    assert (out / "sac_x.json").read_bytes() == POLICY_META.read_bytes()
    assert (out / "sac_x.csv").read_bytes() == (POLICY / "sac_paper.csv").read_bytes()
    # The same weights give the same graph, byte for byte, as the shipped conversion.
    assert (out / "actor.onnx").read_bytes() == (POLICY / "actor.onnx").read_bytes()
    m = load_policy_manifest(out)
    assert m["parity"]["max_abs_error"] <= 1e-5 and m["parity"]["observations"] == 100
    assert m["policy"]["bytes"] > 5 * m["actor"]["bytes"]
    # The bundle, its manifest and its actor all name the policy.
    for p in (out, out / "manifest.json", out / "actor.onnx"):
        assert policy_source(p).path == out and policy_source(p).kind == "bundle"


def test_ship_refusals(sb3_zip: Path, tmp_path: Path, capsys) -> None:
    def refused(argv: list[str]) -> str:
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith("sacpid: error: ") and err.count("\n") == 1
        return err

    out = tmp_path / "b"
    argv = ["export", "--ship", "--policy", str(sb3_zip), "--out", str(out)]
    assert "drop --gainset" in refused([*argv, "--gainset", str(GAIN_SET)])
    assert "--gainset is required" in refused(["export", "--policy", str(POLICY), "--out", "x"])
    lone = tmp_path / "lone" / "p.zip"
    lone.parent.mkdir()
    shutil.copyfile(sb3_zip, lone)
    shutil.copyfile(sb3_zip.with_suffix(".json"), lone.with_suffix(".json"))
    assert "has no training curve" in refused(["export", "--ship", "--policy", str(lone),
                                               "--out", str(out)])  # fmt: skip
    lone.with_suffix(".json").unlink()
    assert "has no metadata file" in refused(["export", "--ship", "--policy", str(lone),
                                              "--out", str(out)])  # fmt: skip
    assert not out.exists()


def test_a_tampered_bundle_and_a_converted_zip_path(tmp_path: Path) -> None:
    """An edited ``NAME.json`` is refused (its hash); a ``X.zip`` path that is gone reads its
    bundle ``X/``, so the commands recorded in ``data/results`` still run."""
    from toolkit.rl.controllers import load_policy

    bad = tmp_path / "sac_paper"
    shutil.copytree(POLICY, bad)
    text = (bad / "sac_paper.json").read_text()
    (bad / "sac_paper.json").write_text(text.replace('"feedforward": null', '"feedforward": 1', 1))
    with pytest.raises(ToolkitInputError, match=r"sac_paper\.json does not match"):
        load_policy(str(bad), feedforward=None)
    c = load_policy("sac=data/policies/sac_paper.zip", feedforward=None)
    assert c.policy_path == Path("data/policies/sac_paper") and c.onnx_path is not None
    with pytest.raises(ToolkitInputError, match="policy not found"):
        load_policy(str(tmp_path / "gone.zip"), feedforward=None)  # no bundle gone/ either
    (tmp_path / "empty").mkdir()
    with pytest.raises(ToolkitInputError, match="no bundle"):
        load_policy(str(tmp_path / "empty"), feedforward=None)


def test_a_deploy_bundle_evaluates_with_its_recorded_metadata(paper_bundle: Path) -> None:
    """A folder of ``sacpid export`` is a policy too: the algo, seed, setting and env config
    its manifest records, in its own certified gain-set copy."""
    from toolkit.rl.controllers import controller_env_config, load_policy

    meta = json.loads(POLICY_META.read_text())
    c = load_policy(f"sac={paper_bundle / 'manifest.json'}", feedforward=None)
    assert c.policy_path == paper_bundle and c.onnx_path == paper_bundle / "actor.onnx"
    assert (c.meta["algo"], c.meta["seed"], c.meta["setting"]) == (
        meta["algo"], meta["seed"], meta["setting"],
    )  # fmt: skip
    cfg = controller_env_config(c)
    assert cfg.gain_set == str(paper_bundle / "gainset.json")
    assert c.meta["gain_set"]["sha256"] == meta["gain_set"]["sha256"]
    assert {k: v for k, v in c.meta["env_config"].items() if k != "gain_set"} == {
        k: v for k, v in meta["env_config"].items() if k != "gain_set"
    }
    with pytest.raises(ToolkitInputError, match="refusing to evaluate it"):
        load_policy(str(paper_bundle), feedforward="static")
    other = export(POLICY, GAIN_SET, paper_bundle.parent / "again")
    assert (other / "actor.onnx").read_bytes() == (paper_bundle / "actor.onnx").read_bytes()
