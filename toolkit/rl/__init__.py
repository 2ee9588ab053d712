"""Constrained SAC: training, checkpoints, callbacks and evaluation of gain-adapting agents.

- :mod:`toolkit.rl.config`: the frozen :class:`AgentConfig` from TOML (typos refused;
  ``SACConfig`` is its former name);
- :mod:`toolkit.rl.checkpoint`: atomic, verified checkpoints with fallback;
- :mod:`toolkit.rl.callbacks`: curriculum, gain-set guard, logs;
- :mod:`toolkit.rl.train`: :func:`train` with resume;
- :mod:`toolkit.rl.controllers`: the controllers compared (fixed, tuned, policies), checked;
- :mod:`toolkit.rl.evaluate`: fixed-gain baselines and policies on held-out terrain seeds.

Terrain seeds below :data:`TRAIN_SEED_LIMIT` (10000) are for training, seeds from 10000 on for
evaluation.

Examples
--------
>>> from toolkit.rl import AgentConfig, TRAIN_SEED_LIMIT
>>> AgentConfig().learning.ent_coef, TRAIN_SEED_LIMIT
('auto', 10000)
"""

from toolkit.rl.config import TRAIN_SEED_LIMIT, AgentConfig, SACConfig, load_config

__all__ = ["TRAIN_SEED_LIMIT", "AgentConfig", "SACConfig", "load_config"]
