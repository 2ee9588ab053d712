"""Making the training and evaluation envs from an :class:`~toolkit.rl.config.EnvSection`.

Terrain seeds are split between training and evaluation (held out): a training env draws a
fresh seed below :data:`~toolkit.rl.config.TRAIN_SEED_LIMIT` (10000) at every reset, from a
generator seeded by the worker's seed; evaluation passes seeds from 10000 on explicitly. The
toolkit env builds its terrain from the reset seed, so the two never share a terrain.

Examples
--------
>>> env = make_env(EnvSection(id="Pendulum-v1", max_episode_steps=20), seed_range=(0, 10))
>>> obs, info = env.reset(seed=3)
>>> 0 <= env.get_wrapper_attr("last_seed") < 10
True
>>> env.close()
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np

from toolkit.envs.config import ENV_ID
from toolkit.errors import ToolkitInputError
from toolkit.rl.config import TRAIN_SEED_LIMIT, EnvSection

__all__ = ["SOLO12_ENV_ID", "HeldOutSeeds", "env_config", "env_setting", "make_env"]

#: The toolkit's gain-tuning env.
SOLO12_ENV_ID = ENV_ID


class HeldOutSeeds(gym.Wrapper):
    """Reset with a terrain seed drawn from ``[low, high)`` unless one is given.

    A seed given to :meth:`reset` (SB3 passes one at the first reset) re-seeds the draw, so a
    worker's sequence of terrains is reproducible from its seed.
    """

    def __init__(self, env: gym.Env, low: int = 0, high: int = TRAIN_SEED_LIMIT) -> None:
        super().__init__(env)
        if not 0 <= low < high:
            raise ToolkitInputError(f"bad seed range [{low}, {high})")
        self.low, self.high = int(low), int(high)
        self._rng = np.random.default_rng(0)
        self.last_seed: int | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.last_seed = int(self._rng.integers(self.low, self.high))
        return self.env.reset(seed=self.last_seed, options=options)


def env_config(section: EnvSection, **overrides: Any):
    """The ``toolkit.envs.EnvConfig`` of a section (file, then overrides), or None for a
    non-toolkit env id."""
    if section.id != SOLO12_ENV_ID:
        if overrides or section.overrides or section.config:
            raise ToolkitInputError(
                f"env config and overrides apply to {SOLO12_ENV_ID} only, not {section.id}"
            )
        return None
    from toolkit.envs import EnvConfig, load_env_config
    from toolkit.envs.config import FLAT_FIELDS

    cfg = load_env_config(section.config) if section.config else EnvConfig()
    merged = {**section.overrides, **overrides}
    if merged.get("feedforward") in ("none", ""):  # TOML has no null
        merged["feedforward"] = None
    if merged.get("gain_set") in ("provisional", ""):  # the uncertified box around hand gains
        merged["gain_set"] = None
    if isinstance(merged.get("initial_gains"), list):
        merged["initial_gains"] = tuple(merged["initial_gains"])
    known = FLAT_FIELDS
    for key in merged:
        if key not in known:
            raise ToolkitInputError(f"unknown env override '{key}' (not an EnvConfig field)")
    return dataclasses.replace(cfg, **merged) if merged else cfg


def env_setting(cfg: Any) -> dict[str, Any]:
    """What a policy's training setting is (stored with it, checked at evaluation)."""
    if cfg is None:
        return {"feedforward": None}
    return {"feedforward": cfg.feedforward}


def make_env(
    section: EnvSection,
    *,
    seed_range: tuple[int, int] | None = (0, TRAIN_SEED_LIMIT),
    max_episode_steps: int | None = None,
    **overrides: Any,
) -> gym.Env:
    """One env of a section; with ``seed_range``, wrapped in :class:`HeldOutSeeds`."""
    cfg = env_config(section, **overrides)
    steps = max_episode_steps or section.max_episode_steps
    if cfg is None:
        env = gym.make(section.id, max_episode_steps=steps)
    else:
        import toolkit.envs  # noqa: F401  (registers the id)

        env = gym.make(section.id, config=cfg, max_episode_steps=steps)
    if seed_range is not None:
        env = HeldOutSeeds(env, *seed_range)
    return env
