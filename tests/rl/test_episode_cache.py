"""The store of fixed-gain episodes: the same task reads what was run, anything else runs.

A key exists only for committed code (``episode_key`` is ``None`` with uncommitted files
under ``toolkit/``: a developer's tree runs everything, a clean clone caches); the tests
assert whichever of the two holds here, and check the task digest, which decides hits and
misses, on its own.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
from pathlib import Path

import pytest

from toolkit.envs import EnvConfig
from toolkit.rl.controllers import fixed_controller, load_policy
from toolkit.rl.episode_cache import (
    _code_changed,
    _code_tree,
    episode_key,
    load_episode,
    store_episode,
    task_digest,
)
from toolkit.rl.evaluate import EpisodeResult, evaluate

REPO = Path(__file__).resolve().parents[2]
KW = dict(episodes=1, seed=10_000, levels=[0], feedforward=None, seconds=0.2)


def _task(controller=None, cfg=None, seed=10_000):
    return (controller or fixed_controller("hand"), cfg or EnvConfig(), 0, seed, 1.0, False, None)


def test_the_digest_follows_the_task_and_the_content_of_the_files_it_names(tmp_path) -> None:
    gain_set = tmp_path / "set.json"
    shutil.copy(REPO / EnvConfig().gain_set, gain_set)
    cfg = dataclasses.replace(EnvConfig(), gain_set=str(gain_set))
    first = task_digest(_task(cfg=cfg))
    assert first is not None and first == task_digest(_task(cfg=cfg))
    assert task_digest(_task(cfg=cfg, seed=10_001)) != first  # another seed
    assert task_digest(_task(fixed_controller("nominal"), cfg)) != first  # another controller
    assert task_digest(_task(cfg=dataclasses.replace(cfg, trot_speed=0.3))) != first
    # The same path with other content (a re-certified set): another digest.
    doc = json.loads(gain_set.read_text())
    gain_set.write_text(json.dumps(doc, indent=1))
    assert task_digest(_task(cfg=cfg)) != first


def test_a_policy_is_never_cached(trained_run) -> None:
    _, train_res = trained_run
    policy = load_policy(str(train_res.policy_path), feedforward=None)
    assert task_digest(_task(policy)) is None and episode_key(_task(policy)) is None


def test_a_key_exists_only_for_committed_code() -> None:
    key = episode_key(_task())
    if _code_changed():
        assert key is None and _code_tree() is None
    else:
        assert key is not None and len(key) == 64 and key != task_digest(_task())
        # The code is the package's git tree, not the commit: a docs-only commit keeps it.
        tree = subprocess.run(["git", "rev-parse", "HEAD:toolkit"], cwd=REPO, text=True,
                              capture_output=True, check=True).stdout.strip()  # fmt: skip
        assert _code_tree() == tree


def test_an_unreadable_stored_episode_is_run_again(tmp_path) -> None:
    (tmp_path / "k.pkl").write_bytes(b"not a pickle")
    assert load_episode(tmp_path, "k") is None and load_episode(tmp_path, "absent") is None
    res = EpisodeResult("hand", 0, 10_000, {"avg_mech_power_w": 1.5})
    store_episode(tmp_path / "new", "k", res)
    assert load_episode(tmp_path / "new", "k") == res


def test_evaluate_reads_the_stored_baseline_episodes_and_runs_the_rest(tmp_path) -> None:
    cache = tmp_path / "episodes"
    ctrls = [fixed_controller("hand"), fixed_controller("nominal")]
    first, eps = evaluate(ctrls, episode_cache=cache, **KW)
    stored = sorted(cache.glob("*.pkl")) if cache.is_dir() else []
    if _code_changed():  # uncommitted code: nothing may be stored
        assert stored == []
        return
    assert len(stored) == 2
    # What is stored is what is read: an episode changed in the store comes back changed, the
    # other is read as run (the same numbers: no episode ran again, none differently).
    key = episode_key((ctrls[0], *_base_task(ctrls, eps[0])))
    assert key is not None
    hand = load_episode(cache, key)
    assert hand is not None and hand.metrics == eps[0].metrics
    store_episode(cache, key, dataclasses.replace(hand, metrics={**hand.metrics, "fell": 1.0}))
    again, eps2 = evaluate(ctrls, episode_cache=cache, **KW)
    assert eps2[0].metrics["fell"] == 1.0 and eps2[1].metrics == eps[1].metrics
    assert again["controllers"]["nominal"] == first["controllers"]["nominal"]
    # Another seed is another task: it runs, and is stored beside the others.
    evaluate(ctrls, episode_cache=cache, **{**KW, "seed": 10_001})
    assert len(list(cache.glob("*.pkl"))) == 4


def _base_task(ctrls, episode):
    """The rest of the task ``evaluate`` built for ``episode`` (its base env config)."""
    from toolkit.rl.evaluate import base_env_config

    return base_env_config(ctrls, None), episode.terrain_level, episode.seed, 0.2, True, None


@pytest.mark.parametrize("name", ["hand", "nominal"])
def test_the_stored_episode_is_the_one_that_runs_without_a_store(name, tmp_path) -> None:
    ctrls = [fixed_controller(name)]
    plain, _ = evaluate(ctrls, **KW)
    cached, _ = evaluate(ctrls, episode_cache=tmp_path, **KW)
    read, _ = evaluate(ctrls, episode_cache=tmp_path, **KW)
    assert json.dumps(plain, sort_keys=True) == json.dumps(cached, sort_keys=True)
    assert json.dumps(cached, sort_keys=True) == json.dumps(read, sort_keys=True)


def test_sacpid_evaluate_keeps_and_reads_the_baselines_episodes(tmp_path) -> None:
    """``sacpid evaluate --episode-cache DIR``: the second run gives the first one's numbers
    and records the option in its command; a file as the folder is refused in one line."""
    import contextlib
    import io

    from toolkit.cli import main

    cache = tmp_path / "episodes"
    argv = ["evaluate", "--baselines", "hand", "--episodes", "1", "--seconds", "0.2"]
    argv += ["--terrain", "flat", "--episode-cache", str(cache), "--quiet"]
    docs = []
    for k in range(2):
        out = tmp_path / f"run{k}.json"
        assert main([*argv, "--json", str(out)]) == 0
        docs.append(json.loads(out.read_text()))
    assert docs[0]["controllers"] == docs[1]["controllers"]
    assert f"--episode-cache {cache}" in docs[1]["provenance"]["command"]
    assert len(list(cache.glob("*.pkl"))) == (0 if _code_changed() else 1)
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        status = main([*argv[:-3], "--episode-cache", str(tmp_path / "run0.json")])
    assert status == 2
    assert err.getvalue().strip().endswith("exists and is not a folder")
    assert len(err.getvalue().strip().splitlines()) == 1
