"""The learner class behind each ``algo`` name and backend of the training config.

The one map from :data:`toolkit.rl.config.ALGOS` and :data:`~toolkit.rl.config.BACKENDS` to
classes: SBX (``sbx``, stable-baselines3 in JAX) or stable-baselines3 itself (``sb3``, torch).
It is used to build a model (:func:`toolkit.rl.train.build_model`), to resume one from a
checkpoint and to load a trained policy for evaluation (:func:`policy_backend` reads which
backend a policy's metadata names). The packages (and JAX or torch) are imported only when a
class is asked for, so that importing this module stays cheap.

Examples
--------
>>> from toolkit.rl.config import ALGOS
>>> tuple(ALGORITHM_CLASS_NAMES) == ALGOS
True
>>> algorithm_class("td3").__name__, algorithm_class("td3", "sbx").__module__
('TD3', 'sbx.td3.td3')
"""

from __future__ import annotations

__all__ = [
    "ALGORITHM_CLASS_NAMES",
    "BACKEND_PACKAGES",
    "algorithm_class",
    "backend_version",
    "limit_learner_threads",
    "policy_backend",
]

import importlib
import os
from collections.abc import Mapping
from typing import Any

from toolkit.errors import ToolkitInputError
from toolkit.rl.config import BACKENDS, LEGACY_BACKEND, SBX_ONLY_ALGOS, AgentConfig

#: ``algo`` name -> the class of that algorithm (by its name in either package).
ALGORITHM_CLASS_NAMES: dict[str, str] = {
    "sac": "SAC",
    "ddpg": "DDPG",
    "td3": "TD3",
    "crossq": "CrossQ",
}

#: Backend -> the Python package that holds its classes.
BACKEND_PACKAGES: dict[str, str] = {"sbx": "sbx", "sb3": "stable_baselines3"}

#: Backend -> its distribution on PyPI (for the version recorded with a policy).
_DISTRIBUTIONS = {"sbx": "sbx-rl", "sb3": "stable-baselines3"}


def algorithm_class(algo: str, backend: str = LEGACY_BACKEND) -> Any:
    """The class of an ``algo`` name (``sac``, ``ddpg``, ``td3``, ``crossq``) in a backend.

    ``backend`` defaults to ``"sb3"``, what this function returned before backends existed.
    ``Any``: the packages are imported lazily, here, not at module import.

    Raises
    ------
    ToolkitInputError
        For an unknown name or backend, or ``crossq`` on SB3 (which has none).

    Examples
    --------
    >>> algorithm_class("sac").__name__
    'SAC'
    >>> algorithm_class("ppo")
    Traceback (most recent call last):
    ...
    toolkit.errors.ToolkitInputError: unknown algo 'ppo'; known: sac, ddpg, td3, crossq
    >>> algorithm_class("crossq", "sb3")
    Traceback (most recent call last):
    ...
    toolkit.errors.ToolkitInputError: algo 'crossq' needs backend 'sbx' (SB3 has none)
    """
    name = ALGORITHM_CLASS_NAMES.get(algo)
    if name is None:
        known = ", ".join(ALGORITHM_CLASS_NAMES)
        raise ToolkitInputError(f"unknown algo {algo!r}; known: {known}")
    if backend not in BACKEND_PACKAGES:
        raise ToolkitInputError(f"unknown backend {backend!r}; known: {', '.join(BACKENDS)}")
    if algo in SBX_ONLY_ALGOS and backend != "sbx":
        raise ToolkitInputError(f"algo {algo!r} needs backend 'sbx' (SB3 has none)")
    return getattr(importlib.import_module(BACKEND_PACKAGES[backend]), name)


def policy_backend(meta: Mapping[str, Any]) -> str:
    """The backend a trained policy's metadata (``policy.json``) or checkpoint state names.

    Metadata without a ``backend`` key was written before backends existed, when every
    policy was an SB3 (torch) model: it means ``"sb3"``.

    Raises
    ------
    ToolkitInputError
        For a backend this version does not know.

    Examples
    --------
    >>> policy_backend({"algo": "sac", "backend": "sbx"}), policy_backend({"algo": "sac"})
    ('sbx', 'sb3')
    """
    backend = meta.get("backend", LEGACY_BACKEND)
    if backend not in BACKENDS:
        raise ToolkitInputError(
            f"policy metadata names an unknown backend {backend!r}; known: {', '.join(BACKENDS)}"
        )
    return str(backend)


def backend_version(backend: str) -> str | None:
    """The installed version of a backend's package (recorded with a policy).

    Examples
    --------
    >>> backend_version("sbx")  # doctest: +ELLIPSIS
    '0...'
    """
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(_DISTRIBUTIONS[backend])
    except PackageNotFoundError:  # pragma: no cover - both are dependencies
        return None


def limit_learner_threads(config: AgentConfig) -> None:
    """Prepare the process for the learner: keep it on ``learning.torch_threads`` threads
    (torch's intra-op pool; for SBX also XLA's CPU client when it is 1, unless ``XLA_FLAGS`` is
    set), since on a small shared CPU extra learner threads fight the simulation for the
    cores; for SBX, keep JAX's compilations on disk (:func:`_persistent_compilation_cache`).
    XLA reads its flags once, when JAX first starts in the process, so call this before
    (:func:`toolkit.rl.train.train` does).

    Examples
    --------
    >>> import torch
    >>> limit_learner_threads(AgentConfig(backend="sb3"))
    >>> torch.get_num_threads()
    1
    """
    import torch

    torch.set_num_threads(config.learning.torch_threads)
    if config.backend != "sbx":
        return
    if config.learning.torch_threads == 1:
        os.environ.setdefault(
            "XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
        )
    _persistent_compilation_cache()


def _persistent_compilation_cache() -> None:
    """JAX's compiled learner updates kept on disk under the toolkit's cache folder
    (``<cache>/jax``, :func:`toolkit.certify.verify_cache.cache_dir`), unless a folder is set
    already (``JAX_COMPILATION_CACHE_DIR``): the JIT warm-up of a process (about 10 s, far
    more under load) is then paid once per machine, not by every training, resume or sweep
    trial. JAX keys its entries by the computation, the flags and its own version.

    Every compilation is kept (unless ``JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS`` is set):
    JAX's default keeps only those that took a second or more, and each of the learner's
    70-odd (updates, action sampling, target updates) takes less on its own, so none was kept
    and every process compiled them all again (about 10 s of its start-up; a loaded executable
    computes the same floats as a compiled one)."""
    import jax

    from toolkit.certify.verify_cache import cache_dir

    if not getattr(jax.config, "jax_compilation_cache_dir", None):  # untyped JAX config
        jax.config.update("jax_compilation_cache_dir", str(cache_dir() / "jax"))
    if "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS" not in os.environ:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
