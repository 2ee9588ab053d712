"""``sacpid export --ship``: a trained policy zip as a small policy bundle for the repository.

:func:`ship_policy` writes the folder ``out`` (``NAME`` = its name; built in a temporary
sibling and renamed, so a failure leaves nothing half-written):

- ``actor.onnx``: the deterministic actor (:mod:`toolkit.deploy.actor`; about 100 kB for a
  128x128 MLP, where the zip with critics, target networks and optimiser state is 1.3 MB);
- ``NAME.json``: the zip's metadata sidecar, byte for byte;
- ``NAME.csv``: its training curve (``x.csv`` beside ``x.zip``, else the run's
  ``episodes.csv``), byte for byte;
- ``manifest.json``: the files' SHA-256, the source zip's SHA-256, and the **parity check**:
  the zip's own deterministic ``predict`` drives a real episode of its recorded env config
  (PyBullet), and on the observations recorded there the ONNX actor's actions (one by one
  and batched) must equal the zip's within ``1e-5``, or nothing is written; the largest
  error is recorded.

Resuming a training run needs its zip (``runs/NAME``, git-ignored): shipping does not touch it.

Examples
--------
>>> ship_policy("no/such.zip", "out")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
toolkit.errors.ToolkitInputError: policy not found: no/such.zip
"""

from __future__ import annotations

__all__ = ["PARITY_DECISIONS", "PARITY_SEED", "PARITY_TOLERANCE", "ship_policy"]

import datetime as _dt
import hashlib
import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from toolkit._io import atomic_replace_dir, plain_json
from toolkit._provenance import __version__, code_commit, dependency_versions
from toolkit.deploy.actor import actor_onnx, check_backend, read_actor
from toolkit.deploy.policy import POLICY_BUNDLE_FORMAT, POLICY_BUNDLE_VERSION, OnnxPolicy
from toolkit.deploy.runtime import file_sha256
from toolkit.errors import ToolkitInputError

#: Decisions of the recorded parity episode (2 s at 50 Hz), its reset seed (a training-range
#: seed: no held-out episode is looked at), and the largest action difference accepted.
PARITY_DECISIONS = 100
PARITY_SEED = 7
PARITY_TOLERANCE = 1e-5


def ship_policy(
    policy: str | Path, out: str | Path, *, command: str = "", decisions: int = PARITY_DECISIONS
) -> dict[str, Any]:
    """Write the policy bundle of the zip ``policy`` (with its ``.json`` sidecar and training
    curve) into the new folder ``out``; returns the manifest.

    Raises
    ------
    ToolkitInputError
        A missing or unreadable zip, metadata or curve; ``out`` an existing non-empty folder,
        a file, or in a missing folder; an actor the exporter does not write; ONNX actions
        that differ from the zip's by more than :data:`PARITY_TOLERANCE`.

    Examples
    --------
    >>> ship_policy("data/policies/sac_paper", "out")  # a bundle already  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    toolkit.errors.ToolkitInputError: policy data/policies/sac_paper is a folder: --ship ...
    """
    from toolkit.deploy.export import _check_target, _metadata

    commit = code_commit()
    pol, target = Path(policy), Path(out)
    if pol.is_dir():
        raise ToolkitInputError(f"policy {pol} is a folder: --ship converts a model zip")
    if not pol.is_file():
        raise ToolkitInputError(f"policy not found: {pol}")
    meta_path = pol.with_suffix(".json")
    meta = _metadata(pol, meta_path)
    check_backend(pol, meta)
    curve = next((c for c in (pol.with_suffix(".csv"), pol.parent / "episodes.csv")
                  if c.is_file()), None)  # fmt: skip
    if curve is None:
        raise ToolkitInputError(
            f"policy {pol} has no training curve ({pol.with_suffix('.csv').name} or "
            "episodes.csv beside it)"
        )
    _check_target(target)
    name = target.name
    weights = read_actor(pol, meta)
    onnx_bytes = actor_onnx(weights)
    with atomic_replace_dir(target) as tmp:  # the empty target (checked) gets the bundle
        (tmp / "actor.onnx").write_bytes(onnx_bytes)
        parity = _parity(pol, meta, tmp / "actor.onnx", decisions)
        if not parity["max_abs_error"] <= PARITY_TOLERANCE:
            raise ToolkitInputError(
                f"policy {pol}: the ONNX actor differs from the zip's deterministic predict by "
                f"{parity['max_abs_error']:.3g} (> {PARITY_TOLERANCE:g}); nothing shipped"
            )
        shutil.copyfile(meta_path, tmp / f"{name}.json")
        shutil.copyfile(curve, tmp / f"{name}.csv")
        files = {f: {"sha256": file_sha256(tmp / f)}
                 for f in ("actor.onnx", f"{name}.json", f"{name}.csv")}  # fmt: skip
        if files[f"{name}.json"]["sha256"] != file_sha256(meta_path):
            raise ToolkitInputError(f"policy metadata {meta_path} changed while it was copied")
        manifest = {
            "format": POLICY_BUNDLE_FORMAT,
            "format_version": POLICY_BUNDLE_VERSION,
            "toolkit_version": __version__,
            "versions": dependency_versions(),
            "provenance": {
                "command": command or f"sacpid export --ship --policy {pol} --out {out}",
                "code_commit": commit,
                "created_utc": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
                "seed": meta.get("seed"),
                "config": f"{name}.json: the policy's training metadata (env and train config)",
            },
            "files": files,
            "metadata": f"{name}.json",
            "curve": f"{name}.csv",
            "policy": {
                "source": str(pol),
                "sha256": file_sha256(pol),
                "bytes": pol.stat().st_size,
                "curve_source": str(curve),
                "algo": meta.get("algo"),
                "backend": meta.get("backend", "sb3"),
                "steps": meta.get("steps"),
                "seed": meta.get("seed"),
                "setting": meta.get("setting"),
                "deterministic": "tanh of the actor's mean, rescaled to the action box",
                "not_shipped": "critics, target networks, optimiser and entropy state: "
                "resuming training needs the run's zip (runs/NAME)",
            },
            "actor": {
                "obs_size": weights.obs_size,
                "action_size": weights.action_size,
                "hidden": [int(w.shape[0]) for w, _ in weights.layers[:-1]],
                "activations": list(weights.activations),
                "bytes": len(onnx_bytes),
            },
            "parity": parity,
        }
        text = json.dumps(plain_json(manifest), indent=2, allow_nan=False) + "\n"
        (tmp / "manifest.json").write_text(text)
    return manifest


def _parity(pol: Path, meta: dict[str, Any], onnx: Path, decisions: int) -> dict[str, Any]:
    """The zip's predict against the ONNX actor on observations of a real episode that the
    zip's own deterministic actions drive (a fall resets with the next seed)."""
    from toolkit.envs.gain_tuning import Solo12GainTuningEnv
    from toolkit.rl.algorithms import algorithm_class, policy_backend
    from toolkit.rl.controllers import Controller, controller_env_config

    model = algorithm_class(str(meta["algo"]), policy_backend(meta)).load(str(pol), device="cpu")
    env = Solo12GainTuningEnv(controller_env_config(Controller("p", "p", meta=meta)))
    seed, resets = PARITY_SEED, 0
    try:
        obs, _ = env.reset(seed=seed)
        seen = [obs]
        while len(seen) < max(1, int(decisions)):
            obs, _, terminated, truncated, _ = env.step(model.predict(obs, deterministic=True)[0])
            seen.append(obs)
            if terminated or truncated:
                resets += 1
                obs, _ = env.reset(seed=seed + resets)
                seen.append(obs)
    finally:
        env.close()
    batch = np.stack(seen).astype(np.float32)
    want = np.stack([model.predict(o, deterministic=True)[0] for o in batch])
    want_batch = model.predict(batch, deterministic=True)[0]
    actor = OnnxPolicy(onnx)
    single = np.stack([actor.predict(o, deterministic=True)[0] for o in batch])
    batched = actor.predict(batch, deterministic=True)[0]
    err_single = float(np.max(np.abs(single.astype(np.float64) - want)))
    err_batch = float(np.max(np.abs(batched.astype(np.float64) - want_batch)))
    return {
        "what": "max |ONNX action - zip predict(obs, deterministic=True)| on the observations of "
        "an episode of the policy's env config driven by the zip's own actions",
        "observations": int(batch.shape[0]),
        "episode_seed": seed,
        "resets": resets,
        "observations_sha256": hashlib.sha256(batch.tobytes()).hexdigest(),
        "single_max_abs_error": err_single,
        "batch_max_abs_error": err_batch,
        "max_abs_error": max(err_single, err_batch),
        "max_abs_action": float(np.max(np.abs(want))),
        "tolerance": PARITY_TOLERANCE,
    }
