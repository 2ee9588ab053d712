"""AgentConfig: TOML loading, typos refused with the key named, validation."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from toolkit.errors import ToolkitInputError
from toolkit.rl.config import (
    AgentConfig,
    config_from_dict,
    config_hash,
    config_to_dict,
    load_config,
)

REPO = Path(__file__).resolve().parents[2]


def test_shipped_config_loads_with_auto_entropy():
    cfg = load_config(REPO / "configs" / "sac_solo12.toml")
    assert cfg.algo == "sac"
    assert cfg.learning.ent_coef == "auto"
    assert cfg.env.id == "toolkit/Solo12GainTuning-v0"
    assert cfg.env.overrides["feedforward"] == "none"
    assert config_from_dict(config_to_dict(cfg)) == cfg


@pytest.mark.parametrize(
    ("data", "key"),
    [
        ({"stepz": 10}, "'stepz'"),
        ({"learning": {"ent_coeff": "auto"}}, "'learning.ent_coeff'"),
        ({"checkpoint": {"keep": 2}}, "'checkpoint.keep'"),
        ({"env": {"max_steps": 2}}, "'env.max_steps'"),
    ],
)
def test_unknown_key_is_an_error_naming_it(data, key):
    with pytest.raises(ToolkitInputError, match=key):
        config_from_dict(data)


def test_typo_in_toml_file(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text('algo = "sac"\n[curriculum]\nmax_fallrate = 0.1\n')
    with pytest.raises(ToolkitInputError, match=r"curriculum\.max_fallrate"):
        load_config(p)


@pytest.mark.parametrize(
    "data",
    [
        {"algo": "ppo"},
        {"steps": 0},
        {"learning": {"batch_size": 0}},
        {"learning": {"ent_coef": "often"}},
        {"learning": {"gamma": float("nan")}},
        {"curriculum": {"max_fall_rate": 2.0}},
    ],
)
def test_bad_values_refused(data):
    with pytest.raises(ToolkitInputError):
        config_from_dict(data)


_BAD_FIELDS = [
    ({"learning": {"net_arch": ["a", "b"]}}, "learning.net_arch"),
    ({"learning": {"net_arch": []}}, "learning.net_arch"),
    ({"learning": {"net_arch": "64"}}, "learning.net_arch"),
    ({"learning": {"net_arch": [64, True]}}, "learning.net_arch"),
    ({"learning": {"net_arch": [64.5]}}, "learning.net_arch"),
    ({"learning": {"device": "banana"}}, "learning.device"),
    ({"learning": {"device": "cuda:x"}}, "learning.device"),
    ({"learning": {"device": 0}}, "learning.device"),
    ({"learning": {"ent_coef": True}}, "learning.ent_coef"),
    ({"learning": {"target_entropy": float("inf")}}, "learning.target_entropy"),
    ({"learning": {"learning_rate": 0}}, "learning.learning_rate"),
    ({"learning": {"learning_rate": -1e-3}}, "learning.learning_rate"),
    ({"learning": {"learning_rate": True}}, "learning.learning_rate"),
    ({"learning": {"tau": 0}}, "learning.tau"),
    ({"learning": {"tau": 1.5}}, "learning.tau"),
    ({"learning": {"gamma": 1.01}}, "learning.gamma"),
    ({"learning": {"gamma": "0.9"}}, "learning.gamma"),
    ({"learning": {"action_noise_sigma": -0.1}}, "learning.action_noise_sigma"),
    ({"learning": {"action_noise_sigma": False}}, "learning.action_noise_sigma"),
    ({"learning": {"learning_starts": -1}}, "learning.learning_starts"),
    ({"learning": {"learning_starts": False}}, "learning.learning_starts"),
    ({"checkpoint": {"interval": True}}, "checkpoint.interval"),
    ({"checkpoint": {"keep_last": 0}}, "checkpoint.keep_last"),
    ({"checkpoint": {"interval": 10.0}}, "checkpoint.interval"),
    ({"curriculum": {"enabled": "yes"}}, "curriculum.enabled"),
    ({"curriculum": {"enabled": 1}}, "curriculum.enabled"),
    ({"curriculum": {"window": True}}, "curriculum.window"),
    ({"curriculum": {"start_level": -1}}, "curriculum.start_level"),
    ({"curriculum": {"start_level": True}}, "curriculum.start_level"),
    ({"curriculum": {"max_level": True}}, "curriculum.max_level"),
    ({"curriculum": {"max_fall_rate": True}}, "curriculum.max_fall_rate"),
    ({"curriculum": {"min_length_fraction": -0.1}}, "curriculum.min_length_fraction"),
    ({"env": {"max_episode_steps": True}}, "env.max_episode_steps"),
    ({"env": {"id": ""}}, "env.id"),
    ({"env": {"id": 3}}, "env.id"),
    ({"env": {"config": 3}}, "env.config"),
    ({"env": {"overrides": [1]}}, "env.overrides"),
    ({"steps": True}, "steps"),
    ({"seed": False}, "seed"),
    ({"workers": 1.0}, "workers"),
] + [
    ({"learning": {name: value}}, f"learning.{name}")
    for name in ("buffer_size", "batch_size", "train_freq", "gradient_steps", "torch_threads")
    for value in (True, 0, 2.0, "8")
]


@pytest.mark.parametrize(("data", "name"), _BAD_FIELDS)
def test_every_field_checked_bools_are_not_numbers(data, name):
    """``batch_size = true`` is no batch of 1, ``device = "banana"`` no torch error later:
    every numeric and enum field is refused in one line naming it."""
    with pytest.raises(ToolkitInputError, match=rf"^{name.replace('.', '[.]')} must"):
        config_from_dict(data)


@pytest.mark.parametrize("device", ["cpu", "cuda", "cuda:0", "cuda:12", "auto"])
def test_known_devices_accepted(device):
    assert config_from_dict({"learning": {"device": device}}).learning.device == device


def test_frozen_and_hash_ignores_budget():
    cfg = AgentConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.steps = 3  # type: ignore[misc]
    assert config_hash(cfg) == config_hash(dataclasses.replace(cfg, steps=5))
    assert config_hash(cfg) != config_hash(dataclasses.replace(cfg, seed=1))


@pytest.mark.parametrize(
    "path", sorted((REPO / "configs").glob("sac_*.toml")), ids=lambda p: p.name
)
def test_every_training_config_builds_its_env_at_its_initial_gains(path):
    import gymnasium as gym
    import numpy as np

    import toolkit.envs  # noqa: F401
    from toolkit.rl.env_factory import env_config

    cfg = load_config(path)
    env = gym.make(cfg.env.id, config=env_config(cfg.env))
    try:
        env.reset(seed=0)
        amap = env.unwrapped.action_map
        gains = np.asarray(env.unwrapped.gains)
        assert gains.shape == amap.shape
        assert amap.contains(gains)  # the start lies inside the certified set
        init = cfg.env.overrides.get("initial_gains")
        if isinstance(init, list):  # an explicit start is used as written, not projected
            np.testing.assert_allclose(gains, np.asarray(init, dtype=float))
    finally:
        env.close()


@pytest.mark.parametrize(
    ("policy", "config"),
    [("sac_paper", "sac_solo12_scheduled.toml"), ("sac_ff", "sac_solo12_scheduled_ff.toml")],
)
def test_shipped_policy_was_trained_by_its_config(policy, config):
    """`sacpid train --config configs/<config> --seed S` reproduces the shipped policy's
    training configuration exactly (the hash ignores only the budget and checkpointing)."""
    import json

    meta = json.loads((REPO / "data" / "policies" / policy / f"{policy}.json").read_text())
    shipped = config_from_dict(meta["train_config"])
    cfg = dataclasses.replace(load_config(REPO / "configs" / config), seed=meta["seed"])
    assert config_hash(cfg) == config_hash(shipped)


def test_sacconfig_is_the_former_name_of_agentconfig():
    """One config for every algorithm; the old name stays for one release."""
    from toolkit.rl.config import SACConfig

    assert SACConfig is AgentConfig
    td3 = load_config(REPO / "configs" / "sac_solo12.toml")
    td3 = dataclasses.replace(td3, algo="td3")
    assert isinstance(td3, AgentConfig) and config_hash(td3) == config_hash(SACConfig(**vars(td3)))
