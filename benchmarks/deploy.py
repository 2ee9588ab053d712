"""Decision latency of :class:`toolkit.deploy.SafeGainScheduler` against its bare MLP.

One *decision* is what the robot's 50 Hz loop asks of the runtime: ``decide(obs)`` (the ONNX
actor, the gain law, the projection, the phase schedule's next block) and then the 20 per-sample
``joint_gains(i)`` and ``observe_sample(i, ...)`` calls of the 1 kHz PID loop and the closing
``end_decision``. The script times, interleaved over ``--rounds`` rounds of ``--decisions``
decisions on observations recorded from a real env episode of the bundle's config:

- ``decide``: the decision alone (the latency the 50 Hz loop waits for; the target is at most
  100 us on this CPU);
- ``decision + samples``: decide, the per-sample calls and end_decision (the runtime's whole
  load per decision);
- the reference: the same actor as a bare numpy float32 matmul chain (weights read from the
  bundle's ``actor.onnx``), and, with ``--sb3 ZIP``, stable-baselines3's ``predict`` of a
  policy zip (a training run's ``runs/NAME/policy.zip``: the repository ships ONNX bundles).

Medians of per-call wall times (``time.perf_counter_ns``: a latency is wall time), printed in
microseconds with the ratios to the reference; ``--cpu`` uses the thread's CPU time
(``time.thread_time_ns``) instead. On a shared machine other jobs inflate both; the ratios are
what to compare across runs. The bundle comes from ``--bundle`` or is exported first into a
temporary folder (``sacpid export`` of the shipped paper policy bundle).

Usage: ``python benchmarks/deploy.py [--bundle DIR] [--decisions 500] [--rounds 5] [--sb3 ZIP]
[--cpu]``
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from toolkit.deploy import SafeGainScheduler

POLICY = "data/policies/sac_paper"
GAIN_SET = "data/gainsets/solo12_scheduled.json"


def _observations(bundle: Path, n: int) -> np.ndarray:
    """Observations of a real episode of the bundle's env config, driven by the runtime."""
    from toolkit.envs.gain_tuning import Solo12GainTuningEnv
    from toolkit.rl.controllers import Controller, controller_env_config

    sched = SafeGainScheduler(bundle)
    meta = {"env_config": sched.manifest["env_config"]}
    env = Solo12GainTuningEnv(controller_env_config(Controller("p", "p", meta=meta)))
    try:
        obs, _ = env.reset(seed=0)
        seen = [obs]
        while len(seen) < n:
            obs, _, terminated, _, _ = env.step(sched.act(obs))
            seen.append(obs)
            if terminated:
                obs, _ = env.reset()
    finally:
        env.close()
    return np.stack(seen)


def _numpy_mlp(bundle: Path):
    """The actor as numpy: Gemm/activation chain, tanh, rescale, from the ONNX weights."""
    import onnx
    from onnx import numpy_helper

    model = onnx.load(str(bundle / "actor.onnx"))
    w = {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}
    ops = [n.op_type for n in model.graph.node]
    n_linear = ops.count("Gemm")
    layers = [(w[f"W{i}"].T.copy(), w[f"b{i}"]) for i in range(n_linear)]
    low, span = w["low"], w["span"]

    def forward(obs: np.ndarray) -> np.ndarray:
        x = obs.reshape(1, -1)
        for i, (wt, b) in enumerate(layers):
            x = x @ wt + b
            if i < n_linear - 1:
                x = np.maximum(x, 0.0)
        return low + 0.5 * (np.tanh(x) + 1.0) * span

    return forward


def _median_us(samples: list[int]) -> float:
    return statistics.median(samples) / 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bundle", default=None, help="bundle folder (default: export one)")
    parser.add_argument("--decisions", type=int, default=500)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--sb3", metavar="ZIP", help="also time SB3's predict of this policy zip")
    parser.add_argument("--cpu", action="store_true", help="thread CPU time instead of wall time")
    args = parser.parse_args()
    tmp = None
    if args.bundle is None:
        from toolkit.deploy.export import export_bundle

        tmp = tempfile.TemporaryDirectory()
        bundle = Path(tmp.name) / "bundle"
        export_bundle(POLICY, GAIN_SET, bundle, command="benchmarks/deploy.py")
    else:
        bundle = Path(args.bundle)
    obs = _observations(bundle, min(args.decisions, 200))
    sched = SafeGainScheduler(bundle)
    mlp = _numpy_mlp(bundle)
    np.testing.assert_allclose(mlp(obs[0])[0], sched.act(obs[0]), atol=1e-5)
    model = None
    if args.sb3:
        from stable_baselines3 import SAC

        model = SAC.load(args.sb3, device="cpu")
    n_samples = sched.samples_per_decision
    times: dict[str, list[int]] = {"decide": [], "decision + samples": [], "numpy MLP": []}
    if model is not None:
        times["SB3 predict"] = []
    clock = time.thread_time_ns if args.cpu else time.perf_counter_ns
    for _ in range(args.rounds):
        sched.reset()
        for k in range(args.decisions):
            o = obs[k % len(obs)]
            t0 = clock()
            sched.decide(o)
            t1 = clock()
            for i in range(n_samples):
                sched.joint_gains(i)
                sched.observe_sample(i, 0.0, 0.0, 0.25)
            sched.end_decision(0.01)
            t2 = clock()
            mlp(o)
            t3 = clock()
            times["decide"].append(t1 - t0)
            times["decision + samples"].append(t2 - t0)
            times["numpy MLP"].append(t3 - t2)
            if model is not None:
                t4 = clock()
                model.predict(o, deterministic=True)
                times["SB3 predict"].append(clock() - t4)
    ref = _median_us(times["numpy MLP"])
    print(
        f"bundle {bundle}: {sched.obs_size} observations, {sched.law.action_size} actions, "
        f"{n_samples} samples per decision; {args.rounds} x {args.decisions} decisions, "
        f"{'CPU' if args.cpu else 'wall'} time per call"
    )
    for name, ts in times.items():
        med = _median_us(ts)
        print(f"{name:>20}: median {med:8.1f} us   ({med / ref:5.2f}x the numpy MLP)")
    decide = _median_us(times["decide"])
    verdict = "met" if decide <= 100.0 else "NOT met"
    print(f"target: decide at most 100 us: {verdict} ({decide:.1f} us)")
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
