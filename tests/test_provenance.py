"""Every shipped artefact says where it came from, and what it says is true.

One test per file of ``data/policies``, ``data/baselines`` and ``data/results``: each records
its command (or, for a policy, its training config), the toolkit version and date, and the
hashes and files it claims; these are checked against the files they name (gain-set SHA-256
against ``data/gainsets``, training hyper-parameters against ``configs/``, the policies and
tuned baselines a result used against their own metadata).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import json
import shlex
from pathlib import Path

import pytest

from toolkit.rl.config import ALGOS, config_from_dict, config_hash, load_config

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / "data"
#: The metadata of every shipped policy (``NAME/NAME.json`` of its bundle; the manifests are
#: checked by tests/deploy/test_ship.py).
POLICIES = sorted(
    p
    for p in (DATA / "policies").rglob("*.json")
    # picked_*.json: the manifests of `sacpid sweep --ship` (checked in tests/rl/test_sweep.py)
    if p.name != "manifest.json" and not p.name.startswith("picked_")
)
BASELINES = sorted((DATA / "baselines").glob("*.json"))
RESULTS = sorted((DATA / "results").glob("*.json"))
TRAIN_CONFIGS = sorted((REPO / "configs").glob("sac_*.toml"))


@functools.cache
def _sweep_trial_hashes() -> list[str]:
    """The training config hash of every trial of every sweep file of configs/."""
    from toolkit.rl.sweep import load_sweep

    with contextlib.chdir(REPO):  # a sweep names its base config relative to the repository
        specs = [load_sweep(p) for p in sorted((REPO / "configs").glob("sweep_*.toml"))]
    return [config_hash(t.config) for spec in specs for t in spec.trials()]


def _rel(p: Path) -> str:
    return str(p.relative_to(REPO))


def _sha256(path: str) -> str:
    return hashlib.sha256((REPO / path).read_bytes()).hexdigest()


def _argv(command: str) -> tuple[str, dict[str, list[str]]]:
    """``"sacpid evaluate --policy a --policy b --json f"`` -> ``("evaluate", {"--policy":
    ["a", "b"], "--json": ["f"]})`` (a flag without a value maps to ``[]``)."""
    words = shlex.split(command)
    assert words[0] == "sacpid", command
    opts: dict[str, list[str]] = {}
    flag = None
    for w in words[2:]:
        if w.startswith("--"):
            flag = w
            opts.setdefault(flag, [])
        else:
            assert flag is not None, command
            opts[flag].append(w)
    return words[1], opts


def _policy_meta(path: str) -> dict:
    """The metadata of a policy path a result recorded (``X.zip``, converted to ``X/``)."""
    from toolkit.rl.result_plots import metadata_path

    return json.loads(metadata_path(REPO / path).read_text())


def test_every_shipped_file_is_covered():
    assert len(POLICIES) >= 40 and len(BASELINES) >= 5 and len(RESULTS) >= 20


def _pinned() -> dict[str, str]:
    """``{normalised name: version}`` of each ``name==version`` line of constraints.txt."""
    out = {}
    for line in (REPO / "constraints.txt").read_text().splitlines():
        name, eq, version = line.split("#")[0].strip().partition("==")
        if eq:
            out[name.strip().lower().replace("_", "-")] = version.strip()
    return out


def test_each_dependency_a_provenance_records_is_pinned_and_reported_as_installed():
    """What a new result records as its libraries' versions is what ran, and every one of them
    is pinned by the install (constraints.txt), so a fresh install reproduces them."""
    from importlib import metadata

    from toolkit._provenance import DEPENDENCIES, dependency_versions

    pinned = _pinned()
    assert set(DEPENDENCIES) <= set(pinned), set(DEPENDENCIES) - set(pinned)
    versions = dependency_versions()
    assert list(versions) == list(DEPENDENCIES)
    for name, have in versions.items():
        assert have == metadata.version(name), name
        # torch's wheel is 2.13.0+cpu: its local label is the CPU build that ==2.13.0 took
        assert have is not None and have.split("+")[0] == pinned[name], name


@pytest.mark.parametrize("meta_path", POLICIES, ids=_rel)
def test_policy_provenance(meta_path: Path):
    meta = json.loads(meta_path.read_text())
    # Shipped as an ONNX actor bundle beside its training curve (the zip it came from is the
    # one the manifest names, by SHA-256).
    assert meta_path.parent.name == meta_path.stem
    manifest = json.loads((meta_path.parent / "manifest.json").read_text())
    assert manifest["metadata"] == meta_path.name and manifest["policy"]["sha256"]
    assert meta_path.with_suffix(".csv").is_file()  # its training curve
    assert meta["algo"] in ALGOS
    # The one run killed when the certified set landed (sac_wide seed 0, exported from its
    # last checkpoint) records no version or training config, and says so in a note.
    assert meta["date"] and (meta.get("version") or "note" in meta)
    assert meta["gain_violations"] == 0  # the claim: the guard never saw a gain outside
    assert meta["setting"]["feedforward"] == meta["env_config"]["feedforward"]
    gs = meta["gain_set"]
    if gs["certified"]:
        # The gain set it trained in is the shipped file, byte for byte.
        assert gs["path"].startswith("data/gainsets/")
        assert gs["sha256"] == _sha256(gs["path"])
        assert meta["env_config"]["gain_set"] == gs["path"]
    else:  # the exploratory provisional-box runs
        assert gs["path"] is None and gs["sha256"] is None
        assert meta["env_config"]["gain_set"] in (None, "provisional")
    if "train_config" not in meta:  # only the run killed before the config was recorded
        assert "note" in meta and not gs["certified"]
        return
    train = config_from_dict(meta["train_config"])
    assert (train.algo, train.steps, train.seed) == (meta["algo"], meta["steps"], meta["seed"])
    # Its hyper-parameters are those of a shipped config (algo, seed and env overrides are the
    # command line's: --algo, --seed, --feedforward, --env-override).
    hashes = []
    for path in TRAIN_CONFIGS:
        cfg = load_config(path)
        cfg = dataclasses.replace(
            cfg, algo=train.algo, seed=train.seed,
            env=dataclasses.replace(cfg.env, overrides=train.env.overrides),
        )  # fmt: skip
        hashes.append(config_hash(cfg))
    # Or it is a trial of a sweep (configs/sweep_*.toml: the base config, a grid point, a seed),
    # shipped by `sacpid sweep --ship`.
    hashes += _sweep_trial_hashes()
    assert config_hash(train) in hashes, "trained with hyper-parameters of no config in configs/"
    # The env overrides it trained with are in the env config it recorded.
    for key, value in train.env.overrides.items():
        # "none" and "provisional" are the TOML spellings of null.
        want = None if value in ("none", "provisional") else value
        have = meta["env_config"][key]
        assert have == (list(want) if isinstance(want, tuple) else want), key


@pytest.mark.parametrize("path", BASELINES, ids=_rel)
def test_tuned_baseline_provenance(path: Path):
    from toolkit.rl.controllers import tuned_controller

    doc = json.loads(path.read_text())
    prov = doc["provenance"]
    cmd, opts = _argv(prov["command"])
    assert cmd == "tune" and opts["--out"] == [_rel(path)]
    assert prov["version"] and prov["commit"] and prov["date"]
    assert (REPO / opts["--config"][0]).is_file()
    assert int(opts["--seed"][0]) == prov["seed"]
    assert ("--feedforward" in opts) == (doc["env_config"]["feedforward"] == "static")
    assert (REPO / doc["env_config"]["gain_set"]).is_file()
    # Its gains still lie inside the gain set it names (the loader refuses them otherwise).
    c = tuned_controller("tuned", path, feedforward=doc["env_config"]["feedforward"])
    assert [list(r) for r in c.initial_gains] == doc["gains"]


def _check_policies_used(prov: dict, opts: dict[str, list[str]]) -> None:
    """The policies a result names are the shipped files, as their metadata describes them."""
    used = {spec.rpartition("=")[2] for spec in opts.get("--policy", [])}
    assert {p["path"] for p in prov["policies"].values()} == used
    for label, p in prov["policies"].items():
        meta = _policy_meta(p["path"])
        name = label.rpartition("/")[0]
        assert f"{name}={p['path']}" in opts["--policy"] or name == meta["algo"], label
        assert label.endswith(f"/seed{meta['seed']}")
        assert (p["algo"], p["train_steps"], p["train_seed"]) == (
            meta["algo"], meta["steps"], meta["seed"],
        )  # fmt: skip
        if "trained" in p:
            assert p["trained"] == meta["date"]


def _check_suite_provenance(path: Path, doc: dict, opts: dict[str, list[str]]) -> None:
    """A suite result: its file, seeds, scenarios and controllers are those of its command."""
    from toolkit.rl.suite import load_suite

    prov = doc["provenance"]
    assert opts["--json"] == [_rel(path)] and prov["suite"] == opts["--suite"][0]
    suite = load_suite(REPO / prov["suite"])
    assert prov["config"]["episodes"] == suite.episodes and prov["config"]["tuned"] == suite.tuned
    assert prov["eval_seeds"] == [suite.seed, suite.seed + suite.episodes - 1]
    assert suite.seed >= 10_000  # held out from training and from the oracles' tuning
    assert [s["name"] for s in doc["scenarios"]] == [n for n, _ in suite.scenarios]
    assert prov["policies"] == opts.get("--policy", [])
    names = {"hand", "nominal", "tuned"} | {p.partition("=")[0] for p in prov["policies"]}
    names |= set() if "--no-oracle" in opts else {"oracle"}
    for spec in prov["policies"]:
        assert (REPO / spec.partition("=")[2]).exists(), spec
    for s in doc["scenarios"]:
        assert set(s["controllers"]) == names, s["name"]
        for row in s["controllers"].values():
            assert len(row["per_episode"]["seeds"]) == suite.episodes
    if "--plots" in opts:
        assert (REPO / opts["--plots"][0] / "suite.png").is_file()


@pytest.mark.parametrize("path", RESULTS, ids=_rel)
def test_result_provenance(path: Path):
    doc = json.loads(path.read_text())
    prov = doc["provenance"]
    cmd, opts = _argv(prov["command"])
    assert prov.get("version", prov.get("toolkit_version")) and prov["date"]
    if cmd == "evaluate" and "--suite" in opts:
        _check_suite_provenance(path, doc, opts)
    elif cmd == "sweep":
        from toolkit.rl.sweep_config import load_sweep

        spec = load_sweep(REPO / opts["--config"][0])
        assert opts.get("--results", [f"data/results/sweep_{spec.name}.json"]) == [_rel(path)]
        assert prov["sweep_config"] == opts["--config"][0]
        assert prov["sweep_sha256"] == spec.sha256(), "sweep file changed since the run"
        assert prov["eval_seeds"][0] >= 10_000 and not doc["missing"]
    elif cmd == "evaluate":
        assert opts["--json"] == [_rel(path)]
        assert prov["episodes_per_terrain"] == int(opts["--episodes"][0])
        seed = int(opts["--seed"][0])
        assert prov["eval_seeds"] == [seed, seed + prov["episodes_per_terrain"] - 1]
        assert seed >= 10_000  # held out from training
        assert prov["setting"]["feedforward"] == ("static" if "--feedforward" in opts else None)
        _check_policies_used(prov, opts)
        baselines = opts["--baselines"][0].split(",")
        names = {b.partition("=")[0] for b in baselines}
        names |= {lb.rpartition("/")[0] for lb in prov["policies"]}
        assert set(doc["controllers"]) == names
        for name, tuned in prov.get("tuned_baselines", {}).items():
            assert f"{name}={tuned['path']}" in baselines
            base = json.loads((REPO / tuned["path"]).read_text())
            assert tuned["gains"] == base["gains"]
            assert tuned["gain_set"] == base["env_config"]["gain_set"]
        for plot in prov.get("plots", []):
            assert (REPO / plot).is_file(), plot
    elif cmd == "curves":
        assert opts["--json"] == [_rel(path)] and (REPO / opts["--plot"][0]).is_file()
        _check_policies_used(prov, opts)
    elif cmd == "simulate":
        assert opts["--baseline"] == [_rel(path)]
    elif cmd == "validate":
        assert opts["--out"] == [_rel(path)]
    elif cmd == "falsify":
        assert opts["--json"] == [_rel(path)] and (REPO / opts["--plot"][0]).is_file()
        gs = prov["gain_set"]
        assert gs["path"] == opts["--gainset"][0]
        # The set it falsified is the one shipped now (a re-certified set needs a rerun).
        assert gs["sha256"] == _sha256(gs["path"]), "gain set changed since the run"
        assert prov["seed"] == int(opts["--seed"][0])
    else:
        pytest.fail(f"{_rel(path)}: unknown command {cmd!r}")
