"""Sweeps on a real local Ray: a two-trial sweep (2 seeds x 1 config), merged, then resumed.

The sweep runs once per module (Ray's start costs 10-20 s): the fixture runs it, records the
trials' checkpoint files, and runs the same command again, which must restore Tune's state and
re-run nothing. Bad sweep files are refused before Ray starts.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import re
from importlib import metadata
from pathlib import Path

import pytest

from tests.rl.conftest import TINY_SUITE
from toolkit.cli import main
from toolkit.rl.config import config_from_dict, config_hash

REPO = Path(__file__).resolve().parents[2]

#: Two hundred agent steps of SAC on 2 s Solo12 episodes, small nets (the tiny config of
#: conftest.py, shorter: each env reset costs about a second on a loaded machine).
BASE = """\
algo = "sac"
steps = 200
seed = 0
[learning]
learning_starts = 100
batch_size = 32
buffer_size = 2000
net_arch = [32, 32]
[checkpoint]
interval = 100
keep_last = 2
[curriculum]
window = 2
max_level = 1
[env]
max_episode_steps = 100
[env.overrides]
grouping = "joint_type"
"""

SWEEP = """\
base = "{base}"
seeds = [0, 1]
[grid]
algo = ["sac"]
[grid.env]
max_delta_fraction = [0.2]
[evaluation]
episodes = 1
seconds = 1.0
seed = 10000
terrain = "flat"
baselines = ["hand"]
"""


def _sacpid(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(argv)
    return status, out.getvalue(), err.getvalue()


def _files(run: Path) -> dict[str, tuple[int, int]]:
    """(mtime_ns, size) of every file a trial's training wrote that a re-run would rewrite."""
    out = {}
    for trial in sorted((run / "trials").iterdir()):
        for p in [*trial.glob("checkpoints/*/*"), trial / "policy.zip", trial / "evaluation.json"]:
            st = p.stat()
            out[str(p.relative_to(run))] = (st.st_mtime_ns, st.st_size)
    return out


@pytest.fixture(scope="module")
def sweep_runs(tmp_path_factory):
    """The sweep run twice with the same command: ``(paths, first, second, files before and
    after the second run)``."""
    tmp = tmp_path_factory.mktemp("sweep")
    base = tmp / "base.toml"
    base.write_text(BASE)
    cfg = tmp / "sweep_tiny.toml"
    cfg.write_text(SWEEP.format(base=base))
    run, results = tmp / "run", tmp / "results.json"
    argv = ["sweep", "--config", str(cfg), "--out", str(run), "--results", str(results)]
    argv += ["--cpus", "2"]
    with contextlib.chdir(REPO):
        first = _sacpid(argv)
        doc1 = json.loads(results.read_text())
        before = _files(run)
        second = _sacpid(argv)
    after = _files(run)
    doc2 = json.loads(results.read_text())
    paths = {"config": cfg, "run": run, "results": results, "base": base}
    return paths, (first, doc1), (second, doc2), before, after


def test_two_trial_sweep_merges_and_resumes_without_rerunning(sweep_runs) -> None:
    paths, (first, doc), (second, doc2), before, after = sweep_runs
    status, out, err = first
    assert status == 0, err
    assert doc["statuses"] == {"c0_seed0": "finished", "c0_seed1": "finished"}
    assert doc["missing"] == []
    assert set(doc["trials"]) == {"c0_seed0", "c0_seed1"}
    for tid, seed in (("c0_seed0", 0), ("c0_seed1", 1)):
        trial = doc["trials"][tid]
        assert trial["seed"] == seed and trial["train_steps"] == 200
        assert trial["train_gain_violations"] == 0
        policy = trial["summary"]["controllers"]["policy"]
        assert policy["avg_mech_power_w"]["mean"] > 0 and policy["avg_mech_power_w"]["n"] == 1
        assert "hand" in trial["summary"]["controllers"]
        meta = json.loads((paths["run"] / "trials" / tid / "policy.json").read_text())
        assert meta["seed"] == seed and meta["train_config"]["env"]["overrides"][
            "max_delta_fraction"
        ] == pytest.approx(0.2)
    # One configuration, summarised over the two seeds' means.
    (label, entry), *rest = doc["configurations"].items()
    assert not rest and label == "algo=sac max_delta_fraction=0.2"
    assert entry["seeds"] == [0, 1]
    power = entry["metrics"]["avg_mech_power_w"]
    assert power["n"] == 2 and power["ci_low"] <= power["mean"] <= power["ci_high"]
    seeds_mean = [doc["trials"][t]["summary"]["controllers"]["policy"] for t in entry["trials"]]
    assert power["mean"] == pytest.approx(
        sum(s["avg_mech_power_w"]["mean"] for s in seeds_mean) / 2
    )
    change = entry["relative_change"]["vs_hand"]["avg_mech_power_w"]
    assert change["n"] == 2 and math.isfinite(change["mean"])
    prov = doc["provenance"]
    assert prov["command"].startswith("sacpid sweep --config ")
    assert prov["sweep_config"] == str(paths["config"]) and len(prov["sweep_sha256"]) == 64
    assert prov["seeds"] == [0, 1] and prov["eval_seeds"] == [10000, 10000]
    hashes = prov["train_config_hashes"]
    assert set(hashes) == {"c0_seed0", "c0_seed1"} and len(set(hashes.values())) == 2
    assert {doc["trials"][t]["train_config_hash"] for t in hashes} == set(hashes.values())
    assert prov["version"] and "commit" in prov and prov["resumed"] is False
    assert prov["versions"]["pin"] == metadata.version("pin")  # what computed the numbers
    assert label in out and "vs_hand" in out  # the table, on stdout
    # The baseline's one episode has one key in both trials: run by the first, read by the
    # second (tests/rl/test_episode_cache.py); nothing is stored from uncommitted code.
    from toolkit.rl.episode_cache import _code_changed

    stored = list((paths["run"] / "episodes").glob("*.pkl"))
    assert len(stored) == (0 if _code_changed() else 1)
    assert "Configuration for experiment" not in out  # Tune's own output went to stderr
    # Progress on stderr, read from the trial folders (toolkit.rl.sweep_progress).
    for tid in ("c0_seed0", "c0_seed1"):
        assert re.search(rf"^sacpid sweep \d\d:\d\d: {tid} finished", err, re.M), err
    assert "(2 of 2 trials finished)" in err

    # The same command again: Tune's state restored, the finished trials not re-run.
    status, out, err = second
    assert status == 0, err
    assert "resuming" in err
    assert " started" not in err and " finished" not in err  # nothing ran, nothing to report
    assert doc2["statuses"] == doc["statuses"] and doc2["provenance"]["resumed"] is True
    assert before and after == before  # checkpoints, policies, evaluations untouched
    assert doc2["configurations"] == doc["configurations"]


def test_a_changed_sweep_is_refused_against_the_run_folder(sweep_runs) -> None:
    paths, *_ = sweep_runs
    changed = paths["config"].with_name("sweep_changed.toml")
    changed.write_text(paths["config"].read_text().replace("seeds = [0, 1]", "seeds = [0, 2]"))
    status, _, err = _sacpid(["sweep", "--config", str(changed), "--out", str(paths["run"])])
    assert status == 2
    assert len(err.strip().splitlines()) == 1 and "holds another sweep" in err


def test_a_sweep_where_no_trial_finishes_writes_no_results(tmp_path) -> None:
    """Every trial fails (each resumes from a checkpoint that does not verify): the command
    says so, exits 1 and leaves no results file that could pass for a result."""
    from toolkit.rl.sweep import check_run_dir, load_sweep

    base = tmp_path / "base.toml"
    base.write_text(BASE)
    cfg = tmp_path / "sweep_broken.toml"
    cfg.write_text(SWEEP.format(base=base))
    run, results = tmp_path / "run", tmp_path / "results.json"
    with contextlib.chdir(REPO):
        assert check_run_dir(load_sweep(cfg), run) is False  # the run folder of this sweep
    for tid in ("c0_seed0", "c0_seed1"):
        broken = run / "trials" / tid / "checkpoints" / "step_00000100"
        broken.mkdir(parents=True)
        (broken / "manifest.json").write_text("not json")
    argv = ["sweep", "--config", str(cfg), "--out", str(run), "--results", str(results)]
    with contextlib.chdir(REPO):
        status, out, err = _sacpid([*argv, "--cpus", "2"])
    assert status == 1
    assert "trial c0_seed0 failed" in err and "trial c0_seed1 failed" in err
    assert f"no trial of 2 finished; {results} not written" in err
    assert not results.exists() and out == ""


@pytest.mark.parametrize(
    ("edit", "fragment"),
    [
        (("seeds = [0, 1]", "seedz = [0, 1]"), "unknown key 'seedz'"),
        (('algo = ["sac"]', 'algo = ["ppo"]'), "unknown algo 'ppo'"),
        (('algo = ["sac"]', 'algo = ["sac"]\nbackend = ["nosuch"]'), "backend"),
        (('algo = ["sac"]', 'algo = ["sac"]\nlr = [1]'), "unknown key 'grid.lr'"),
        (("[0.2]", "[1.5]"), "max_delta_fraction"),
        (("max_delta_fraction", "max_delta_fractio"), "grid.env.max_delta_fractio"),
        (("[0.2]", "[]"), "non-empty list"),
        (("seed = 10000", "seed = 5"), "10000"),
        (("episodes = 1", "episodes = 0"), "evaluation.episodes"),
        (('terrain = "flat"', 'terrain = "bumpy"'), "bumpy"),
        (('["hand"]', '["handd"]'), "handd"),
        (("base.toml", "missing.toml"), "missing.toml"),
        (("seeds = [0, 1]", "seeds = [0, 0]"), "distinct"),
        (("seeds = [0, 1]", "seeds = = 1"), "not valid TOML"),
    ],
)
def test_bad_sweep_configs_are_refused_before_ray_starts(edit, fragment, tmp_path) -> None:
    import ray

    (tmp_path / "base.toml").write_text(BASE)
    cfg = tmp_path / "sweep_bad.toml"
    cfg.write_text(SWEEP.format(base=tmp_path / "base.toml").replace(*edit))
    with contextlib.chdir(REPO):
        status, _, err = _sacpid(["sweep", "--config", str(cfg), "--out", str(tmp_path / "r")])
    assert status == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sacpid: error: ")
    assert fragment in lines[0], lines[0]
    assert not ray.is_initialized() and not (tmp_path / "r").exists()


# ------------------------------------------------------- after the sweep: pick, ship, suite


def check_ship_manifest(path: Path) -> dict:
    """A ship manifest's claims, checked against the bundles it names: each bundle's zip hash
    (its own manifest's, every file's hash checked), each seed's training return (from its
    bundle's training curve), and the picked bundle the zip of the seed with the best one."""
    from toolkit.deploy.policy import load_policy_manifest

    manifest = json.loads(path.read_text())
    assert manifest["format"] == "sacpid-sweep-ship/1" and manifest["rule_episodes"] == 5
    assert "never looked at" in manifest["rule"] and manifest["provenance"]["command"]
    for conf in manifest["configurations"].values():
        rows = {r["trial"]: r for r in conf["seeds"]}
        for row in rows.values():
            bundle = Path(row["bundle"])
            own = load_policy_manifest(bundle)  # every file's SHA-256 checked
            assert own["policy"]["sha256"] == row["policy_sha256"]
            assert row["training_return"] == pytest.approx(
                _last_returns(bundle / f"{bundle.name}.csv")
            )
        pick = conf["picked"]
        best = max(rows.values(), key=lambda r: (r["training_return"], -r["seed"]))
        assert pick["trial"] == best["trial"] and pick["seed"] == best["seed"]
        picked = load_policy_manifest(Path(conf["bundle"]))
        assert picked["policy"]["sha256"] == pick["policy_sha256"] == best["policy_sha256"]
        assert picked["parity"]["max_abs_error"] <= 1e-5
    return manifest


@pytest.mark.parametrize(
    "path", sorted((REPO / "data" / "policies").glob("picked_*.json")), ids=lambda p: p.name
)
def test_shipped_sweep_manifests_agree_with_their_bundles(path: Path) -> None:
    """Each committed ship manifest (none until the full sweeps are shipped)."""
    with contextlib.chdir(REPO):
        check_ship_manifest(path)


@pytest.mark.parametrize(
    "path", sorted((REPO / "data" / "policies").glob("picked_*.json")), ids=lambda p: p.name
)
def test_shipped_sweep_bundles_were_trained_by_their_sweep_config(path: Path) -> None:
    """The sweep file named in each committed ship manifest reproduces every bundle's training
    configuration: ``sacpid sweep --config FILE`` would train the same trials again."""
    from toolkit.rl.sweep_config import load_sweep

    manifest = json.loads(path.read_text())
    spec = load_sweep(REPO / manifest["provenance"]["sweep_config"])
    want = {t.trial_id: config_hash(t.config) for t in spec.trials()}
    assert manifest["provenance"]["train_config_hashes"] == want
    assert manifest["provenance"]["sweep_sha256"] == spec.sha256()
    for conf in manifest["configurations"].values():
        for row in [*conf["seeds"], conf["picked"]]:
            bundle = REPO / (row.get("bundle") or conf["bundle"])
            meta = json.loads((bundle / f"{bundle.name}.json").read_text())
            assert config_hash(config_from_dict(meta["train_config"])) == want[row["trial"]]
            assert meta["seed"] == row["seed"]


def _last_returns(csv_path: Path, n: int = 5) -> float:
    rows = csv_path.read_text().splitlines()
    col = rows[0].split(",").index("return")
    values = [float(r.split(",")[col]) for r in rows[1:]][-n:]
    return sum(values) / len(values)


@pytest.fixture(scope="module")
def shipped(sweep_runs):
    """The finished sweep shipped into ``<tmp>/policies`` (``sacpid sweep --ship``)."""
    paths, *_ = sweep_runs
    ship = paths["run"].parent / "policies"
    argv = ["sweep", "--config", str(paths["config"]), "--out", str(paths["run"])]
    with contextlib.chdir(REPO):
        result = _sacpid([*argv, "--ship", str(ship), "--ship-name", "tiny"])
    return paths, ship, argv, result


def test_the_merged_results_pick_each_configuration_by_training_return(sweep_runs) -> None:
    paths, ((_, out, _), doc), *_ = sweep_runs
    assert doc["pick_rule"].startswith("the trial with the highest training return")
    assert "last 5 training episodes" in doc["pick_rule"]
    entry = doc["configurations"]["algo=sac max_delta_fraction=0.2"]
    want = {}
    for tid in ("c0_seed0", "c0_seed1"):
        csv_path = paths["run"] / "trials" / tid / "episodes.csv"
        got = entry["training_return"][tid]
        assert got["mean"] == pytest.approx(_last_returns(csv_path))
        assert 1 <= got["episodes"] <= 5 and got["seed"] == int(tid[-1])
        want[tid] = got["mean"]
    best = max(want, key=lambda t: (want[t], -int(t[-1])))
    pick = entry["picked"]
    assert pick["trial"] == best and pick["seed"] == int(best[-1])
    assert pick["training_return"] == pytest.approx(want[best])
    assert Path(pick["policy"]) == paths["run"] / "trials" / best / "policy.zip"
    assert pick["among"] == ["c0_seed0", "c0_seed1"]
    assert f"picked by training return: {best} (seed {best[-1]}, mean return " in out  # table


def test_a_finished_sweep_ships_every_seed_and_the_picked_one(sweep_runs, shipped) -> None:
    _, (_, doc), *_ = sweep_runs
    paths, ship, _, (status, out, err) = shipped
    assert status == 0, err
    assert "staging folder" not in err  # into a new folder: nothing to clean
    manifest = check_ship_manifest(ship / "picked_tiny.json")
    assert manifest["rule"] == doc["pick_rule"]
    conf = manifest["configurations"]["algo=sac max_delta_fraction=0.2"]
    pick = doc["configurations"]["algo=sac max_delta_fraction=0.2"]["picked"]
    assert conf["name"] == "tiny" and conf["picked"]["trial"] == pick["trial"]
    assert conf["picked"]["seed"] == pick["seed"] and conf["bundle"] == str(ship / "tiny")
    assert sorted(p.name for p in (ship / "seeds").iterdir()) == ["tiny_s0", "tiny_s1"]
    assert sorted(p.name for p in ship.iterdir()) == ["picked_tiny.json", "seeds", "tiny"]
    for row in conf["seeds"]:
        bundle = Path(row["bundle"])
        assert bundle == ship / "seeds" / f"tiny_s{row['seed']}"
        zip_path = paths["run"] / "trials" / row["trial"] / "policy.zip"
        own = json.loads((bundle / "manifest.json").read_text())
        assert own["policy"]["source"] == row["policy"] == str(zip_path)
        # What `sacpid export --ship` of that zip writes, and says so.
        assert own["provenance"]["command"] == (
            f"sacpid export --ship --policy {zip_path} --out {bundle}"
        )
        assert (bundle / f"{bundle.name}.csv").read_text() == (
            paths["run"] / "trials" / row["trial"] / "episodes.csv"
        ).read_text()
        # Its training config is its sweep trial's (what tests/test_provenance.py accepts).
        meta = json.loads((bundle / f"{bundle.name}.json").read_text())
        trained = config_hash(config_from_dict(meta["train_config"]))
        assert trained == manifest["provenance"]["train_config_hashes"][row["trial"]]
    prov = manifest["provenance"]
    assert prov["command"] == (
        f"sacpid sweep --config {paths['config']} --out {paths['run']} --ship {ship} "
        "--ship-name tiny"
    )
    assert len(prov["sweep_sha256"]) == 64 and prov["version"] and "commit" in prov
    assert f"picked {pick['trial']} (seed {pick['seed']})" in out and "picked_tiny.json" in out


def test_shipping_refuses_a_missing_unfinished_or_shipped_sweep_in_one_line(
    sweep_runs, shipped, tmp_path
) -> None:
    from toolkit.rl.sweep import check_run_dir, load_sweep

    paths, ship, argv, _ = shipped
    before = sorted(str(p) for p in ship.rglob("*"))
    fresh = tmp_path / "unfinished"
    with contextlib.chdir(REPO):
        check_run_dir(load_sweep(paths["config"]), fresh)  # a sweep started, nothing trained
    cases = [
        (["--out", str(tmp_path / "nosuch")], tmp_path / "a", "no sweep run folder"),
        (["--out", str(fresh)], tmp_path / "b", "2 of 2 trials unfinished"),
        ([], ship, "exists; ship to a new folder"),  # shipped already: nothing overwritten
        (["--cpus", "2"], tmp_path / "c", "drop --cpus"),
    ]
    for extra, dest, fragment in cases:
        cmd = [*argv[:3], *(extra if extra[:1] == ["--out"] else [*argv[3:], *extra])]
        with contextlib.chdir(REPO):
            status, _, err = _sacpid([*cmd, "--ship", str(dest), "--ship-name", "tiny"])
        lines = err.strip().splitlines()
        assert status == 2 and len(lines) == 1 and fragment in lines[0], (extra, err)
        assert dest == ship or not dest.exists()
    assert sorted(str(p) for p in ship.rglob("*")) == before


def test_a_ship_that_fails_half_way_leaves_nothing_in_its_folder(sweep_runs, tmp_path) -> None:
    """The second seed's policy refused by the exporter after the first one's bundle was
    built: the ship exits 2 in one line, and its folder holds no bundle and no staging folder."""
    import shutil

    paths, *_ = sweep_runs
    run = tmp_path / "run"
    shutil.copytree(paths["run"], run)
    meta = run / "trials" / "c0_seed1" / "policy.json"
    meta.write_text(json.dumps({**json.loads(meta.read_text()), "backend": "nosuch"}))
    dest = tmp_path / "policies"
    argv = ["sweep", "--config", str(paths["config"]), "--out", str(run)]
    with contextlib.chdir(REPO):
        status, _, err = _sacpid([*argv, "--ship", str(dest), "--ship-name", "tiny"])
    lines = err.strip().splitlines()
    assert status == 2 and len(lines) == 1 and "unknown backend 'nosuch'" in lines[0]
    assert list(dest.iterdir()) == []


def test_a_killed_ships_staging_folder_is_removed_by_the_next_ship(shipped, tmp_path) -> None:
    """A ship killed half way (SIGKILL: no cleanup ran) leaves ``DIR/.sweep-ship.*.tmp``; the
    next ship into DIR removes it, says so in one line, leaves a running ship's (its lock
    held) and anything else alone, and ships what a ship into an empty folder ships."""
    import fcntl

    _, first, argv, _ = shipped
    dest = tmp_path / "policies"
    killed = dest / ".sweep-ship.k1ll3d.tmp"  # half a bundle; its lock went with its process
    (killed / "seeds" / "tiny_s0").mkdir(parents=True)
    (killed / "seeds" / "tiny_s0" / "actor.onnx").write_bytes(b"half an actor")
    (killed / ".lock").touch()
    early = dest / ".sweep-ship.early.tmp"  # killed before it took its lock
    early.mkdir()
    running = dest / ".sweep-ship.running.tmp"
    running.mkdir()
    kept = [dest / ".sweep-ship.keep", dest / ".other.tmp", dest / "notes.tmp"]  # not a stage
    for p in kept:
        p.mkdir()
    with (running / ".lock").open("w") as lock, contextlib.chdir(REPO):
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)  # as the running ship holds it
        status, _, err = _sacpid([*argv, "--ship", str(dest), "--ship-name", "tiny"])
    assert status == 0, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "removed 2 staging folder(s) of an interrupted --ship" in lines[0]
    assert killed.name in lines[0] and early.name in lines[0] and running.name not in lines[0]
    names = {".sweep-ship.running.tmp", *(p.name for p in kept)}
    assert sorted(p.name for p in dest.iterdir()) == sorted(
        [*names, "picked_tiny.json", "seeds", "tiny"]
    )
    check_ship_manifest(dest / "picked_tiny.json")
    # Nothing of the killed ship in the bundles: each holds the files of the first ship's.
    for bundle in ("tiny", "seeds/tiny_s0", "seeds/tiny_s1"):
        files = sorted(p.name for p in (dest / bundle).iterdir())
        assert files == sorted(p.name for p in (first / bundle).iterdir())
        assert (dest / bundle / "actor.onnx").read_bytes() == (
            first / bundle / "actor.onnx"
        ).read_bytes()


def test_the_suite_of_the_shipped_policies_reaches_the_readme_headline(shipped, tmp_path) -> None:
    import sys

    sys.path.insert(0, str(REPO / "docs" / "hooks"))
    import docs_headline

    _, ship, _, _ = shipped
    suite = tmp_path / "suite.toml"
    suite.write_text(TINY_SUITE)  # one scenario, one 1 s episode, the tiniest oracle
    result = tmp_path / "suite_paper.json"
    argv = ["evaluate", "--suite", str(suite), "--oracle-dir", str(tmp_path / "oracles"),
            "--policy", f"sac={ship}/seeds/tiny_s0", "--policy", f"sac={ship}/seeds/tiny_s1",
            "--policy", f"shipped={ship}/tiny", "--json", str(result), "--quiet"]  # fmt: skip
    with contextlib.chdir(REPO):
        status, _, err = _sacpid(argv)
    assert status == 0, err
    doc = json.loads(result.read_text())
    rows = doc["scenarios"][0]["controllers"]
    assert rows["sac"]["label"] == "mean over training seeds (2)"
    assert rows["shipped"]["label"] == "shipped policy's own numbers"

    # The README section of a data/ holding the shipped results and this suite file: the
    # current section with one suite bullet more, its numbers those of the file.
    root = tmp_path / "root"
    (root / "data" / "results").mkdir(parents=True)
    for sub in ("gainsets", "policies", "baselines"):
        (root / "data" / sub).symlink_to(REPO / "data" / sub)
    for f in (REPO / "data" / "results").iterdir():
        if not f.match(docs_headline.SUITE_PATTERN):  # the committed suites are replaced
            (root / "data" / "results" / f.name).symlink_to(f)
    (root / "data" / "results" / "suite_paper.json").write_text(result.read_text())
    section = docs_headline.readme_section(root)
    lines = docs_headline.suite_lines(root)
    current = docs_headline.readme_section(REPO)
    committed = docs_headline.suite_lines(REPO)  # the suite bullets come last
    end = docs_headline.END
    assert section == current.replace("\n".join([*committed, end]), "\n".join([*lines, end]))
    head, sac, own = lines[1:]
    assert head.startswith("- **Evaluation suite, paper setting, SAC** (`data/results/suite_paper")
    assert "1 scenario, 1 episode x 1 s each on held-out seeds 20000-20000" in head
    for name, line in (("sac", sac), ("shipped", own)):
        row, tuned = rows[name], rows["tuned"]
        assert line.startswith(f"  - `{name}`, {row['label']}: ")
        power = row["vs_tuned"]["avg_mech_power_w"]["mean"]
        ok = row["tracking_rmse_rad"]["mean"] <= 1.05 * tuned["tracking_rmse_rad"]["mean"]
        beats = int(power < 0 and ok)
        assert f"within +5% in {beats} of 1 scenario ({100 * beats}%" in line
        share = doc["headline"][name]["overall_share"]
        if share is None:
            assert "no tuned-to-oracle gap to close" in line
        else:
            assert f"closes {100 * share:.0f}% of the tuned-to-oracle power gap" in line
        falls, episodes = row["falls"], row["episodes"]
        fall_word, episode_word = (
            ("fall" if falls == 1 else "falls"),
            ("episode" if episodes == 1 else "episodes"),
        )
        assert f"{falls} {fall_word} in {episodes} {episode_word}" in line
        cv = row["certificate_violations"]
        assert (f"{cv} certificate violations" if cv is not None else "not counted") in line
        power = row["vs_tuned"]["avg_mech_power_w"]["mean"]
        assert f"power against tuned {power:+.1f}% to {power:+.1f}% over the scenarios" in line
        meta = json.loads((ship / "tiny" / "tiny.json").read_text())
        assert line.split(": ", 1)[1].startswith(f"SAC, {meta['steps']:,} agent steps")
    assert f"training seed {meta['seed']}, `{ship}/tiny`" in own
    # The generator follows the file: the shipped policy made to beat tuned (paired interval
    # below 0, tracking equal) and close half of a gap, one fall.
    row = doc["scenarios"][0]["controllers"]["shipped"]
    row["vs_tuned"]["avg_mech_power_w"] = {"mean": -4.0, "ci_low": -6.0, "ci_high": -2.0, "n": 1}
    row["tracking_rmse_rad"]["mean"] = rows["tuned"]["tracking_rmse_rad"]["mean"]
    row["falls"] = 1
    doc["headline"]["shipped"].update(overall_share=0.5)
    doc["headline"]["shipped"]["per_scenario"]["nominal"].update(
        share=0.5, tracking_within_5pct=True
    )
    (root / "data" / "results" / "suite_paper.json").write_text(json.dumps(doc))
    own = docs_headline.suite_lines(root)[3]
    assert "within +5% in 1 of 1 scenario (100%; 1 with the paired 95% interval below 0)" in own
    assert "closes 50% of the tuned-to-oracle power gap (summed over the 1 scenario" in own
    assert "1 fall in 1 episode;" in own


@pytest.mark.parametrize(
    ("sweep", "suite"),
    [
        ("sweep_full_sac_paper.toml", "eval_suite_switching.toml"),
        ("sweep_full_sac_ff.toml", "eval_suite_switching_ff.toml"),
    ],
)
def test_the_full_sweeps_suites_are_the_shipped_suite_in_their_own_set(sweep, suite) -> None:
    """The suite files of docs/how-to/sweeps-ray.md's steps: the scenarios, episodes, seeds and
    oracle budget of configs/eval_suite.toml, the sweep's setting and its tuned baseline."""
    import dataclasses

    from toolkit.rl.baselines import load_tuned_gains
    from toolkit.rl.env_factory import env_config
    from toolkit.rl.suite import load_suite
    from toolkit.rl.sweep import load_sweep

    with contextlib.chdir(REPO):
        shipped = load_suite("configs/eval_suite.toml")
        s = load_suite(f"configs/{suite}")
        spec = load_sweep(f"configs/{sweep}")
        env = env_config(spec.trials()[0].config.env)
        tuned_env = load_tuned_gains(s.tuned).env_config
    same = dataclasses.replace(s, tuned=shipped.tuned, feedforward=shipped.feedforward)
    assert dataclasses.replace(same, source=shipped.source) == shipped
    assert [b.partition("=")[2] for b in spec.evaluation.baselines if "=" in b] == [s.tuned]
    assert s.feedforward == (env.feedforward == "static")
    assert tuned_env["gain_set"] == env.gain_set and tuned_env["feedforward"] == env.feedforward


@pytest.mark.parametrize("algo", ["td3", "ddpg"])
def test_the_full_td3_and_ddpg_sweeps_are_the_sac_sweep_with_another_algorithm(algo) -> None:
    """The paper's sample-efficiency comparison (`sacpid curves`) holds only at the same budget,
    seeds, setting, scenarios and evaluation as the full-budget SAC sweep."""
    import dataclasses

    from toolkit.rl.sweep import load_sweep

    with contextlib.chdir(REPO):
        sac = load_sweep("configs/sweep_full_sac_paper.toml")
        other = load_sweep(f"configs/sweep_full_{algo}_paper.toml")
    assert other.name == f"full_{algo}_paper" and other.evaluation == sac.evaluation
    assert [t.seed for t in other.trials()] == [t.seed for t in sac.trials()] == [0, 1, 2]
    for mine, theirs in zip(other.trials(), sac.trials(), strict=True):
        assert mine.config.algo == algo and mine.config.steps == 200_000
        assert dataclasses.replace(mine.config, algo="sac") == theirs.config
