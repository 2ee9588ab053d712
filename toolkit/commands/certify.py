"""``sacpid certify``: margin-optimal gains and a certified gain box per joint group.

Prints a summary table (nominal gains, box, worst margins found in the box, evidence) and
writes the gain-set JSON atomically; with ``--json`` the summary is also printed as JSON. An
infeasible spec exits with status 2, naming the group and the best Ms, and writes nothing.
``--scheduled`` adds one certified box per gait phase (stance, swing) and group, with a
dwell-time certificate for switching between them (:mod:`toolkit.certify.schedule`).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from typing import Any

from toolkit.commands._common import outputs

__all__ = ["cmd_certify", "register", "schedule_rows", "summary_rows"]


def register(subparsers) -> argparse.ArgumentParser:
    """Add the ``certify`` subcommand to an ``argparse`` subparsers object.

    Examples
    --------
    >>> p = argparse.ArgumentParser(); sub = p.add_subparsers(); _ = register(sub)
    >>> p.parse_args(["certify", "--out", "g.json"]).samples
    2000
    """
    p = subparsers.add_parser(
        "certify",
        help="margin-optimal fixed gains and the certified gain box per joint group",
        description="Design the margin-optimal (max Ki) fixed PID gains per joint group and "
        "the largest verified (Kp, Ki, Kd) box around them that meets the margin spec for "
        "every linearised plant; write the gain set as JSON.",
    )
    p.add_argument("--robot", default="solo12", help="robot name (default solo12)")
    p.add_argument("--spec", help="margin spec TOML (default: configs/margins.toml defaults)")
    p.add_argument("--group", action="append", help="only this group (repeatable)")
    p.add_argument("--samples", type=int, default=2000, help="dense samples per box (2000)")
    p.add_argument("--adversarial-starts", type=int, default=8, help="IPOPT starts (8)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random samples (0)")
    p.add_argument("--out", required=True, help="gain-set JSON, e.g. data/gainsets/solo12.json")
    p.add_argument("--json", action="store_true", help="also print the summary as JSON")
    p.add_argument(
        "--scheduled",
        action="store_true",
        help="also certify a stance box and a swing box per group, against that phase's "
        "plants, with a dwell-time certificate for switching between them",
    )
    p.add_argument(
        "--decision-hz",
        type=float,
        default=50.0,
        help="agent decision rate the schedule's dwell is compared with (50)",
    )
    outputs(p, out="file")
    p.set_defaults(handler=cmd_certify)
    return p


def cmd_certify(args: argparse.Namespace) -> int:
    """Handler of ``sacpid certify``; returns the exit status."""
    from toolkit.certify import certify
    from toolkit.certify.gainset import save_gain_set
    from toolkit.certify.spec import MarginSpec, load_margin_spec
    from toolkit.errors import ToolkitInputError
    from toolkit.robots import load_robot

    if args.samples < 130:
        raise ToolkitInputError(
            f"--samples must be >= 130 (125 grid points + random), got {args.samples}"
        )
    if args.adversarial_starts < 1:
        raise ToolkitInputError(f"--adversarial-starts must be >= 1, got {args.adversarial_starts}")
    spec = load_margin_spec(args.spec) if args.spec else MarginSpec()
    robot = load_robot(args.robot)
    command = "sacpid " + shlex.join(sys.argv[1:]) if sys.argv[1:] else "sacpid certify"
    quiet = args.json
    gain_set = certify(
        robot, spec, groups=args.group, samples=args.samples, seed=args.seed,
        adversarial_starts=args.adversarial_starts, command=command,
        progress=None if quiet else (lambda msg: print(msg, file=sys.stderr, flush=True)),
    )  # fmt: skip
    if args.scheduled:
        from toolkit.certify.schedule import schedule_gain_set

        gain_set = schedule_gain_set(
            gain_set, robot, samples=args.samples, seed=args.seed,
            adversarial_starts=args.adversarial_starts, decision_hz=args.decision_hz,
            progress=None if quiet else (lambda msg: print(msg, file=sys.stderr, flush=True)),
        )  # fmt: skip
    if args.spec:
        gain_set = _with_spec_path(gain_set, args.spec)
    path = save_gain_set(gain_set, args.out)
    rows = summary_rows(gain_set)
    schedule = schedule_rows(gain_set)
    if args.json:
        doc = {"out": str(path), "groups": rows}
        if schedule:
            doc["schedule"] = schedule
        print(json.dumps(doc, indent=2, allow_nan=False))
    else:
        print(_table(rows))
        if schedule:
            print()
            print(_schedule_table(schedule))
        print(f"wrote {path}")
    return 0


def schedule_rows(gain_set) -> list[dict[str, Any]]:
    """One row per group and phase of a scheduled set (empty when not scheduled)."""
    if not gain_set.scheduled:
        return []
    dwell = gain_set.evidence.get("schedule", {}).get("dwell", {})
    rows = []
    for g in gain_set.groups:
        cert = dwell.get(g, {})
        for phase, (lo, hi) in ((p, gain_set.schedule[p][g]) for p in gain_set.schedule):
            rows.append(
                {
                    "group": g,
                    "phase": phase,
                    "lower": lo.tolist(),
                    "upper": hi.tolist(),
                    "max_dwell_samples": cert.get("max_dwell_samples"),
                    "decision_updates_certified": cert.get("decision_updates_certified"),
                }
            )
    return rows


def _schedule_table(rows: list[dict[str, Any]]) -> str:
    head = (
        f"{'group':<5} {'phase':<6} {'Kp box':<15} {'Ki box':<15} {'Kd box':<15} "
        f"{'dwell':>6} {'per-decision':>12}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        box = [f"{lo:.4g}-{hi:.4g}" for lo, hi in zip(r["lower"], r["upper"], strict=True)]
        per_decision = {True: "yes", False: "no", None: "-"}[r["decision_updates_certified"]]
        lines.append(
            f"{r['group']:<5} {r['phase']:<6} {box[0]:<15} {box[1]:<15} {box[2]:<15} "
            f"{r['max_dwell_samples'] or '-':>6} {per_decision:>12}"
        )
    return "\n".join(lines)


def summary_rows(gain_set) -> list[dict[str, Any]]:
    """One summary row per group: nominal gains, box, worst margins in the box, evidence."""
    rows = []
    for g in gain_set.groups:
        ev = gain_set.evidence.get(g, {})
        worst = ev.get("worst", {})
        lo, hi = gain_set.bounds[g]
        rows.append(
            {
                "group": g,
                "nominal": gain_set.nominal[g].tolist(),
                "lower": lo.tolist(),
                "upper": hi.tolist(),
                "worst_gain_margin_db": worst.get("gain_margin_db", {}).get("value"),
                "worst_phase_margin_deg": worst.get("phase_margin_deg", {}).get("value"),
                "worst_delay_margin_s": worst.get("delay_margin_s", {}).get("value"),
                "worst_ms": worst.get("ms", {}).get("value"),
                "adversarial_worst_ms": ev.get("adversarial", {}).get("worst_ms"),
                "samples": ev.get("samples"),
                "plants": ev.get("plants"),
            }
        )
    return rows


def _with_spec_path(gain_set, spec_path: str):
    import dataclasses

    prov = dict(gain_set.provenance, spec_file=spec_path)
    return dataclasses.replace(gain_set, provenance=prov)


def _table(rows: list[dict[str, Any]]) -> str:
    def f(x, fmt):
        return "-" if x is None else format(x, fmt)

    head = (
        f"{'group':<5} {'nominal Kp/Ki/Kd':<24} {'Kp box':<15} {'Ki box':<15} {'Kd box':<15} "
        f"{'GM dB':>6} {'PM deg':>6} {'Ms':>5} {'adv Ms':>6} {'samples':>8}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        nom = "/".join(f"{v:.4g}" for v in r["nominal"])
        box = [f"{lo:.4g}-{hi:.4g}" for lo, hi in zip(r["lower"], r["upper"], strict=True)]
        lines.append(
            f"{r['group']:<5} {nom:<24} {box[0]:<15} {box[1]:<15} {box[2]:<15} "
            f"{f(r['worst_gain_margin_db'], '6.2f')} {f(r['worst_phase_margin_deg'], '6.1f')} "
            f"{f(r['worst_ms'], '5.2f')} {f(r['adversarial_worst_ms'], '6.2f')} "
            f"{r['samples'] or 0:>4} x {r['plants'] or 0}"
        )
    return "\n".join(lines)
