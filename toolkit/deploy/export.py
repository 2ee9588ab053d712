"""``sacpid export``'s work: a trained policy and its certified gain set as a deploy bundle.

:func:`export_bundle` writes, into a new folder (built in a temporary sibling and renamed, so
that a failure leaves nothing half-written):

- ``actor.onnx``: the deterministic actor (:mod:`toolkit.deploy.actor`);
- ``gainset.json``: the certified gain-set file the policy trained in, copied byte for byte
  (its SHA-256 equal to the one the policy's metadata recorded, checked before and after);
- ``manifest.json``: the observation layout and scaling (:mod:`toolkit.envs.observation`,
  from the policy's recorded env config), the action mapping and boxes, the rates, the phase
  schedule (the gait's clock and the certificate's phase hold), the fallback, the hashes of
  policy, metadata, gain set and config, the toolkit version and the provenance.

:class:`toolkit.deploy.SafeGainScheduler` reads the bundle with numpy and onnxruntime only.

Examples
--------
>>> export_bundle("no/such.zip", "data/gainsets/solo12_scheduled.json", "out")
... # doctest: +ELLIPSIS
Traceback (most recent call last):
...
toolkit.errors.ToolkitInputError: policy not found: no/such.zip
"""

from __future__ import annotations

__all__ = ["export_bundle", "observation_parts"]

import datetime as _dt
import hashlib
import json
import os
import shutil
from pathlib import Path
from typing import Any

from toolkit._io import atomic_replace_dir, plain_json
from toolkit._provenance import __version__, code_commit, dependency_versions
from toolkit.deploy.actor import actor_onnx, check_backend, read_actor
from toolkit.deploy.runtime import BUNDLE_FORMAT, BUNDLE_VERSION, file_sha256
from toolkit.errors import ToolkitInputError


def export_bundle(
    policy: str | Path, gainset: str | Path, out: str | Path, *, command: str = ""
) -> dict[str, Any]:
    """Write the deploy bundle of ``policy`` (a zip with its ``.json`` metadata, or a policy
    bundle of ``sacpid export --ship``, whose actor is copied) and the certified gain set
    ``gainset`` into the new folder ``out``; returns the manifest.

    Raises
    ------
    ToolkitInputError
        A missing or unreadable policy, metadata or gain set; a gain set other than the one
        the policy trained in (its recorded SHA-256 differs) or not certified; ``out`` an
        existing non-empty folder, a file, or in a missing folder; an actor the exporter
        does not write.
    """
    from toolkit.deploy.policy import load_policy_manifest, policy_source

    commit = code_commit()
    gs_path, target = Path(gainset), Path(out)
    src = policy_source(policy)
    pol = src.path
    if src.kind == "deploy":
        raise ToolkitInputError(f"policy {pol} is a deploy bundle already; export its source")
    meta_path = src.metadata
    assert meta_path is not None
    if src.kind == "bundle":
        from toolkit.rl.controllers import _read_policy_metadata

        meta = _read_policy_metadata(pol, meta_path)
        source = load_policy_manifest(pol)["policy"]
    else:
        meta = _metadata(pol, meta_path)
        source = {"sha256": file_sha256(pol)}
    check_backend(pol, meta)
    if not gs_path.is_file():
        raise ToolkitInputError(f"gain-set file not found: {gs_path}")
    recorded = (meta.get("gain_set") or {}).get("sha256")
    gs_sha = file_sha256(gs_path)
    if recorded != gs_sha:
        raise ToolkitInputError(
            f"gain set {gs_path} (SHA-256 {gs_sha[:12]}...) is not the one policy {pol} "
            f"trained in ({(meta.get('gain_set') or {}).get('path')}, "
            f"{str(recorded)[:12]}...)"
        )
    _check_target(target)
    env_config = dict(meta["env_config"], gain_set=str(gs_path))
    manifest_body = _describe(env_config, meta)
    if src.kind == "bundle":  # the shipped actor itself (checked against the zip once)
        assert src.onnx is not None
        onnx_bytes = src.onnx.read_bytes()
        obs_size = _onnx_obs_size(onnx_bytes)
    else:
        weights = read_actor(pol, meta)
        onnx_bytes, obs_size = actor_onnx(weights), weights.obs_size
    if obs_size != manifest_body["observation"]["size"]:
        raise ToolkitInputError(
            f"policy {pol}: its actor reads {obs_size} observations, its env config "
            f"{manifest_body['observation']['size']}"
        )
    recorded_config = meta["env_config"]
    manifest = {
        "format": BUNDLE_FORMAT,
        "format_version": BUNDLE_VERSION,
        "toolkit_version": __version__,
        "versions": dependency_versions(),
        "provenance": {
            "command": command or f"sacpid export --policy {pol} --gainset {gs_path} --out {out}",
            "code_commit": commit,
            "created_utc": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "seed": meta.get("seed"),
            "config": "env_config below: the policy's recorded env config",
        },
        "files": {
            "actor.onnx": {"sha256": hashlib.sha256(onnx_bytes).hexdigest()},
            "gainset.json": {"sha256": gs_sha},
        },
        "policy": {
            "source": str(pol),
            # The trained zip's hash (a policy bundle records the zip it was converted from).
            "sha256": source["sha256"],
            **({"bundle_source": source.get("source")} if src.kind == "bundle" else {}),
            "metadata": str(meta_path),
            "metadata_sha256": file_sha256(meta_path),
            "algo": meta.get("algo"),
            "backend": meta.get("backend", "sb3"),
            "steps": meta.get("steps"),
            "seed": meta.get("seed"),
            "deterministic": "tanh of the actor's mean, rescaled to the action box",
        },
        "gain_set": {"file": "gainset.json", "source": str(gs_path), "sha256": gs_sha},
        "env_config": recorded_config,
        "env_config_sha256": hashlib.sha256(
            json.dumps(recorded_config, sort_keys=True).encode()
        ).hexdigest(),
        "setting": {"feedforward": recorded_config.get("feedforward")},
        **manifest_body,
    }
    text = json.dumps(plain_json(manifest), indent=2, allow_nan=False) + "\n"
    with atomic_replace_dir(target) as tmp:  # the empty target (checked) gets the bundle
        (tmp / "actor.onnx").write_bytes(onnx_bytes)
        shutil.copyfile(gs_path, tmp / "gainset.json")
        if file_sha256(tmp / "gainset.json") != gs_sha:  # changed while being copied
            raise ToolkitInputError(f"gain set {gs_path} changed while it was copied")
        (tmp / "manifest.json").write_text(text)
    return manifest


def observation_parts(env: Any) -> list[dict[str, Any]]:
    """The observation's parts in order, each with its slice, labels and scaling (the
    layout of :class:`toolkit.envs.observation.ObservationBuilder`)."""
    from toolkit.envs import observation as ob

    cfg, robot, amap = env.config, env.robot, env.action_map
    joints = list(robot.joint_names)
    parts: list[dict[str, Any]] = []

    def part(name: str, labels: list[str], what: str, **scale: Any) -> None:
        start = sum(len(p["labels"]) for p in parts)
        parts.append({"name": name, "start": start, "stop": start + len(labels),
                      "labels": labels, "what": what, **scale})  # fmt: skip

    part("q", joints, "(q - offset) / scale: joint angle about the gait's standing pose",
         offset=env._q_stand, scale=ob._Q_SCALE, unit="rad")  # fmt: skip
    part("qdot", joints, "qdot / scale", scale=ob._QDOT_SCALE, unit="rad/s")
    part("tau", joints, "tau / scale: the torques applied last (after clipping)",
         scale=env._tau_limit, unit="N m")  # fmt: skip
    part("power", ["power"], "mean mechanical power over the last decision / scale (0 after "
         "a reset)", scale=ob._POWER_SCALE, unit="W")  # fmt: skip
    if cfg.obs_gait_phase:
        part("gait_phase", ["sin", "cos"], "sin, cos of 2 pi (t / period mod 1), t the gait "
             "clock at the decision's start", period=env.gait.config.period)  # fmt: skip
    if cfg.obs_base:
        part("base", ["roll", "pitch", "roll_rate", "pitch_rate"],
             "roll, pitch / angle_scale (rad; toolkit.sim.world.roll_pitch); base-frame "
             "roll and pitch rates / rate_scale (world angular velocity rotated by R^T)",
             angle_scale=ob._ANGLE_SCALE, rate_scale=ob._RATE_SCALE)  # fmt: skip
    if cfg.obs_gains:
        labels = [f"{g}.{k}" for g in env.grouping.labels for k in ("Kp", "Ki", "Kd")]
        part("gains", labels, "the gains applied now over their box: 2 (g - lower) / "
             "(upper - lower) - 1, 0 where a box has no width (SafeGainScheduler."
             "observation_gains)", lower=amap.lower, upper=amap.upper)  # fmt: skip
    assert sum(len(p["labels"]) for p in parts) == env.observation_builder.size
    return parts


# ---------------------------------------------------------------------- internals
def _onnx_obs_size(onnx_bytes: bytes) -> int:
    """The observation length an ONNX actor reads (its input's last dimension)."""
    import onnx

    dims = onnx.load_from_string(onnx_bytes).graph.input[0].type.tensor_type.shape.dim
    return int(dims[-1].dim_value)


def _metadata(pol: Path, meta_path: Path) -> dict[str, Any]:
    from toolkit.rl.algorithms import policy_backend
    from toolkit.rl.controllers import _check_policy_zip, _read_policy_metadata

    if not meta_path.is_file():
        raise ToolkitInputError(f"policy {pol} has no metadata file {meta_path}")
    meta = _read_policy_metadata(pol, meta_path)
    _check_policy_zip(pol, policy_backend(meta))
    return meta


def _check_target(target: Path) -> None:
    if not str(target).strip():
        raise ToolkitInputError("--out: empty path")
    if target.exists() and not target.is_dir():
        raise ToolkitInputError(f"--out {target}: exists and is not a folder")
    if target.is_dir() and any(target.iterdir()):
        raise ToolkitInputError(f"--out {target}: folder exists and is not empty")
    if not target.parent.is_dir():
        raise ToolkitInputError(f"--out {target}: folder {target.parent} does not exist")
    if not os.access(target.parent, os.W_OK):
        raise ToolkitInputError(f"--out {target}: cannot write in {target.parent}")


def _describe(env_config: dict[str, Any], meta: dict[str, Any]) -> dict[str, Any]:
    """The manifest's description of the env the policy trained in (no physics runs)."""
    from toolkit.envs.certificate import gait_clock
    from toolkit.envs.gain_tuning import Solo12GainTuningEnv
    from toolkit.rl.controllers import Controller, controller_env_config

    cfg = controller_env_config(Controller("policy", "policy", meta={"env_config": env_config}))
    env = Solo12GainTuningEnv(cfg)
    try:
        gs, amap, grouping, cert = env.gain_set, env.action_map, env.grouping, env.certificate
        if not gs.certified:
            raise ToolkitInputError(f"gain set {env_config['gain_set']} is not certified")
        clock = gait_clock(env.gait)
        return {
            "robot": {
                "name": env.robot.name,
                "joints": list(env.robot.joint_names),
                "legs": list(env.robot.legs),
            },
            "rates": {
                "decision_hz": cfg.decision_hz,
                "joint_hz": 1.0 / env.dt,
                "dt": env.dt,
                "samples_per_decision": env.n_sub,
            },
            "observation": {
                "size": env.observation_builder.size,
                "dtype": "float32",
                "clip": float(cfg.obs_clip),
                "nan": "read as 0, then clipped to +-clip",
                "parts": observation_parts(env),
            },
            "action": {
                "size": amap.action_size,
                "layout": "group-major: Kp, Ki, Kd of each group",
                "labels": list(grouping.labels),
                "clip": [-1.0, 1.0],
                "non_finite": "read as 0",
                "mode": amap.mode,
                "max_delta_fraction": amap.max_delta_fraction,
                "project": amap.project_gains,
                "lower": amap.lower,
                "upper": amap.upper,
                "nominal": amap.nominal,
                "initial": amap.initial(cfg.initial_gains),
                "units": "Kp N m/rad, Ki N m/(rad s), Kd N m s/rad",
            },
            "grouping": {
                "name": grouping.name,
                "contact_dependent": grouping.contact_dependent,
                "joint_group": grouping.joint_group,
                "leg_of_joint": grouping.leg_of_joint,
                "block_phases": list(grouping.block_phases),
            },
            "phase_schedule": {
                "period": clock.period,
                "duty": clock.duty,
                "offsets": list(clock.offsets),
                "track_phases": bool(env._track_phases),
                "min_samples": None if cert.min_samples is None else list(cert.min_samples),
                "standing_reset": bool(cert.active),
                "certificate_active": bool(cert.active),
                "certificate_reason": cert.reason,
            },
            "fallback": {
                "enabled": bool(cfg.fallback),
                "monitor_angle": cfg.monitor_angle,
                "monitor_height": cfg.monitor_height,
                "monitor_tracking_rad": cfg.monitor_tracking_rad,
                "hold_decisions": env.fallback.hold_decisions,
                "gains": amap.law.fallback_gains(),
            },
            "gain_set_summary": {
                "robot": gs.robot,
                "groups": list(gs.groups),
                "certified": gs.certified,
                "switching_certified": gs.switching_certified,
                "scheduled": gs.scheduled,
            },
        }
    finally:
        env.close()
