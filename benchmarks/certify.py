"""Time ``toolkit.certify.certify`` for Solo12 and its margin-evaluation throughput.

Reports, in one run: the wall time per group, how many candidate x plant margin evaluations
the design and verification made and their rate, and as the reference the rate of
``control.stability_margins`` on a sample of the same discrete loops (measured here, not
assumed), so the ratio says how much the vectorised verification buys.

Usage: ``python benchmarks/certify.py [--group KFE] [--samples 2000] [--reference 60]``
"""

from __future__ import annotations

import argparse
import time
import warnings

import control
import numpy as np

from toolkit.certify import certify
from toolkit.pid import PIDConfig, pid_transfer_function
from toolkit.plants import linearize
from toolkit.robots import load_robot


def reference_rate(gain_set, families, n: int, seed: int = 0) -> float:
    """python-control margin evaluations per second on random in-box loops."""
    rng = np.random.default_rng(seed)
    cfg = PIDConfig(dt=1e-3)
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(n):
            group = gain_set.groups[rng.integers(len(gain_set.groups))]
            lo, hi = gain_set.bounds[group]
            plant = families[group].plants[rng.integers(len(families[group]))]
            loop = pid_transfer_function(rng.uniform(lo, hi), cfg) * plant.discrete_tf()
            control.stability_margins(loop)
    return n / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--group", action="append", help="only this group (repeatable)")
    parser.add_argument("--samples", type=int, default=2000)
    parser.add_argument("--reference", type=int, default=60, help="python-control loops")
    args = parser.parse_args()
    robot = load_robot("solo12")
    families = linearize(robot)
    start = time.perf_counter()
    gs = certify(robot, families=families, groups=args.group, samples=args.samples)
    total = time.perf_counter() - start
    evals = sum(int(gs.evidence[g]["evaluations"]) for g in gs.groups)
    for g in gs.groups:
        ev = gs.evidence[g]
        print(
            f"{g}: box verified in {ev['seconds']:.1f} s, {ev['evaluations']} candidate x plant "
            f"evaluations ({ev['samples']} dense samples x {ev['plants']} plants)"
        )
    ours = evals / total
    ref = reference_rate(gs, families, args.reference)
    print(
        f"certify: {total:.1f} s for {len(gs.groups)} groups, {evals} evaluations -> "
        f"{ours:,.0f} evaluations/s (box growth and verification counted, design time "
        f"included, so a lower bound); python-control "
        f"{ref:,.1f} evaluations/s -> ratio {ours / ref:,.0f}x"
    )


if __name__ == "__main__":
    main()
