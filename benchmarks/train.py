"""Training throughput on the Solo12 env: SBX (JAX) against the SB3 (torch) reference.

In one run, SAC learning on ``toolkit/Solo12GainTuning-v0`` with the nets, batch and buffer of
the training configs, timed as agent steps per wall second of ``learn`` (env stepping and the
gradient steps together, one update per transition in every case):

- *SB3, 1 worker, 1 update per step*: the reference, as the shipped policies were trained
  (``configs/sac_solo12.toml``);
- *SBX, 1 worker, 1 update per step*: the learner alone changed;
- *SBX, 1 worker, fused*: ``train_freq = gradient_steps = 8`` (8 updates in one JIT call);
- *SBX, 2 workers, fused*: ``SubprocVecEnv`` and ``8 x 2`` updates per call, the learning
  of ``configs/sac_solo12_switching.toml``: the issue's target is at least 3x the reference
  and at least 100 agent steps/s on an unloaded 2-core machine;
- *switching config as trained*: ``configs/sac_solo12_switching.toml`` itself, whose env
  differs from the reference's (its gain set and grouping, randomised scenarios: a new
  commanded speed, hence a new gait table, at every reset), at terrain level 0.

The first four share the reference's env, so that they differ in the learner only.

Each case is warmed up first (buffer filled, workers started, the first learner calls made,
which is where JAX compiles: far less once JAX's compilation cache under the toolkit's cache
folder holds them); its warm-up seconds are printed beside the rate. All rates are
per wall second on whatever the machine is doing besides: the load average is printed, and
the ratios are what this script is for. The learner runs one thread (``torch_threads``; for
SBX also XLA's CPU client), as the trainer does.

Besides the wall rate, each case's CPU time is accounted per agent step: the learner's process
(JAX/torch and SB3's loop) and, with ``SubprocVecEnv``, its env workers (read from
``/proc``, Linux only): on a shared machine these move far less with the load than the wall
rate does.

Usage: ``python benchmarks/train.py [--steps 400] [--cases 1,4]`` (``--cases``: which of the
five, numbered from 1 in the order above; default all; the ``x ref`` column needs case 1)
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import time
from pathlib import Path

from toolkit.rl.algorithms import limit_learner_threads
from toolkit.rl.config import AgentConfig, load_config, updates_per_call
from toolkit.rl.train import build_model, make_vec_env

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
REFERENCE = CONFIGS / "sac_solo12.toml"
FUSED = CONFIGS / "sac_solo12_switching.toml"


def cases() -> list[tuple[str, AgentConfig]]:
    """The five configurations timed, the reference first."""
    ref = load_config(REFERENCE)
    fused = load_config(FUSED).learning
    one = dataclasses.replace(ref, backend="sbx")
    learning = dataclasses.replace(
        ref.learning, train_freq=fused.train_freq, gradient_steps=fused.gradient_steps
    )
    return [
        ("SB3, 1 worker, 1 update/step (reference)", ref),
        ("SBX, 1 worker, 1 update/step", one),
        (f"SBX, 1 worker, fused {fused.train_freq}", dataclasses.replace(one, learning=learning)),
        (
            f"SBX, 2 workers, fused {fused.train_freq}",
            dataclasses.replace(one, learning=learning, workers=2),
        ),
        ("switching config as trained (2 workers)", load_config(FUSED)),
    ]


def _worker_cpu_s(vec: object) -> float | None:
    """CPU seconds the env worker processes of a ``SubprocVecEnv`` used so far (``None``
    without workers or without ``/proc``)."""
    procs = getattr(vec, "processes", None)
    if not procs:
        return None
    tick, total = os.sysconf("SC_CLK_TCK"), 0.0
    try:
        for proc in procs:
            fields = Path(f"/proc/{proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / tick  # utime + stime
    except OSError:
        return None
    return total


def measure(cfg: AgentConfig, steps: int) -> dict[str, float]:
    """Warm-up seconds, agent steps/s of ``learn`` and CPU ms per agent step (learner process,
    env workers) for one configuration."""
    rollout = cfg.learning.train_freq * cfg.workers
    starts = 200
    learning = dataclasses.replace(cfg.learning, learning_starts=starts)
    cfg = dataclasses.replace(cfg, learning=learning)
    t0 = time.perf_counter()
    vec = make_vec_env(cfg, 0)
    try:
        model = build_model(cfg, vec)
        # Past learning_starts by two rollouts: the first learner calls (JAX compiles) are in
        # the warm-up, not in the timed steps.
        model.learn(starts + 2 * rollout)
        warm = time.perf_counter() - t0
        timed = max(rollout, steps // rollout * rollout)  # whole rollouts: no partial tail
        workers0, cpu0, t0 = _worker_cpu_s(vec), time.process_time(), time.perf_counter()
        model.learn(timed, reset_num_timesteps=False)
        agent = timed / (time.perf_counter() - t0)
        main_ms = (time.process_time() - cpu0) / timed * 1e3
        workers1 = _worker_cpu_s(vec)
    finally:
        vec.close()
    env_ms = (workers1 - workers0) / timed * 1e3 if workers0 is not None and workers1 else math.nan
    return {
        "warmup_s": warm,
        "agent_steps_s": agent,
        "updates_per_call": updates_per_call(cfg),
        "main_cpu_ms": main_ms,
        "worker_cpu_ms": env_ms,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=400, help="agent steps timed per case")
    ap.add_argument("--cases", default="1,2,3,4,5", help="cases to time, e.g. 4 or 1,4")
    args = ap.parse_args()
    every = cases()
    try:
        picked = sorted({int(c) for c in args.cases.split(",")})
    except ValueError:
        ap.error(f"--cases takes numbers 1-{len(every)} separated by commas")
    if not picked or picked[0] < 1 or picked[-1] > len(every):
        ap.error(f"--cases takes numbers 1-{len(every)}")
    todo = [every[i - 1] for i in picked]
    limit_learner_threads(every[1][1])  # before JAX starts: one XLA thread, as in training
    load = os.getloadavg()[0]
    print(f"SAC on the Solo12 env, load average {load:.2f} on {os.cpu_count()} CPUs")
    results = [(name, measure(cfg, args.steps)) for name, cfg in todo]
    ref = results[0][1]["agent_steps_s"] if picked[0] == 1 else math.nan
    print(
        f"{'case':44} {'updates/call':>12} {'warm-up s':>10} {'agent steps/s':>14} {'x ref':>7}"
        f" {'learner CPU ms/step':>20} {'env workers CPU ms/step':>24}"
    )
    for name, r in results:
        print(
            f"{name:44} {r['updates_per_call']:12d} {r['warmup_s']:10.1f} "
            f"{r['agent_steps_s']:14.1f} {r['agent_steps_s'] / ref:7.2f}"
            f" {r['main_cpu_ms']:20.2f} {r['worker_cpu_ms']:24.2f}"
        )
    rates = dict(zip(picked, (r["agent_steps_s"] for _, r in results), strict=True))
    if 1 in rates and 4 in rates:
        print(f"ratio SBX fused + 2 workers / SB3 1 worker: {rates[4] / ref:.2f}x (target >= 3x)")
    if 4 in rates:
        print(f"SBX fused + 2 workers: {rates[4]:.1f} agent steps/s (target >= 100 unloaded)")
    print(f"load average now {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
