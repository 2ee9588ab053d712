"""Cost of one DiscretePID sample on Solo12's 12 joints: the readable law against its kernel.

:meth:`toolkit.pid.DiscretePID.step` is written as the law; :meth:`~toolkit.pid.DiscretePID.
step_fast` is the same operations with the ufuncs called by name (the simulation's hot path,
1 kHz). Both run the same random references and measurements (some samples saturated, so
the anti-windup branch is timed too; the share is printed); the script checks that they return
the same floats and prints microseconds per sample (best of ``--rounds``, CPU time) and the ratio.
For scale: a bare PyBullet Solo12 trot step costs about 450 us on the shared machine and the
env about 95 us more (``benchmarks/env.py``, whose target is at most 25% more).

Usage: ``python benchmarks/pid.py [--samples 5000] [--rounds 7]``
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from toolkit.pid import DiscretePID, PIDConfig, PIDGains


def _time(method: str, samples: int, rounds: int) -> tuple[float, np.ndarray]:
    rng = np.random.default_rng(0)
    refs = rng.normal(scale=0.3, size=(samples, 12))
    ys = np.cumsum(rng.normal(scale=2e-3, size=(samples, 12)), axis=0)
    rates = rng.normal(size=(samples, 12))
    pid = DiscretePID(PIDGains(3.0, 1.0, 0.3), 12, 2.7, PIDConfig())
    best, out = np.inf, np.empty((samples, 12))
    for _ in range(rounds):
        pid.reset(np.zeros(12))
        step = getattr(pid, method)
        start = time.process_time()
        for k in range(samples):
            out[k] = step(refs[k], ys[k], rates[k])
        best = min(best, (time.process_time() - start) / samples)
    return best, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=5000)
    parser.add_argument("--rounds", type=int, default=7)
    args = parser.parse_args()
    law, out_law = _time("step", args.samples, args.rounds)
    fast, out_fast = _time("step_fast", args.samples, args.rounds)
    if not np.array_equal(out_law, out_fast):
        raise SystemExit("step and step_fast disagree")
    print(f"saturated samples: {np.mean(np.abs(out_law) == 2.7):.0%}")
    print(f"step (the law):   {law * 1e6:6.2f} us/sample")
    print(f"step_fast:        {fast * 1e6:6.2f} us/sample  ({law / fast:.2f}x faster)")


if __name__ == "__main__":
    main()
