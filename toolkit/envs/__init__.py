"""Gymnasium envs of the toolkit; importing this package registers them.

``toolkit/Solo12GainTuning-v0``: :class:`~toolkit.envs.gain_tuning.Solo12GainTuningEnv`, an
agent adapting the PID gains of a trotting Solo12 (50 Hz decisions over 1 kHz PID and
physics), with a time limit of 500 decisions (10 s) set by the registration.

Examples
--------
>>> import gymnasium as gym
>>> import toolkit.envs
>>> env = gym.make(ENV_ID, config=EnvConfig(grouping="stance_swing"))
>>> env.action_space.shape, env.spec.max_episode_steps
((18,), 500)
>>> env.close()
"""

from __future__ import annotations

import gymnasium as gym

from toolkit.envs.actions import GainActionMap, GainGrouping, resolve_gain_set
from toolkit.envs.config import ENV_ID, EnvConfig, load_env_config
from toolkit.envs.gain_tuning import Solo12GainTuningEnv
from toolkit.envs.metrics import EPISODE_METRIC_KEYS, DecisionStats, EpisodeStats
from toolkit.envs.monitor import Fallback, StabilityIndex, StabilityMonitor
from toolkit.envs.reward import REWARD_TERMS, PaperReward

__all__ = [
    "DEFAULT_MAX_EPISODE_STEPS",
    "ENV_ID",
    "EPISODE_METRIC_KEYS",
    "REWARD_TERMS",
    "DecisionStats",
    "EnvConfig",
    "EpisodeStats",
    "Fallback",
    "GainActionMap",
    "GainGrouping",
    "PaperReward",
    "Solo12GainTuningEnv",
    "StabilityIndex",
    "StabilityMonitor",
    "load_env_config",
    "resolve_gain_set",
]

#: Time limit: 500 decisions = 10 s at the default 50 Hz.
DEFAULT_MAX_EPISODE_STEPS = 500

if ENV_ID not in gym.registry:
    gym.register(
        id=ENV_ID,
        entry_point="toolkit.envs.gain_tuning:Solo12GainTuningEnv",
        max_episode_steps=DEFAULT_MAX_EPISODE_STEPS,
    )
