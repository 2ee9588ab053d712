"""Training an off-policy agent (SAC by default) that adapts PID gains, with resume.

:func:`train` resolves the run's :class:`~toolkit.rl.training_setup.TrainingSetup` once
(env config, gain set, its file hash), then builds the vectorised env (``DummyVecEnv`` for one
worker, ``SubprocVecEnv`` for more), the model of the config's backend (SBX in JAX by default,
or stable-baselines3 with torch: ``SAC`` with automatic entropy tuning, ``CrossQ`` (SBX only),
or ``DDPG`` / ``TD3`` with Gaussian action noise, :mod:`toolkit.rl.algorithms`) with
``gradient_steps x workers`` updates per learner call
(:func:`~toolkit.rl.config.updates_per_call`), the callbacks of :mod:`toolkit.rl.callbacks`,
and learns until ``config.steps`` agent steps in total. A run directory holds::

    config.json      the SACConfig (resume reads it when no config is given)
    episodes.csv     one row per finished episode: the learning curve
    logs/            SB3 logger output: progress.csv and TensorBoard events
    checkpoints/     atomic checkpoints (toolkit.rl.checkpoint), the newest few
    policy.zip       the final model (an SB3-format zip of either backend)
    policy.json      its metadata: algo, backend, training setting (feedforward), env config,
                     budget, seed, gain-set guard count, curriculum history, version, date

``policy.zip`` and ``policy.json`` are written as a pair
(:func:`~toolkit.rl.checkpoint.write_policy_pair`: temp names, fsync, the sidecar renamed
last), so a reader never sees a zip beside another zip's metadata. Temp files a killed run
left are removed on start and resume; checkpoints refused on resume are set aside
(``refused-step_*``) so that pruning keeps the valid ones; ``logs/progress.csv`` is appended
to on resume.

The result, ``policy.json`` and the logger are :mod:`toolkit.rl.train_records` (re-exported
here); shipping a run's ``policy.zip`` is ``sacpid export --ship``
(:func:`toolkit.deploy.ship.ship_policy`).

With ``resume=True`` the newest checkpoint that verifies is loaded (model, replay buffer,
curriculum, guard counts, step count) and training continues to ``config.steps``; killing the
process loses at most one checkpoint interval.

Examples
--------
>>> import tempfile
>>> from toolkit.rl.config import SACConfig, EnvSection, LearningConfig, CheckpointConfig
>>> # backend sb3, the torch reference: no JIT warm-up in a doctest (the default is "sbx")
>>> cfg = SACConfig(steps=64, backend="sb3",
...                 env=EnvSection(id="Pendulum-v1", max_episode_steps=32),
...                 learning=LearningConfig(learning_starts=32, batch_size=16, net_arch=(8,)),
...                 checkpoint=CheckpointConfig(interval=32))
>>> res = train(cfg, tempfile.mkdtemp())
>>> res.steps, res.start_step, res.gain_violations
(64, 0, 0)
"""

from __future__ import annotations

import json
import os
import tempfile
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from toolkit._io import atomic_write_text
from toolkit._provenance import __version__
from toolkit.errors import ToolkitInputError
from toolkit.rl.algorithms import algorithm_class, limit_learner_threads
from toolkit.rl.callbacks import (
    CheckpointEveryCallback,
    Curriculum,
    CurriculumCallback,
    ExactBudgetCallback,
    GainGuard,
    GainGuardCallback,
    TrainingLogCallback,
)
from toolkit.rl.checkpoint import (
    Checkpoint,
    CheckpointError,
    clean_temp_files,
    load_latest,
    set_aside_refused,
    write_checkpoint,
    write_policy_pair,
)
from toolkit.rl.config import (
    SACConfig,
    config_from_dict,
    config_hash,
    config_to_dict,
    updates_per_call,
)
from toolkit.rl.env_factory import env_config, make_env
from toolkit.rl.train_records import (  # TrainResult and policy_metadata_path lived here
    TrainResult,
    policy_metadata,
    policy_metadata_path,
    run_logger,
)
from toolkit.rl.training_setup import GainSetRecord, TrainingSetup, gain_set_checker

__all__ = [
    "GainSetRecord",
    "TrainResult",
    "TrainingSetup",
    "build_model",
    "gain_set_checker",
    "load_run_config",
    "make_vec_env",
    "policy_metadata_path",
    "train",
]


def load_run_config(run_dir: str | os.PathLike[str]) -> SACConfig:
    """The :class:`SACConfig` stored in a run directory (a ``config.json`` without a
    ``backend`` key was written before backends existed: an SB3 run)."""
    p = Path(run_dir) / "config.json"
    if not p.is_file():
        raise ToolkitInputError(f"not a training run (no config.json): {run_dir}")
    try:
        data = json.loads(p.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ToolkitInputError(f"run config {p} is not valid JSON ({exc})") from None
    return config_from_dict(data)


def make_vec_env(config: SACConfig, start_level: int):
    """The training ``VecEnv``: ``config.workers`` Monitor-wrapped envs on training seeds."""
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    section = config.env
    overrides: dict[str, Any] = {}
    if env_config(section) is not None:
        overrides["terrain_level"] = start_level

    def factory():
        return Monitor(make_env(section, **overrides))

    fns = [factory] * config.workers
    vec = (
        DummyVecEnv(fns)
        if config.workers == 1
        else SubprocVecEnv(fns, start_method="forkserver" if os.name != "nt" else "spawn")
    )
    vec.seed(config.seed * 1000)
    return vec


def build_model(config: SACConfig, vec_env):
    """A fresh model (SAC, DDPG, TD3 or CrossQ) of the config's backend on ``vec_env``.

    ``gradient_steps x workers`` updates run per learner call (one call every ``train_freq``
    vector steps), so that the updates per transition do not depend on the workers. SBX gets
    the critic's learning rate explicitly (its DDPG defaults to another one than the actor's,
    SB3 uses one for both); CrossQ has no target network, hence no ``tau``.
    """
    cls = algorithm_class(config.algo, config.backend)
    ln = config.learning
    kwargs: dict[str, Any] = dict(
        learning_rate=ln.learning_rate,
        buffer_size=ln.buffer_size,
        learning_starts=ln.learning_starts,
        batch_size=ln.batch_size,
        gamma=ln.gamma,
        train_freq=ln.train_freq,
        gradient_steps=updates_per_call(config),
        policy_kwargs={"net_arch": list(ln.net_arch)},
        seed=config.seed,
        device=ln.device,
        verbose=0,
    )
    if config.algo != "crossq":
        kwargs["tau"] = ln.tau
    if config.backend == "sbx":
        kwargs["qf_learning_rate"] = ln.learning_rate
    if config.algo in ("sac", "crossq"):
        kwargs.update(ent_coef=ln.ent_coef, target_entropy=ln.target_entropy)
    else:
        from stable_baselines3.common.noise import NormalActionNoise

        n = int(np.prod(vec_env.action_space.shape))
        kwargs["action_noise"] = NormalActionNoise(np.zeros(n), ln.action_noise_sigma * np.ones(n))
    return cls("MlpPolicy", vec_env, **kwargs)


def _expectations(config: SACConfig, vec_env) -> dict[str, Any]:
    return {
        "algo": config.algo,
        "backend": config.backend,
        "env_id": config.env.id,
        "config_hash": config_hash(config),
        "obs_shape": list(vec_env.observation_space.shape),
        "action_shape": list(vec_env.action_space.shape),
    }


def train(
    config: SACConfig,
    run_dir: str | os.PathLike[str],
    *,
    resume: bool = False,
    progress_bar: bool = False,
    verbose: int = 0,
) -> TrainResult:
    """Train (or resume) one run; returns a :class:`TrainResult`.

    The steps: resolve the :class:`TrainingSetup` once; build the curriculum and the gain
    guard; on resume, load the newest checkpoint that verifies (and check its gain set); build
    or load the model on the training ``VecEnv``; learn with the callbacks, checkpointing;
    save the policy and its metadata.

    Parameters
    ----------
    config : SACConfig
    run_dir : path-like
        The run directory (created).
    resume : bool
        Continue from the newest verified checkpoint of ``run_dir`` (a refused checkpoint
        falls back to the previous one; none at all raises).
    progress_bar : bool
        Show SB3's progress bar.
    verbose : int
        Print curriculum climbs and guard violations.
    """
    limit_learner_threads(config)
    t0 = time.perf_counter()
    run = Path(run_dir)
    run.mkdir(parents=True, exist_ok=True)
    clean_temp_files(run)
    setup = TrainingSetup.build(config)
    curriculum = _curriculum(setup)
    guard = setup.gain_guard()
    ckpt = _resume_checkpoint(setup, run, curriculum, guard) if resume else None
    vec_env = make_vec_env(config, curriculum.level)
    expect = _expectations(config, vec_env)
    model = _model(config, vec_env, ckpt)
    start = int(model.num_timesteps)
    atomic_write_text(run / "config.json", json.dumps(config_to_dict(config), indent=2))
    model.set_logger(run_logger(run, append=ckpt is not None))
    save = _checkpoint_writer(setup, run, model, expect, curriculum, guard)
    callbacks = [
        GainGuardCallback(guard, verbose),
        TrainingLogCallback(run / "episodes.csv", resume_step=start, verbose=verbose),
        CheckpointEveryCallback(config.checkpoint.interval, save, verbose),
    ]
    if setup.env_config is not None:
        callbacks.insert(0, CurriculumCallback(curriculum, verbose))
    remaining = config.steps - start
    if remaining % (config.learning.train_freq * config.workers):  # not whole rollouts
        callbacks.append(
            ExactBudgetCallback(
                config.steps, train_freq=config.learning.train_freq,
                updates=updates_per_call(config),
            )
        )  # fmt: skip
    try:
        if remaining > 0:
            model.learn(
                total_timesteps=remaining,
                callback=callbacks,
                reset_num_timesteps=False,
                progress_bar=progress_bar,
                log_interval=1,
            )
        _configured_schedule(model, config)  # as configured again (the budget's last rollout)
        done = int(model.num_timesteps)
        save(done)  # (re)written after the last gradient step: it equals policy.zip
    finally:
        vec_env.close()
    policy = run / "policy.zip"
    meta = policy_metadata(setup, done, guard, curriculum, expect, t0, ckpt, start)
    write_policy_pair(policy, lambda p: model.save(p), json.dumps(meta, indent=2))
    return TrainResult(
        run,
        done,
        start,
        policy,
        guard.violations,
        curriculum.level,
        time.perf_counter() - t0,
        ckpt.path if ckpt is not None else None,
    )


def _curriculum(setup: TrainingSetup) -> Curriculum:
    """The terrain curriculum of the config (level 0 throughout when disabled)."""
    c = setup.config.curriculum
    return Curriculum(
        c.start_level if c.enabled else 0,
        setup.max_terrain_level if c.enabled else 0,
        window=c.window,
        max_fall_rate=c.max_fall_rate,
        min_length_fraction=c.min_length_fraction,
        episode_steps=setup.config.env.max_episode_steps,
    )


def _resume_checkpoint(
    setup: TrainingSetup, run: Path, curriculum: Curriculum, guard: GainGuard
) -> Checkpoint:
    """The newest checkpoint of ``run`` that verifies against the config (its gain set
    unchanged); the curriculum and the guard continue from its state."""
    probe = make_vec_env(setup.config, 0)
    expect = _expectations(setup.config, probe)
    probe.close()
    ckpt = load_latest(run, expect)
    _check_gain_set_unchanged(ckpt, setup)
    set_aside_refused(run, ckpt)
    curriculum.load_state(ckpt.state["curriculum"])
    guard.load_state(ckpt.state.get("guard", {}))
    return ckpt


def _model(config: SACConfig, vec_env, ckpt: Checkpoint | None):
    """The checkpoint's model (and replay buffer) on ``vec_env``, or a fresh one."""
    if ckpt is None:
        return build_model(config, vec_env)
    cls = algorithm_class(config.algo, config.backend)
    model = cls.load(ckpt.model_path, env=vec_env, device=config.learning.device)
    if ckpt.replay_buffer_path.is_file():
        model.load_replay_buffer(ckpt.replay_buffer_path)
    model.num_timesteps = ckpt.step
    _configured_schedule(model, config)
    return model


def _configured_schedule(model: Any, config: SACConfig) -> None:
    """``train_freq`` and ``gradient_steps x workers`` of the config on a model: after the
    budget's shortened last rollout (:class:`~toolkit.rl.callbacks.ExactBudgetCallback`), and
    on a model loaded from a checkpoint, which a shortened rollout may have saved (or an older
    version, which did not multiply by the workers)."""
    from stable_baselines3.common.type_aliases import TrainFreq, TrainFrequencyUnit

    model.train_freq = TrainFreq(config.learning.train_freq, TrainFrequencyUnit.STEP)
    model.gradient_steps = updates_per_call(config)


def _checkpoint_writer(
    setup: TrainingSetup,
    run: Path,
    model: Any,
    expect: dict[str, Any],
    curriculum: Curriculum,
    guard: GainGuard,
) -> Callable[[int], None]:
    """``save(step)``: an atomic checkpoint of the model, its replay buffer and the run state."""

    def save(step: int) -> None:
        files: dict[str, Path] = {"model.zip": _temp(run, ".zip")}
        try:
            model.save(files["model.zip"])
            if hasattr(model, "replay_buffer") and model.replay_buffer is not None:
                files["replay_buffer.pkl"] = _temp(run, ".pkl")
                model.save_replay_buffer(files["replay_buffer.pkl"])
            state = {
                **expect,
                "curriculum": curriculum.state(),
                "guard": guard.state(),
                "gain_set_sha256": setup.gain_set_sha256,
                "version": __version__,
            }
            keep = setup.config.checkpoint.keep_last
            write_checkpoint(run, step, files, state, keep_last=keep)
        finally:  # moved into the checkpoint on success; removed on any failure
            for tmp in files.values():
                tmp.unlink(missing_ok=True)

    return save


def _temp(run: Path, suffix: str) -> Path:
    """A temp file in the run folder (same file system: moved, not copied, into a checkpoint);
    named ``.tmp-*`` so that :func:`clean_temp_files` finds what a kill left."""
    fd, name = tempfile.mkstemp(prefix=".tmp-ckpt-", suffix=suffix, dir=run)
    os.close(fd)
    return Path(name)


def _check_gain_set_unchanged(ckpt: Checkpoint, setup: TrainingSetup) -> None:
    """Refuse to resume when the gain-set file changed since the checkpoint (re-certified, say):
    the policy and replay buffer were learnt in the old set, and the config hash only sees the
    file's path."""
    if "gain_set_sha256" not in ckpt.state:
        warnings.warn(
            f"checkpoint {ckpt.path.name} predates gain-set hashing: whether its gain set is "
            "the current file cannot be checked",
            stacklevel=3,
        )
        return
    have = ckpt.state["gain_set_sha256"]
    want = setup.gain_set_sha256
    if have != want:
        path = getattr(setup.env_config, "gain_set", None)
        raise CheckpointError(
            f"checkpoint {ckpt.path.name} was trained in another gain set than the current "
            f"{path or 'provisional'} (SHA-256 {str(have)[:12]} then, {str(want)[:12]} now): "
            "start a new run (--out) instead of resuming"
        )
