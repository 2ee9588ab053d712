"""Time ``toolkit.certify.certify`` for Solo12 and its margin-evaluation throughput.

Reports, in one run: the wall time per group, how many candidate x plant margin evaluations
the design and verification made and their rate, and as the reference the rate of
``control.stability_margins`` on a sample of the same discrete loops (measured here, not
assumed), so the ratio says how much the vectorised verification buys.

Then one SDP solve of the switched-system certificate (``toolkit.certify.sdp``, Clarabel
through cvxpy) on a group's stance and swing boxes of the scheduled set, against the numpy
re-check of the certificate it yields (``verify_certificate``), measured in the same run.

Usage: ``python benchmarks/certify.py [--group KFE] [--samples 2000] [--reference 60] [--sdp]``
(``--sdp``: only the SDP case)
"""

from __future__ import annotations

import argparse
import time
import warnings

import control
import numpy as np

from toolkit.certify import certify, load_gain_set
from toolkit.certify.lmi import _setup, certify_switching, verify_certificate
from toolkit.certify.sdp import _program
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


def sdp_timing(families, group: str, repeats: int = 3) -> tuple[float, float, int]:
    """Seconds of one SDP solve and of the numpy re-check, and the LMI count.

    The boxes are the scheduled set's stance and swing boxes of ``group`` shrunk to 5% of
    their side about the nominal gains, with a Ki floor, so that the SDP is feasible.
    """
    gs = load_gain_set("data/gainsets/solo12_scheduled.json", check_plants=False, verify=False)
    boxes = {}
    for phase in ("stance", "swing"):
        lo, hi = (np.array(b, dtype=float) for b in gs.schedule[phase][group])
        nom = np.clip(gs.nominal[group], lo, hi)
        nom[1] = max(nom[1], 0.2 * hi[1])
        boxes[phase] = (nom + 0.05 * (lo - nom), nom + 0.05 * (hi - nom))
        boxes[phase][0][1] = max(boxes[phase][0][1], 0.1 * hi[1])
    cert = certify_switching(families[group], boxes, bisection_steps=0)  # compiles it too
    # One solve of the same program at the certificate's phase factors and a looser decay.
    problem = _setup(families[group], boxes, cert.config, None, "extreme")
    r, r_inv = problem["scale"]
    scaled = {ph: r @ problem["all"][ph][i] @ r_inv for ph, i in problem["ext"].items()}
    prog = _program(tuple((ph, m.shape[0]) for ph, m in scaled.items()), 6, 8)
    rho = {ph: float(cert.phase_rho[ph].max()) for ph in cert.phases}
    gamma = 0.5 * (1.0 + cert.rho)
    solve = []
    for _ in range(repeats):
        start = time.perf_counter()
        found = prog.solve(scaled, rho, gamma, problem["samples"], "CLARABEL")
        solve.append(time.perf_counter() - start)
    if found is None:
        raise RuntimeError("the timed SDP was infeasible")
    check = []
    for _ in range(repeats):
        start = time.perf_counter()
        verify_certificate(cert)
        check.append(time.perf_counter() - start)
    return min(solve), min(check), len(prog.problem.constraints)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--group", action="append", help="only this group (repeatable)")
    parser.add_argument("--samples", type=int, default=2000)
    parser.add_argument("--reference", type=int, default=60, help="python-control loops")
    parser.add_argument("--sdp", action="store_true", help="only the SDP case")
    args = parser.parse_args()
    robot = load_robot("solo12")
    families = linearize(robot)
    if not args.sdp:
        certify_case(args, robot, families)
    for group in args.group or ["HFE"]:
        solve, check, lmis = sdp_timing(families, group)
        print(
            f"SDP {group} (stance + swing, extreme plants, {lmis} LMIs): one solve "
            f"{solve:.2f} s (Clarabel, compiled program reused); numpy re-check "
            f"{check * 1e3:.1f} ms -> ratio {solve / check:,.0f}x"
        )


def certify_case(args, robot, families) -> None:
    """The margin certification case (the original benchmark)."""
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
