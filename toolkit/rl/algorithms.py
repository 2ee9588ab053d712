"""The stable-baselines3 algorithm behind each ``algo`` name of the training config.

The one map from :data:`toolkit.rl.config.ALGOS` to SB3 classes, used to build a model
(:func:`toolkit.rl.train.build_model`), to resume one from a checkpoint and to load a trained
policy for evaluation. stable-baselines3 (and torch) are imported only when a class is asked
for, so that importing this module stays cheap.

Examples
--------
>>> from toolkit.rl.config import ALGOS
>>> tuple(ALGORITHM_CLASS_NAMES) == ALGOS
True
>>> algorithm_class("td3").__name__
'TD3'
"""

from __future__ import annotations

__all__ = ["ALGORITHM_CLASS_NAMES", "algorithm_class"]

import importlib
from typing import Any

from toolkit.errors import ToolkitInputError

#: ``algo`` name -> the stable-baselines3 class of that algorithm (by its name in the package).
ALGORITHM_CLASS_NAMES: dict[str, str] = {"sac": "SAC", "ddpg": "DDPG", "td3": "TD3"}


def algorithm_class(algo: str) -> Any:
    """The stable-baselines3 class of an ``algo`` name (``"sac"``, ``"ddpg"`` or ``"td3"``).

    ``Any``: stable-baselines3 is imported lazily, here, not at module import.

    Raises
    ------
    ToolkitInputError
        For an unknown name.

    Examples
    --------
    >>> algorithm_class("sac").__name__
    'SAC'
    >>> algorithm_class("ppo")
    Traceback (most recent call last):
    ...
    toolkit.errors.ToolkitInputError: unknown algo 'ppo'; known: sac, ddpg, td3
    """
    name = ALGORITHM_CLASS_NAMES.get(algo)
    if name is None:
        known = ", ".join(ALGORITHM_CLASS_NAMES)
        raise ToolkitInputError(f"unknown algo {algo!r}; known: {known}")
    return getattr(importlib.import_module("stable_baselines3"), name)
