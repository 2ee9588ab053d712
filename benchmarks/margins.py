"""Vectorised margin engine vs ``control.stability_margins`` looped over the same loops.

2,000 PID candidates x the Solo12 plant family of one joint group (KFE), continuous and
discrete, in one run. python-control is timed on a random sample of the same loops (it takes
~0.5 ms per continuous and tens of ms per discrete loop, so looping over all of them would take
hours); its per-loop time is measured, not assumed. Both are timed in CPU seconds of this
process (``time.process_time``), so that other jobs on a shared machine distort the ratio less.
The script prints the speed-up per loop,
the largest disagreement on the sample, and the peak memory of the engine at 100,000
candidates (tracemalloc, chunked by ``toolkit.loops.family_margins``).

Run: ``.venv/bin/python benchmarks/margins.py [--candidates 2000] [--sample 200] [--rounds 3]``
"""

from __future__ import annotations

import argparse
import time
import tracemalloc
import warnings

import control
import numpy as np

from toolkit.loops import family_margins
from toolkit.pid import PIDConfig, pid_transfer_function
from toolkit.plants import linearize
from toolkit.robots import load_robot


def _candidates(n: int, rng: np.random.Generator) -> np.ndarray:
    return np.column_stack(
        [rng.uniform(1.0, 10.0, n), rng.uniform(0.0, 20.0, n), rng.uniform(0.02, 0.5, n)]
    )


def _python_control(gains, family, cfg, pairs):
    out = []
    start = time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for n, m in pairs:
            plant = family.plants[m]
            if cfg.discrete:
                loop = pid_transfer_function(gains[n], cfg) * plant.discrete_tf()
            else:
                loop = pid_transfer_function(gains[n], cfg) * plant.continuous_tf()
            try:
                gm, pm, *_ = control.stability_margins(loop)
            except Exception:  # its frd fallback raises on some loops; count as no answer
                gm, pm = np.nan, np.nan
            out.append((gm, pm))
    return (time.process_time() - start) / len(pairs), np.array(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--candidates", type=int, default=2000)
    parser.add_argument("--sample", type=int, default=200)
    parser.add_argument("--memory-candidates", type=int, default=100_000)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    family = linearize(load_robot("solo12"))["KFE"]
    gains = _candidates(args.candidates, rng)
    loops = args.candidates * len(family)
    print(f"{args.candidates} candidates x {len(family)} KFE plants = {loops} loops per case")
    for name, cfg in (("continuous", PIDConfig(dt=0.0)), ("discrete", PIDConfig(dt=0.001))):
        family_margins(gains[:10], family, cfg)  # warm-up
        pairs = list(
            zip(
                rng.integers(0, args.candidates, args.sample),
                rng.integers(0, len(family), args.sample),
                strict=True,
            )
        )
        # interleaved rounds: each times the engine on all loops, then python-control on the
        # sample, so that a load change on a shared machine hits both alike
        ours_t, ref_t = [], []
        for _ in range(args.rounds):
            start = time.process_time()
            m = family_margins(gains, family, cfg)
            ours_t.append((time.process_time() - start) / loops)
            ref_time, ref = _python_control(gains, family, cfg, pairs)
            ref_t.append(ref_time)
        ratios = np.array(ref_t) / np.array(ours_t)
        gm_db = np.array([m.gain_margin_db[n, k] for n, k in pairs])
        pm = np.array([m.phase_margin_deg[n, k] for n, k in pairs])
        ref_db = 20 * np.log10(ref[:, 0])
        ok = np.isfinite(ref_db) & np.isfinite(gm_db)
        okp = np.isfinite(ref[:, 1]) & np.isfinite(pm)
        dgm = np.abs(gm_db[ok] - ref_db[ok]).max() if ok.any() else np.nan
        dpm = np.abs(pm[okp] - ref[okp, 1]).max() if okp.any() else np.nan
        print(
            f"{name:10}: engine {np.median(ours_t) * 1e6:8.2f} us/loop, python-control "
            f"{np.median(ref_t) * 1e6:9.1f} us/loop -> speed-up {np.median(ratios):7.1f}x "
            f"(median of {args.rounds} rounds, range {ratios.min():.1f}-{ratios.max():.1f}x); "
            f"largest disagreement on {args.sample} sampled loops: {dgm:.3g} dB, {dpm:.3g} deg "
            f"({ok.sum()} gm / {okp.sum()} pm comparable)"
        )
    big = _candidates(args.memory_candidates, rng)
    tracemalloc.start()
    start = time.process_time()
    family_margins(big, family, PIDConfig(dt=0.001))
    elapsed = time.process_time() - start
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    print(
        f"memory: {args.memory_candidates} candidates x {len(family)} plants "
        f"({args.memory_candidates * len(family)} loops) peak {peak / 2**20:.0f} MiB "
        f"in {elapsed:.1f} s (chunked)"
    )


if __name__ == "__main__":
    main()
