"""Steps per second of the toolkit's trot simulation against a bare PyBullet loop.

Both run Solo12 at the robot's control period (1 ms) with torque control on a plane (or the
same heightfield with ``--terrain rough:L``). The bare loop does the minimum: read the joint
states, a numpy PD to the standing pose, set the torques, step. ``simulate`` adds the gait
lookup, the toolkit's DiscretePID, the energy meter and the fall/blow-up checks.

Usage: ``python benchmarks/env.py [--seconds 5] [--terrain flat]``
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pybullet as p

from toolkit.pid import PIDGains
from toolkit.robots import load_robot
from toolkit.sim import SimWorld, parse_terrain, simulate


def bare_loop(seconds: float, terrain: str) -> float:
    """Steps/s of read-PD-write-step on a :class:`SimWorld` (same URDF, dt, ground)."""
    robot = load_robot("solo12")
    with SimWorld(robot, parse_terrain(terrain)) as world:
        world.reset(robot.q_standing)
        c, body, ids = world.client, world.body, list(world.joint_ids)
        q_ref = robot.q_standing[7:]
        limit = robot.torque_limits()
        n = round(seconds / world.dt)
        start = time.perf_counter()
        for _ in range(n):
            states = c.getJointStates(body, ids)
            q = np.fromiter((s[0] for s in states), float, 12)
            qd = np.fromiter((s[1] for s in states), float, 12)
            tau = np.clip(3.0 * (q_ref - q) - 0.3 * qd, -limit, limit)
            c.setJointMotorControlArray(body, ids, p.TORQUE_CONTROL, forces=tau.tolist())
            c.stepSimulation()
        return n / (time.perf_counter() - start)


def toolkit_loop(seconds: float, terrain: str) -> float:
    """Steps/s of :func:`toolkit.sim.simulate` (settling and set-up included)."""
    robot = load_robot("solo12")
    start = time.perf_counter()
    res = simulate(robot, PIDGains(3.0, 0.0, 0.3), terrain, seconds=seconds, skip_s=0.0)
    elapsed = time.perf_counter() - start
    return (res.steps + 300) / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--terrain", default="flat")
    args = parser.parse_args()
    toolkit_loop(0.2, args.terrain)  # warm caches (robot, gait table)
    bare = bare_loop(args.seconds, args.terrain)
    ours = toolkit_loop(args.seconds, args.terrain)
    print(f"terrain {args.terrain}, {args.seconds} s simulated at 1 kHz")
    print(f"bare PyBullet loop : {bare:8.0f} steps/s")
    print(f"toolkit simulate   : {ours:8.0f} steps/s")
    print(f"ratio              : {ours / bare:8.2f}")


if __name__ == "__main__":
    main()
