"""``sacpid margins``: margins of PID gains over a robot's plant family, or of any loop.

Rows come worst case first; JSON writes infinite margins (no crossover) as ``null``.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from toolkit.commands._common import (
    check_gains,
    gain_args,
    margin_record,
    print_json,
    print_margin_table,
    robot_families,
)
from toolkit.errors import ToolkitInputError

__all__ = ["cmd_margins", "register"]


def register(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add ``sacpid margins`` to the subcommand parsers; returns its parser."""
    p = subparsers.add_parser(
        "margins",
        help="stability margins of PID gains over a robot's plant family, or of any loop",
        description="Margins of a PID around a robot's joint plants (--robot) or around any "
        "transfer function (--num/--den). Rows come worst case first.",
    )
    p.add_argument("--robot", help="robot name (default solo12 unless --num/--den are given)")
    p.add_argument("--group", help="only this joint group")
    p.add_argument("--num", type=float, nargs="+", help="plant numerator, descending powers")
    p.add_argument("--den", type=float, nargs="+", help="plant denominator, descending powers")
    p.add_argument("--dt", type=float, help="sample time of the plant in s (0: continuous)")
    p.add_argument("--pid-dt", type=float, help="sample time of the PID (default: the plant's)")
    gain_args(p)
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(handler=cmd_margins)
    return p


def cmd_margins(args: argparse.Namespace) -> int:
    """``sacpid margins``: per-group margins over the plant family, worst case first."""
    kp = 3.0 if args.kp is None else args.kp
    kd = (0.3 if args.num is None else 0.0) if args.kd is None else args.kd
    gains = np.array([kp, args.ki, kd])
    check_gains(gains)
    if (args.num is None) != (args.den is None):
        raise ToolkitInputError("--num and --den go together")
    if args.num is not None:
        if args.robot or args.group:
            raise ToolkitInputError("give either --robot/--group or --num/--den, not both")
        rows = _tf_margin_rows(args, gains)
        title = f"loop {args.num} / {args.den}"
    else:
        rows = _robot_margin_rows(args, gains)
        title = f"robot {args.robot or 'solo12'}"
    if args.json:
        print_json({"gains": {"kp": kp, "ki": args.ki, "kd": kd}, "rows": rows})
        return 0
    print(f"Margins of Kp {kp:g}, Ki {args.ki:g}, Kd {kd:g} for {title} (worst case first)")
    print_margin_table(rows)
    return 0


def _robot_margin_rows(args: argparse.Namespace, gains: np.ndarray) -> list[dict]:
    from toolkit.loops import family_margins
    from toolkit.pid import PIDConfig

    robot, families = robot_families(args.robot or "solo12")
    dt = robot.control_period if args.pid_dt is None else args.pid_dt
    if args.dt is not None and not math.isclose(args.dt, robot.control_period):
        raise ToolkitInputError(
            f"mismatched sample times: --dt {args.dt} s but {robot.name}'s plants are sampled "
            f"at {robot.control_period} s"
        )
    cutoff = 200.0 if args.derivative_cutoff_hz is None else args.derivative_cutoff_hz
    config = PIDConfig(dt=dt, derivative_cutoff_hz=cutoff, delay_samples=args.delay)
    groups = [args.group] if args.group else list(families)
    rows: list[dict] = []
    for group in groups:
        fam = families[group]
        m = family_margins(gains[None, :], fam, config)
        worst = m.worst(axis=-1)
        group_rows = [
            {
                "group": group,
                "joint": p.joint,
                "operating_point": p.operating_point,
                **margin_record(m, (0, i)),
            }
            for i, p in enumerate(fam)
        ]
        # Worst first. Ms rounded to 6 digits, ties kept in the family's order: mirrored legs
        # have the same Ms but for the last bits, which differ between builds of Pinocchio.
        group_rows.sort(key=lambda r: (r["stable"], -float(f"{r['ms']:.6g}")))
        rows.append(
            {
                "group": group,
                "joint": f"{len(fam)} plants",
                "operating_point": "worst",
                **margin_record(worst, 0),
            }
        )
        rows.extend(group_rows)
    return rows


def _tf_margin_rows(args: argparse.Namespace, gains: np.ndarray) -> list[dict]:
    from toolkit._poly import pad_left
    from toolkit.margins import TransferFunctionLoops, margins
    from toolkit.pid import PIDConfig, pid_polynomials

    num, den = np.asarray(args.num, float), np.asarray(args.den, float)
    for name, arr in (("--num", num), ("--den", den)):
        if not np.all(np.isfinite(arr)):
            raise ToolkitInputError(f"{name} coefficients must be finite, got {arr.tolist()}")
    if not np.any(den):
        raise ToolkitInputError("--den must have a nonzero coefficient")
    if np.trim_zeros(num, "f").size > np.trim_zeros(den, "f").size:
        raise ToolkitInputError("the plant is improper: --num has a higher degree than --den")
    dt = 0.0 if args.dt is None else args.dt
    pid_dt = dt if args.pid_dt is None else args.pid_dt
    if dt < 0 or not math.isfinite(dt):
        raise ToolkitInputError(f"--dt must be >= 0, got {dt}")
    if not math.isclose(dt, pid_dt):
        raise ToolkitInputError(
            f"mismatched sample times: plant --dt {dt} s, PID --pid-dt {pid_dt} s"
        )
    if gains[2] > 0 and args.derivative_cutoff_hz is None:
        raise ToolkitInputError("a derivative term needs a filter: give --derivative-cutoff-hz")
    delay = args.delay if dt > 0 else 0
    config = PIDConfig(dt=dt, derivative_cutoff_hz=args.derivative_cutoff_hz, delay_samples=delay)
    cn, cd = pid_polynomials(gains, config)
    # numpy's polymul (it trims leading zeros of the user's coefficients), then equal widths
    ln, ld = np.polymul(cn, num), np.polymul(cd, den)
    width = max(ln.size, ld.size)
    ln, ld = pad_left(ln, width), pad_left(ld, width)
    m = margins(TransferFunctionLoops(ln[None, :], ld[None, :], dt=dt))
    return [{"group": "loop", "joint": "-", "operating_point": "-", **margin_record(m, 0)}]
