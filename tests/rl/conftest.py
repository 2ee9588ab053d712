"""Shared fixtures of the RL tests: a tiny real training run on the Solo12 env (once), and the
tiny evaluation suite file of test_suite.py and test_sweep.py (:data:`TINY_SUITE`)."""

from __future__ import annotations

import dataclasses

import pytest

from toolkit.rl.config import (
    AgentConfig,
    CheckpointConfig,
    CurriculumConfig,
    EnvSection,
    LearningConfig,
)

#: The tiniest evaluation suite (``sacpid evaluate --suite``): one scenario (the nominal), one
#: 1 s episode on held-out seed 20000, the smallest oracle search. Imported by the tests
#: (``from tests.rl.conftest import TINY_SUITE``); test_suite.py adds :data:`HEAVY_SCENARIO`.
TINY_SUITE = """\
[suite]
episodes = 1
seconds = 1.0
seed = 20000
[oracle]
candidates = 1
refine = 0
seeds = 1
seconds = 0.2
[[scenario]]
name = "nominal"
"""

#: A second scenario for :data:`TINY_SUITE`: half the payload, faster.
HEAVY_SCENARIO = """\
[[scenario]]
name = "heavy"
payload_fraction = 0.5
speed_mps = 0.35
"""


def _tiny_config(**changes) -> AgentConfig:
    """A few hundred steps of SAC on short Solo12 episodes (1 s), small nets; on the SB3
    reference backend with one update per step (SBX runs: ``backend="sbx"`` and the fused
    updates of :func:`_tiny_sbx_config`)."""
    cfg = AgentConfig(
        algo="sac",
        backend="sb3",
        steps=300,
        seed=0,
        learning=LearningConfig(
            learning_starts=100,
            batch_size=32,
            buffer_size=2000,
            net_arch=(32, 32),
            train_freq=1,
            gradient_steps=1,
        ),
        checkpoint=CheckpointConfig(interval=100, keep_last=2),
        curriculum=CurriculumConfig(window=2, max_level=1),
        env=EnvSection(max_episode_steps=50, overrides={"grouping": "joint_type"}),
    )
    return dataclasses.replace(cfg, **changes)


def _tiny_sbx_config(**changes) -> AgentConfig:
    """:func:`_tiny_config` on SBX with fused updates (8 steps, 8 updates per call)."""
    cfg = _tiny_config(backend="sbx")
    learning = dataclasses.replace(cfg.learning, train_freq=8, gradient_steps=8)
    return dataclasses.replace(cfg, learning=learning, **changes)


@pytest.fixture(scope="session")
def tiny_config():
    """``tiny_config(**changes) -> AgentConfig``: the smoke-training config."""
    return _tiny_config


@pytest.fixture(scope="session")
def trained_run(tmp_path_factory):
    """``(config, TrainResult)`` of one smoke training run of 300 steps."""
    from toolkit.rl.train import train

    cfg = _tiny_config()
    res = train(cfg, tmp_path_factory.mktemp("smoke") / "run")
    return cfg, res


@pytest.fixture(scope="session")
def tiny_sbx_config():
    """``tiny_sbx_config(**changes) -> AgentConfig``: the SBX smoke-training config."""
    return _tiny_sbx_config


@pytest.fixture(scope="session")
def trained_run_sbx(tmp_path_factory):
    """``(config, TrainResult)`` of one smoke SBX SAC run: 300 steps, fused updates."""
    from toolkit.rl.train import train

    cfg = _tiny_sbx_config()
    res = train(cfg, tmp_path_factory.mktemp("smoke_sbx") / "run")
    return cfg, res
