"""Bundles exported once per session, and one recorded env episode replayed by the runtime.

Everything is real: ``sacpid export`` on the shipped policy bundle, PyBullet episodes of the
gain-tuning env, onnxruntime, stable-baselines3. The bundles come from the CLI, so its
refusals and its output are what the tests check.

The repository ships the policy as an ONNX actor bundle (``data/policies/sac_paper/``), not as
the SB3 zip it was converted from (its parity with the zip is recorded in the manifest). The
comparisons with SB3's own ``predict`` use that actor's trained weights put into an SB3 SAC
(:func:`sb3_from_bundle`): SB3's forward pass against the ONNX graph, on the trained weights.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pytest

from toolkit.cli import main

ROOT = Path(__file__).resolve().parents[2]
POLICY = ROOT / "data/policies/sac_paper"
POLICY_META = POLICY / "sac_paper.json"
GAIN_SET = ROOT / "data/gainsets/solo12_scheduled.json"
SWITCHING_SET = ROOT / "data/gainsets/solo12_scheduled_switching.json"


def export(policy: Path, gainset: Path, out: Path) -> Path:
    """``sacpid export`` through the CLI (exit status checked)."""
    rc = main(["export", "--policy", str(policy), "--gainset", str(gainset), "--out", str(out)])
    assert rc == 0
    return out


@pytest.fixture(scope="session")
def paper_bundle(tmp_path_factory) -> Path:
    """The shipped paper-setting policy in its scheduled (margin-certified) set."""
    return export(POLICY, GAIN_SET, tmp_path_factory.mktemp("bundles") / "sac_paper")


def sb3_from_bundle(bundle: Path) -> Any:
    """An SB3 SAC whose actor carries the weights of ``bundle``'s ``actor.onnx`` (the
    critics keep their initial weights: ``predict`` never reads them)."""
    import gymnasium as gym
    import onnx
    import torch
    from onnx import numpy_helper
    from stable_baselines3 import SAC

    w = {t.name: numpy_helper.to_array(t) for t in onnx.load(str(bundle / "actor.onnx")).graph
         .initializer}  # fmt: skip
    low = w["low"]
    high = (low + w["span"]).astype(np.float32)
    env = gym.make("Pendulum-v1")  # only to build the model; the spaces are replaced
    env.observation_space = gym.spaces.Box(-10.0, 10.0, (w["W0"].shape[1],), np.float32)
    env.action_space = gym.spaces.Box(low, high, dtype=np.float32)
    hidden = [int(w[f"W{i}"].shape[0]) for i in range(2)]
    model = SAC("MlpPolicy", env, seed=0, device="cpu", policy_kwargs={"net_arch": hidden})
    actor = model.policy.actor
    linears = [m for m in actor.latent_pi if isinstance(m, torch.nn.Linear)] + [actor.mu]
    assert len(linears) == 3
    with torch.no_grad():
        for i, lin in enumerate(linears):
            lin.weight.copy_(torch.from_numpy(w[f"W{i}"].copy()))
            lin.bias.copy_(torch.from_numpy(w[f"b{i}"].copy()))
    return model


@pytest.fixture(scope="session")
def sb3_model() -> Any:
    """The shipped policy's actor as stable-baselines3 runs it."""
    return sb3_from_bundle(POLICY)


@pytest.fixture(scope="session")
def sb3_zip(tmp_path_factory, sb3_model) -> Path:
    """``sb3_model`` saved as an SB3 zip with the shipped metadata and training curve: the
    zip ``sacpid train`` writes, for the paths that read zips."""
    root = tmp_path_factory.mktemp("zip")
    policy = root / "sac_paper.zip"
    sb3_model.save(str(policy))
    shutil.copyfile(POLICY_META, policy.with_suffix(".json"))
    shutil.copyfile(POLICY / "sac_paper.csv", policy.with_suffix(".csv"))
    return policy


@pytest.fixture(scope="session")
def switching_bundle(tmp_path_factory, sb3_zip) -> Path:
    """The same actor recorded against the switching-certified scheduled set: the env's
    certificate is active there (standing reset, 225-sample phase hold)."""
    root = tmp_path_factory.mktemp("switching")
    policy = root / "sac_switching.zip"
    shutil.copyfile(sb3_zip, policy)
    meta = json.loads(POLICY_META.read_text())
    rel = str(SWITCHING_SET.relative_to(ROOT))
    meta["env_config"]["gain_set"] = rel
    meta["gain_set"] = {
        "path": rel,
        "certified": True,
        "sha256": hashlib.sha256(SWITCHING_SET.read_bytes()).hexdigest(),
    }
    policy.with_suffix(".json").write_text(json.dumps(meta))
    return export(policy, SWITCHING_SET, root / "bundle")


def with_fallback(bundle: Path, dest: Path, **fallback: float) -> Path:
    """A copy of ``bundle`` whose manifest's fallback thresholds (and recorded env config)
    are changed, so that the monitor trips in a short episode. The manifest is not hashed:
    the runtime checks the files it lists."""
    shutil.copytree(bundle, dest)
    m = json.loads((dest / "manifest.json").read_text())
    m["fallback"].update(fallback)
    m["env_config"].update(fallback)
    (dest / "manifest.json").write_text(json.dumps(m))
    return dest


class Replay(NamedTuple):
    """What a replayed episode saw."""

    decisions: int
    samples: int  # physics samples compared
    mismatches: int  # samples whose runtime joint gains differ from the PID's (bit for bit)
    trips: int  # decisions with a physics-sample trip (env and runtime agreed on the sample)
    fallbacks: int  # the env's fallback count at the end
    held: int  # samples whose schedule phase differs from the gait's plan (certificate hold)
    observations: list[np.ndarray]


def replay(bundle: Path, decisions: int, seed: int = 3) -> Replay:
    """Run the env of the bundle's recorded config with the runtime's actions and check, at
    every physics sample, that the runtime's joint gains are the PID's (``np.array_equal``),
    and at every decision the gains, fallback state and the observation's gains part."""
    from toolkit.deploy import SafeGainScheduler
    from toolkit.envs.certificate import planned_contacts
    from toolkit.envs.gain_tuning import Solo12GainTuningEnv
    from toolkit.rl.controllers import Controller, controller_env_config

    sched = SafeGainScheduler(bundle)
    meta = {"env_config": sched.manifest["env_config"]}
    env = Solo12GainTuningEnv(controller_env_config(Controller("p", "p", meta=meta)))
    applied: list[np.ndarray] = []

    def record(t: float, tau: np.ndarray) -> np.ndarray:
        applied.append(env.sim.pid.gains.copy())  # type: ignore[union-attr]
        return tau

    env.set_torque_hook(record)
    n_gains = sched.law.action_size
    try:
        obs, info = env.reset(seed=seed)
        assert np.array_equal(sched.reset(), env.sim.pid.gains)  # type: ignore[union-attr]
        assert np.array_equal(sched.gains, info["gains"])
        mism = samples = trips = held = 0
        seen = [obs]
        for _ in range(decisions):
            assert sched.t == env.sim.t  # type: ignore[union-attr]
            sched.decide(obs)
            applied.clear()
            obs, _, terminated, _, info = env.step(sched.last_action)
            log, n = env._log, env._n_run
            for i in range(log.count):
                sched.observe_sample(i, log.rp[i, 0], log.rp[i, 1], log.height[i])
            assert sched._trip == env._trip_sample
            trips += env._trip_sample is not None
            for i in range(n):
                mism += not np.array_equal(sched.joint_gains(i), applied[i])
            samples += n
            times = [env._t0]  # accumulated as the simulation's clock (t += dt)
            for _ in range(n - 1):
                times.append(times[-1] + env.dt)
            plan = planned_contacts(env.gait, times[:n])
            held += int(np.logical_or.reduce(plan != sched.schedule.phases[:n], axis=1).sum())
            sched.end_decision(info["tracking_error_rad"], n)
            assert np.array_equal(sched.gains, info["gains"])
            assert sched.fallback_active == info["fallback"]
            assert np.array_equal(sched.observation_gains().astype(np.float32), obs[-n_gains:])
            seen.append(obs)
            if terminated:
                break
        return Replay(len(seen) - 1, samples, mism, trips, info["fallback_count"], held, seen)
    finally:
        env.close()
