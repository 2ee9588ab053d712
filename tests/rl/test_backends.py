"""Backends in the config, the hash, the CLI and the loaders; updates per transition with
workers (cheap: no SBX training here, see test_train_sbx.py)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import gymnasium as gym
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

from toolkit.errors import ToolkitInputError
from toolkit.rl.config import (
    ALGOS,
    BACKENDS,
    AgentConfig,
    EnvSection,
    LearningConfig,
    config_from_dict,
    config_hash,
    config_to_dict,
    load_config,
)

REPO = Path(__file__).resolve().parents[2]


def test_a_toml_without_backend_is_sbx_and_a_recorded_dict_without_one_is_sb3(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text('algo = "sac"\n')
    assert load_config(p).backend == "sbx"  # a config written now: the default learner
    assert config_from_dict({"algo": "sac"}).backend == "sb3"  # recorded before backends
    cfg = AgentConfig(backend="sbx")
    assert config_from_dict(config_to_dict(cfg)) == cfg  # recorded from now on: named


def test_the_shipped_sb3_configs_say_so_and_the_switching_ones_are_sbx_fused():
    for name in ("sac_solo12", "sac_solo12_scheduled", "sac_solo12_scheduled_ff"):
        assert load_config(REPO / "configs" / f"{name}.toml").backend == "sb3"
    for name in ("sac_solo12_switching", "sac_solo12_switching_ff"):
        cfg = load_config(REPO / "configs" / f"{name}.toml")
        assert (cfg.backend, cfg.workers) == ("sbx", 2)
        assert 8 <= cfg.learning.train_freq == cfg.learning.gradient_steps <= 16


def test_an_sb3_config_keeps_its_pre_backend_hash_and_another_backend_changes_it():
    """The hash of an SB3 config is the one computed before the field existed (the same
    json of the same dict without the key), so shipped policies and old checkpoints keep
    theirs; SBX hashes apart, so an SBX checkpoint never resumes under SB3 or back."""
    cfg = load_config(REPO / "configs" / "sac_solo12_scheduled.toml")
    d = config_to_dict(cfg)
    for key in ("steps", "checkpoint", "backend"):
        d.pop(key)
    # The legacy-set acknowledgement is not hashed either (it changes nothing learnt; the
    # shipped policies' recorded configs predate it).
    assert d["env"]["overrides"].pop("legacy_gain_set") is True
    before = hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()
    assert config_hash(cfg) == before[:16]
    assert config_hash(dataclasses.replace(cfg, backend="sbx")) != config_hash(cfg)


def test_shipped_policy_metadata_without_backend_loads_as_sb3(tmp_path):
    """A zip with the shipped metadata (no ``backend``: trained before backends existed)
    loads with SB3; the shipped bundle itself runs its ONNX actor."""
    import gymnasium as gym
    from stable_baselines3 import SAC

    from toolkit.deploy.policy import OnnxPolicy
    from toolkit.rl.controllers import load_policy
    from toolkit.rl.evaluate import _model

    shipped = REPO / "data" / "policies" / "sac_paper"
    meta_text = (shipped / "sac_paper.json").read_text()
    assert "backend" not in json.loads(meta_text)
    SAC("MlpPolicy", gym.make("Pendulum-v1"), device="cpu").save(str(tmp_path / "p.zip"))
    (tmp_path / "p.json").write_text(meta_text)
    pol = load_policy(f"sac={tmp_path / 'p.zip'}", feedforward=None)
    assert type(_model(pol)) is SAC
    assert type(_model(load_policy(f"sac={shipped}", feedforward=None))) is OnnxPolicy


@pytest.mark.parametrize(
    ("data", "fragment"),
    [
        ({"backend": "torch"}, "unknown backend 'torch'"),
        ({"algo": "crossq", "backend": "sb3"}, "algo 'crossq' needs backend 'sbx'"),
        ({"algo": "ppo"}, "unknown algo 'ppo'"),
    ],
)
def test_bad_backend_or_algo_refused_in_one_line(data, fragment):
    with pytest.raises(ToolkitInputError, match=fragment):
        config_from_dict(data)


def test_policy_metadata_with_an_unknown_backend_refused(tmp_path):
    import zipfile

    from toolkit.rl.controllers import load_policy

    src = REPO / "data" / "policies" / "sac_paper"
    with zipfile.ZipFile(tmp_path / "p.zip", "w") as zf:  # an SB3 zip's members
        zf.writestr("data", "{}")
        zf.writestr("policy.pth", b"weights")
    meta = json.loads((src / "sac_paper.json").read_text())
    (tmp_path / "p.json").write_text(json.dumps({**meta, "backend": "keras"}))
    with pytest.raises(ToolkitInputError, match="unknown backend 'keras'"):
        load_policy(str(tmp_path / "p.zip"), feedforward=None)
    # An SBX model pickles its parameters into `data`: a zip without it is no SBX model.
    with zipfile.ZipFile(tmp_path / "p.zip", "w") as zf:
        zf.writestr("policy.pth", b"weights")
    (tmp_path / "p.json").write_text(json.dumps({**meta, "backend": "sbx"}))
    with pytest.raises(ToolkitInputError, match=r"is not an SBX model \(no data in the zip\)"):
        load_policy(str(tmp_path / "p.zip"), feedforward=None)


def test_cli_choices_are_the_configs():
    import argparse

    from toolkit.commands import train as cmd

    p = argparse.ArgumentParser()
    cmd.register(p.add_subparsers())
    assert cmd._ALGOS == ALGOS and cmd._BACKENDS == BACKENDS
    assert p.parse_args(["train", "--backend", "sb3", "--algo", "crossq"]).backend == "sb3"


def test_updates_per_transition_do_not_halve_with_two_workers():
    """SB3 counts train_freq in vector steps: with 2 envs, train_freq 2 and gradient_steps 2
    collect 4 transitions per call; the trainer passes 2 x 2 updates, one per transition."""
    from toolkit.rl.train import build_model

    cfg = AgentConfig(
        backend="sb3",
        workers=2,
        learning=LearningConfig(
            learning_starts=0, batch_size=8, net_arch=(8,), train_freq=2, gradient_steps=2
        ),
        env=EnvSection(id="Pendulum-v1"),
    )
    vec = DummyVecEnv([lambda: gym.make("Pendulum-v1")] * 2)
    try:
        model = build_model(cfg, vec)
        model.learn(64)
    finally:
        vec.close()
    assert model.gradient_steps == 4 and model.train_freq.frequency == 2
    # The first call comes after 4 transitions (num_timesteps > learning_starts = 0).
    assert model.num_timesteps == 64 and model._n_updates == 64


@pytest.mark.parametrize("backend", ["sbx", "sb3"])
def test_ddpg_builds_on_either_backend_with_the_configs_values(backend):
    """The config reaches the model: the class of the backend, the updates per call, the
    critic's learning rate (SBX's DDPG would default to another). DDPG is the one algorithm
    no SBX test trains (SAC, TD3 and CrossQ: test_train_sbx.py)."""
    algo = "ddpg"
    from toolkit.rl.algorithms import BACKEND_PACKAGES
    from toolkit.rl.train import build_model

    cfg = AgentConfig(
        algo=algo,
        backend=backend,
        workers=2,
        learning=LearningConfig(net_arch=(8,), learning_rate=5e-4, batch_size=8),
        env=EnvSection(id="Pendulum-v1"),
    )
    vec = DummyVecEnv([lambda: gym.make("Pendulum-v1")] * 2)
    try:
        model = build_model(cfg, vec)
    finally:
        vec.close()
    assert type(model).__module__.split(".")[0] == BACKEND_PACKAGES[backend]
    assert (model.train_freq.frequency, model.gradient_steps) == (8, 16)  # 8 x 2 workers
    if backend == "sbx":
        assert model.qf_learning_rate == 5e-4
