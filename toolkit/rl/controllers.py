"""Controllers to evaluate: fixed baselines, tuned baselines and trained policies.

A :class:`Controller` says which gains start an episode and where actions come from. The
loaders check what must match the evaluation before anything runs:

- :func:`fixed_controller`: ``hand`` (Kp 3, Ki 0, Kd 0.3, as on the real Solo12) or
  ``nominal`` (the certified margin-optimal gains);
- :func:`tuned_controller`: a ``sacpid tune`` file, refused when tuned with another
  feedforward setting or when its gains no longer lie inside its gain set;
- :func:`load_policy`: a model zip (SBX or SB3, as its metadata's ``backend`` says) with its
  ``.json`` sidecar, or an ONNX actor bundle (a shipped policy bundle of ``sacpid export
  --ship``, whose ``NAME.json`` is that sidecar; or a deploy bundle of ``sacpid export``,
  whose manifest records it), refused when trained with another feedforward setting;
- :func:`check_same_scenario`: every policy and tuned baseline must have been trained or tuned
  on the same robot, gait, start, termination and disturbances as the evaluation (the
  :data:`SCENARIO_FIELDS`), or comparing them says nothing.

Examples
--------
>>> fixed_controller("nominal").label
'nominal'
>>> "trot_speed" in SCENARIO_FIELDS
True
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.errors import ToolkitInputError
from toolkit.rl.algorithms import policy_backend

__all__ = [
    "BASELINES",
    "SCENARIO_FIELDS",
    "Controller",
    "check_same_scenario",
    "controller_env_config",
    "fixed_controller",
    "load_policy",
    "tuned_controller",
]

#: Fixed-gain baselines: ``name -> initial_gains`` of the env.
BASELINES = ("hand", "nominal")

#: EnvConfig fields that define the task rather than the controller: a policy or tuned
#: baseline from another robot, gait, start, termination rule or disturbance is not comparable.
#: (Reward weights, decision rate, grouping, delta bound and gain set belong to the controller:
#: they may differ, which is what ablations compare.)
SCENARIO_FIELDS = (
    "robot",
    "feedforward",
    "trot_speed",
    "trot_period",
    "step_height",
    "settle_s",
    "fall_height",
    "fall_angle",
    "push_force_n",
    "push_start_s",
    "push_interval_s",
    "push_duration_s",
)


@dataclass(frozen=True)
class Controller:
    """One controller to evaluate.

    Attributes
    ----------
    name : str
        ``hand``, ``nominal`` or a policy name (``sac``); several policies may share a name
        (training seeds), told apart by ``label``.
    label : str
        Unique label (``sac/seed0``).
    initial_gains : str or tuple
        Env ``initial_gains`` (``"nominal"`` for policies: they start there; one triple per
        action group for a tuned baseline).
    policy_path : Path or None
        The model zip of a policy (SB3's zip format, of the backend ``meta`` names), or the
        folder of its ONNX actor bundle (:attr:`onnx_path`).
    meta : dict
        A policy's metadata sidecar (empty for ``hand`` and ``nominal``); for a tuned baseline
        ``{"tuned": path, "env_config": the tuned env config}``.
    """

    name: str
    label: str
    initial_gains: str | tuple = "nominal"
    policy_path: Path | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def is_policy(self) -> bool:
        """Whether actions come from a trained policy."""
        return self.policy_path is not None

    @property
    def onnx_path(self) -> Path | None:
        """The bundle's ``actor.onnx`` of a policy read from a bundle, else ``None``."""
        p = self.policy_path
        return p / "actor.onnx" if p is not None and p.is_dir() else None

    @property
    def is_tuned(self) -> bool:
        """Whether this is a tuned fixed-gain baseline (``sacpid tune``)."""
        return "tuned" in self.meta


def fixed_controller(name: str) -> Controller:
    """A fixed-gain baseline: ``"hand"`` or ``"nominal"``.

    Examples
    --------
    >>> fixed_controller("hand").initial_gains
    'hand'
    """
    if name not in BASELINES:
        raise ToolkitInputError(f"unknown baseline {name!r}; known: {', '.join(BASELINES)}")
    return Controller(name, name, initial_gains=name)


def tuned_controller(name: str, path: str | Path, *, feedforward: str | None) -> Controller:
    """A tuned fixed-gain baseline from a ``sacpid tune`` file, setting checked.

    Raises
    ------
    ToolkitInputError
        On a bad name (empty, ``hand``/``nominal``), a missing or malformed file, or a file
        tuned with another feedforward setting than the evaluation's.
    """
    from toolkit.rl.baselines import load_tuned_gains

    if not name or name in BASELINES or "/" in name:
        raise ToolkitInputError(
            f"tuned baseline name {name!r} must be non-empty, without '/', and not "
            f"{' or '.join(BASELINES)} (use NAME=FILE, e.g. tuned=FILE)"
        )
    tuned = load_tuned_gains(path)
    _check_feedforward(f"tuned gains {path} were tuned", "them", tuned.feedforward, feedforward)
    gains = tuple(tuple(float(g) for g in row) for row in tuned.gains)
    meta = {"tuned": str(path), "env_config": dict(tuned.env_config), "labels": tuned.labels}
    controller = Controller(name, name, initial_gains=gains, meta=meta)
    _check_tuned_inside(controller, path)
    return controller


def _check_tuned_inside(controller: Controller, path: str | Path) -> None:
    """Refuse tuned gains that do not fit their grouping or lie outside their gain set (a
    re-certified set, say): projecting them would silently evaluate other gains."""
    from toolkit.envs.actions import GainActionMap, GainGrouping, resolve_gain_set
    from toolkit.robots import load_robot

    cfg = controller_env_config(controller)
    robot = load_robot(cfg.robot)
    gain_set = resolve_gain_set(cfg.gain_set, robot, legacy=cfg.legacy_gain_set)
    amap = GainActionMap(gain_set, GainGrouping.build(robot, gain_set, cfg.grouping))
    gains = np.asarray(controller.initial_gains, dtype=float)
    if gains.shape != amap.shape or not amap.contains(gains):
        raise ToolkitInputError(
            f"tuned gains {path} ({gains.shape[0]} groups) do not lie inside the gain set "
            f"{cfg.gain_set or 'provisional'} with grouping {cfg.grouping!r} "
            f"({amap.shape[0]} groups); tune again against the current gain set"
        )


def load_policy(spec: str, *, feedforward: str | None) -> Controller:
    """A policy from ``[NAME=]PATH``, setting checked.

    ``PATH`` is a model zip with its ``.json`` sidecar (the metadata's ``backend`` says which
    package loads it, SBX or SB3; metadata without one was written before backends existed, by
    SB3), or an ONNX actor bundle (its folder, ``manifest.json`` or ``actor.onnx``): a policy
    bundle, whose ``NAME.json`` is the zip's sidecar byte for byte, or a deploy bundle, whose
    manifest records the metadata (:func:`toolkit.deploy.policy.policy_source`). The metadata
    (training setting, env config, gain set, legacy acknowledgement, algo, seed) is checked
    the same way whichever file holds it.

    Raises
    ------
    ToolkitInputError
        When the zip or bundle or its metadata is missing or malformed (not a zip, truncated,
        no model of its backend inside, a bundle file whose hash differs from its manifest's,
        metadata not JSON, an unknown algo or backend), or the policy was trained in another
        setting (feedforward) than the one asked.

    Examples
    --------
    >>> load_policy("sac=data/policies/sac_paper", feedforward=None).label
    'sac/seed1'
    """
    from toolkit.deploy.policy import deploy_bundle_metadata, policy_source

    name, _, path = spec.rpartition("=")
    src = policy_source(path)
    p = src.path
    if src.kind == "deploy":
        meta = deploy_bundle_metadata(p)
        _check_metadata(meta, p / "manifest.json")
    else:
        assert src.metadata is not None
        if not src.metadata.is_file():
            raise ToolkitInputError(f"policy {p} has no metadata file {src.metadata}")
        meta = _read_policy_metadata(p, src.metadata)
    if src.kind == "zip":
        _check_policy_zip(p, policy_backend(meta))
    trained_ff = (meta.get("setting") or {}).get("feedforward", "missing")
    _check_feedforward(f"policy {p} was trained", "it", trained_ff, feedforward)
    name = name or meta.get("algo", p.stem)
    label = f"{name}/seed{meta.get('seed', '?')}"
    return Controller(name, label, "nominal", p, meta)


#: Members every model zip of a backend holds: ``data``, the pickled constructor arguments
#: both read first; SB3 keeps the network weights in ``policy.pth``, SBX (JAX) pickles its
#: parameters into ``data``.
_MODEL_MEMBERS: dict[str, tuple[str, ...]] = {"sb3": ("data", "policy.pth"), "sbx": ("data",)}
_BACKEND_NAMES = {"sb3": "a stable-baselines3", "sbx": "an SBX"}


def _check_policy_zip(p: Path, backend: str) -> None:
    """Refuse a file the backend cannot load (not a zip, truncated, a member corrupt, not a
    model) now, in one line, rather than in a traceback after the baselines ran."""
    import zipfile

    try:
        with zipfile.ZipFile(p) as zf:
            names = set(zf.namelist())
            missing = [m for m in _MODEL_MEMBERS[backend] if m not in names]
            if missing:
                raise ToolkitInputError(
                    f"policy {p} is not {_BACKEND_NAMES[backend]} model (no "
                    f"{', '.join(missing)} in the zip)"
                )
            bad = zf.testzip()
    except (zipfile.BadZipFile, EOFError, OSError, ValueError) as exc:
        raise ToolkitInputError(f"policy {p} is not a readable zip file ({exc})") from None
    if bad is not None:
        raise ToolkitInputError(f"policy {p} is corrupt: member {bad} fails its CRC check")


def _read_policy_metadata(p: Path, meta_path: Path) -> dict[str, Any]:
    """The ``.json`` sidecar of a policy, its shape and algorithm checked."""
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ToolkitInputError(f"policy metadata {meta_path} is not valid JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise ToolkitInputError(f"policy metadata {meta_path} must be a JSON object")
    _check_metadata(meta, meta_path)
    return meta


def _check_metadata(meta: dict[str, Any], meta_path: Path) -> None:
    """The algorithm, env config and backend of a policy's metadata."""
    from toolkit.rl.config import ALGOS, BACKENDS

    if meta.get("algo") not in ALGOS:
        raise ToolkitInputError(
            f"policy metadata {meta_path}: unknown algo {meta.get('algo')!r}; "
            f"known: {', '.join(ALGOS)}"
        )
    if not isinstance(meta.get("env_config"), dict):
        raise ToolkitInputError(f"policy metadata {meta_path} has no 'env_config' table")
    if meta.get("backend", "sb3") not in BACKENDS:  # no key: written before backends, by SB3
        raise ToolkitInputError(
            f"policy metadata {meta_path}: unknown backend {meta['backend']!r}; "
            f"known: {', '.join(BACKENDS)}"
        )


def _check_feedforward(what: str, pronoun: str, have: Any, want: str | None) -> None:
    """Refuse a controller made in another feedforward setting than the evaluation's."""
    if have == want:
        return
    wanted = "with feedforward" if want else "without feedforward (--feedforward absent)"
    had = f"feedforward={have!r}" if have else "without feedforward"
    raise ToolkitInputError(
        f"{what} {had}; refusing to evaluate {pronoun} {wanted}: "
        f"{'drop' if have is None else 'add'} --feedforward"
    )


def controller_env_config(controller: Controller) -> Any:
    """The env config a policy trained in, or a tuned baseline was tuned in (its metadata).

    The metadata is the acknowledgement of a legacy gain set the artefact was made in: files
    written before ``legacy_gain_set`` existed (the shipped policies and baselines) count as
    acknowledged; newer ones record the value their training or tuning ran with.
    """
    from toolkit.envs import EnvConfig
    from toolkit.envs.config import FLAT_FIELDS

    d = dict(controller.meta["env_config"])
    d.setdefault("legacy_gain_set", True)
    if isinstance(d.get("initial_gains"), list):
        d["initial_gains"] = tuple(d["initial_gains"])
    known = FLAT_FIELDS
    return EnvConfig(**{k: v for k, v in d.items() if k in known})


def check_same_scenario(controllers: Sequence[Controller], base: Any) -> None:
    """Refuse policies or tuned baselines whose task differs from the evaluation's.

    Parameters
    ----------
    controllers : sequence of Controller
    base : EnvConfig
        The evaluation's env config (that of the fixed baselines).

    Raises
    ------
    ToolkitInputError
        Naming the controller, each differing field of :data:`SCENARIO_FIELDS` and both
        values.
    """
    for c in controllers:
        if not (c.is_policy or c.is_tuned):
            continue
        cfg = controller_env_config(c)
        diff = [
            f"{f}={getattr(cfg, f)!r} (evaluation: {getattr(base, f)!r})"
            for f in SCENARIO_FIELDS
            if getattr(cfg, f) != getattr(base, f)
        ]
        if diff:
            what = "tuned baseline" if c.is_tuned else "policy"
            src = c.meta.get("tuned") if c.is_tuned else c.policy_path
            raise ToolkitInputError(
                f"{what} {c.label} ({src}) comes from another task than the evaluation: "
                f"{'; '.join(diff)}; evaluate it on its own"
            )
