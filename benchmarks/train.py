"""Training throughput: agent steps/s and gradient steps/s, Solo12 env vs SB3 SAC on Pendulum.

In one run, with the training config's learning parameters (``configs/sac_solo12.toml``):

- *Solo12, 1 worker* (``DummyVecEnv``) and *2 workers* (``SubprocVecEnv``): SAC learning on
  ``toolkit/Solo12GainTuning-v0``; agent steps/s of ``learn`` (env stepping and one gradient
  step per agent step together), then gradient steps/s of ``train`` alone on the filled buffer;
- *Pendulum-v1, 1 worker*: the same SAC on Gymnasium's Pendulum, the reference (its env costs
  next to nothing, so its agent steps/s is the gradient-step ceiling).

All rates are per wall second, on whatever the machine is doing besides (report the load).
torch runs one intra-op thread (``learning.torch_threads``), as the trainer does.

Usage: ``python benchmarks/train.py [--steps 600] [--grad-steps 300]``
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
from pathlib import Path

import torch

from toolkit.rl.config import EnvSection, load_config
from toolkit.rl.train import build_model, make_vec_env

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "sac_solo12.toml"


def measure(env: EnvSection, workers: int, steps: int, grad_steps: int) -> dict[str, float]:
    """Agent steps/s while learning and gradient steps/s alone, for one env and worker count."""
    cfg = load_config(CONFIG)
    learning = dataclasses.replace(cfg.learning, learning_starts=min(200, steps // 2))
    cfg = dataclasses.replace(cfg, env=env, workers=workers, learning=learning)
    torch.set_num_threads(cfg.learning.torch_threads)
    vec = make_vec_env(cfg, 0)
    try:
        model = build_model(cfg, vec)
        model.learn(learning.learning_starts)  # warm-up: fill the buffer, start the workers
        t0 = time.perf_counter()
        model.learn(steps, reset_num_timesteps=False)
        agent = steps / (time.perf_counter() - t0)
        t0 = time.perf_counter()
        model.train(gradient_steps=grad_steps, batch_size=cfg.learning.batch_size)
        grad = grad_steps / (time.perf_counter() - t0)
    finally:
        vec.close()
    return {"agent_steps_s": agent, "grad_steps_s": grad}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=600, help="agent steps timed per case")
    ap.add_argument("--grad-steps", type=int, default=300, help="gradient steps timed per case")
    args = ap.parse_args()
    solo = load_config(CONFIG).env
    cases = [
        ("Solo12 env, 1 worker", solo, 1),
        ("Solo12 env, 2 workers", solo, 2),
        (
            "Pendulum-v1 (reference), 1 worker",
            EnvSection(id="Pendulum-v1", max_episode_steps=200),
            1,
        ),
    ]
    print(f"SAC ({CONFIG.name}), load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    # The reference is measured first, in the same run, so every row gets its ratio to it.
    results = {name: None for name, _, _ in cases}
    for name, env, workers in (cases[-1], *cases[:-1]):
        results[name] = measure(env, workers, args.steps, args.grad_steps)
    ref = results[cases[-1][0]]
    print(
        f"{'case':36} {'agent steps/s':>14} {'x reference':>12} {'grad steps/s':>13} "
        f"{'x reference':>12}"
    )
    for name, r in results.items():
        agent, grad = r["agent_steps_s"], r["grad_steps_s"]
        print(
            f"{name:36} {agent:14.1f} {agent / ref['agent_steps_s']:12.2f} "
            f"{grad:13.1f} {grad / ref['grad_steps_s']:12.2f}"
        )


if __name__ == "__main__":
    main()
