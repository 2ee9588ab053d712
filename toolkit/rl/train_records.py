"""What a training run records besides its checkpoints: the result, ``policy.json``, the logs.

:func:`toolkit.rl.train.train` returns a :class:`TrainResult`, writes the metadata sidecar
:func:`policy_metadata` beside ``policy.zip`` (at :func:`policy_metadata_path`) and logs
through :func:`run_logger` (SB3's CSV and TensorBoard writers on ``<run>/logs``; a resumed run
appends to ``progress.csv``). The names are re-exported by :mod:`toolkit.rl.train`, where they
lived before.

Examples
--------
>>> policy_metadata_path("runs/sac_x/policy.zip").name
'policy.json'
"""

from __future__ import annotations

import datetime as _dt
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from toolkit._provenance import __version__, dependency_versions
from toolkit.rl.algorithms import backend_version
from toolkit.rl.callbacks import Curriculum, GainGuard
from toolkit.rl.checkpoint import Checkpoint
from toolkit.rl.config import config_to_dict, updates_per_call
from toolkit.rl.env_factory import env_setting
from toolkit.rl.training_setup import TrainingSetup

__all__ = ["TrainResult", "policy_metadata", "policy_metadata_path", "run_logger"]


@dataclass(frozen=True)
class TrainResult:
    """What :func:`toolkit.rl.train.train` did.

    Examples
    --------
    >>> r = TrainResult(Path("run"), 64, 0, Path("run/policy.zip"), 0, 0, 1.5, None)
    >>> r.steps - r.start_step, r.policy_path.name
    (64, 'policy.zip')
    """

    run_dir: Path
    steps: int
    start_step: int
    policy_path: Path
    gain_violations: int
    terrain_level: int
    wall_s: float
    resumed_from: Path | None


def policy_metadata_path(policy: str | os.PathLike[str]) -> Path:
    """The metadata sidecar of a policy zip: ``x.zip -> x.json``.

    Examples
    --------
    >>> str(policy_metadata_path("data/policies/sac_x.zip"))
    'data/policies/sac_x.json'
    """
    p = Path(policy)
    return p.with_suffix(".json")


def policy_metadata(
    setup: TrainingSetup,
    done: int,
    guard: GainGuard,
    curriculum: Curriculum,
    expect: dict[str, Any],
    t0: float,
    ckpt: Checkpoint | None,
    start: int,
) -> dict[str, Any]:
    """``policy.json``: what the policy is, how it was trained, in which gain set.

    Parameters
    ----------
    setup : TrainingSetup
        The run's setup (config, env config, gain-set record).
    done : int
        Agent steps trained in total.
    guard, curriculum : GainGuard, Curriculum
        Their final state (violations and gains checked; terrain level and history).
    expect : dict
        The checkpoint expectations (``obs_shape``, ``action_shape`` are recorded).
    t0 : float
        ``time.perf_counter()`` at the start of the run (for ``wall_s``).
    ckpt : Checkpoint or None
        The checkpoint the run resumed from, at step ``start``.
    start : int
        The step the run started (or resumed) at.

    Examples
    --------
    >>> from toolkit.rl.config import SACConfig, EnvSection
    >>> setup = TrainingSetup.build(SACConfig(env=EnvSection(id="Pendulum-v1")))
    >>> expect = {"obs_shape": [3], "action_shape": [1]}
    >>> curriculum = Curriculum(0, 0, window=2, max_fall_rate=0.5, min_length_fraction=0.5,
    ...                         episode_steps=32)
    >>> meta = policy_metadata(setup, 64, setup.gain_guard(), curriculum, expect,
    ...                        time.perf_counter(), None, 0)
    >>> meta["env_id"], meta["steps"], meta["gain_set"], meta["resumed_from_step"]
    ('Pendulum-v1', 64, None, None)
    """
    config = setup.config
    record = setup.gain_set_record
    return {
        "algo": config.algo,
        "backend": config.backend,
        "backend_version": backend_version(config.backend),
        "updates_per_call": updates_per_call(config),
        "env_id": config.env.id,
        "setting": env_setting(setup.env_config),
        "env_config": setup.env_config_json(),
        "train_config": config_to_dict(config),
        "steps": done,
        "seed": config.seed,
        "train_terrain_seeds": "drawn per reset from [0, 10000); evaluation uses >= 10000",
        "gain_set": record.as_dict() if record is not None else None,
        "gain_violations": guard.violations,
        "gains_checked": guard.checked,
        "curriculum": curriculum.state(),
        "obs_shape": expect["obs_shape"],
        "action_shape": expect["action_shape"],
        "version": __version__,
        "versions": dependency_versions(),
        "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "wall_s": round(time.perf_counter() - t0, 1),
        "resumed_from_step": start if ckpt is not None else None,
    }


def run_logger(run_dir: Path, *, append: bool = False) -> Any:
    """SB3's logger on ``<run>/logs``; a resumed run appends to ``progress.csv`` (SB3's own CSV
    writer truncates it, losing the rows before the kill).

    Examples
    --------
    >>> import tempfile
    >>> logger = run_logger(Path(tempfile.mkdtemp()))
    >>> logger.record("train/x", 1.0); logger.dump(1)
    >>> Path(logger.dir, "progress.csv").read_text()
    'train/x\\n1.0\\n'
    >>> logger.close()
    """
    from stable_baselines3.common.logger import Logger, configure

    formats = ["csv"]
    try:
        import torch.utils.tensorboard  # noqa: F401

        formats.append("tensorboard")
    except ImportError:  # pragma: no cover - tensorboard is a dependency
        pass
    progress = run_dir / "logs" / "progress.csv"
    if not (append and progress.is_file() and progress.stat().st_size > 0):
        return configure(str(run_dir / "logs"), formats)
    logger = configure(str(run_dir / "logs"), [f for f in formats if f != "csv"])
    return Logger(logger.dir, [*logger.output_formats, _appending_csv(progress)])


def _appending_csv(path: Path) -> Any:
    """SB3's CSV writer continuing an existing ``progress.csv`` (its header read back)."""
    from stable_baselines3.common.logger import CSVOutputFormat

    text = path.read_text()
    if not text.endswith("\n"):  # a row torn by the kill: drop it, keep the whole ones
        path.write_text(text[: text.rfind("\n") + 1])
    fmt = CSVOutputFormat.__new__(CSVOutputFormat)  # its __init__ opens with "w+"
    # "r+": SB3 rewrites the file from the start when new keys appear, which needs a
    # readable, seekable file that is not truncated on open. The logger closes it.
    fmt.file = open(path, "r+")
    header = fmt.file.readline().rstrip("\n")
    fmt.keys = header.split(",") if header else []
    fmt.separator, fmt.quotechar = ",", '"'
    fmt.file.seek(0, os.SEEK_END)
    return fmt
