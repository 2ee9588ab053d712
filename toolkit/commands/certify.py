"""``sacpid certify``: margin-optimal gains and a certified gain box per joint group.

Prints a summary table (nominal gains, box, worst margins found in the box, evidence) and
writes the gain-set JSON atomically; with ``--json`` the summary is also printed as JSON. An
infeasible spec exits with status 2, naming the group and the best Ms, and writes nothing.
``--scheduled`` adds one certified box per gait phase (stance, swing) and group, with a
dwell-time certificate for switching between them (:mod:`toolkit.certify.schedule`).
Then, unless ``--margin-only``, every box shrinks to where the switched-system certificate
holds (gains anywhere in the box at every sample, the gait's stance/swing switching, every
plant of the family; :mod:`toolkit.certify.lmi`), and the certificate and the falsifier's
worst growth are embedded (schema 2, :mod:`toolkit.certify.proof`) and printed. The tables
(rows, text and the docs' Markdown) are in :mod:`toolkit.commands.certify_tables`, re-exported
here.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from typing import Any

from toolkit.commands._common import outputs
from toolkit.commands.certify_tables import (
    _schedule_table,
    _table,
    schedule_rows,
    summary_rows,
    switching_markdown,
    switching_rows,
    switching_table,
    touchdown_markdown,
    touchdown_rows,
    touchdown_text,
)

__all__ = [
    "cmd_certify",
    "register",
    "schedule_rows",
    "summary_rows",
    "switching_markdown",
    "switching_rows",
    "switching_table",
    "touchdown_markdown",
    "touchdown_rows",
    "touchdown_text",
]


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
        "every linearised plant, then shrink the boxes to where a switched-system "
        "certificate holds (gains changing in them at every sample and with the gait); "
        "write the gain set, with its proof, as JSON.",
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
    p.add_argument(
        "--switching",
        action="store_true",
        help="shrink each box to where a switched-system certificate holds (gains changing "
        "arbitrarily in the box at every sample, stance/swing switching at the trot's phase "
        "durations, every plant, a Ki floor) and embed the certificate (schema 2); the "
        "default, kept for old command lines",
    )
    p.add_argument(
        "--margin-only",
        action="store_true",
        help="skip the switching certificate: boxes certified for fixed gains only (schema "
        "1; gains that change in them are not covered)",
    )
    p.add_argument(
        "--ki-floor",
        type=float,
        default=0.2,
        help="Ki floor of the switching certificate, fraction of each box's upper Ki, "
        "lowered to the nominal Ki where that is smaller (0.2)",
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
    if not 0.0 < args.ki_floor < 1.0:
        raise ToolkitInputError(f"--ki-floor must lie in (0, 1), got {args.ki_floor}")
    if args.adversarial_starts < 1:
        raise ToolkitInputError(f"--adversarial-starts must be >= 1, got {args.adversarial_starts}")
    if args.switching and args.margin_only:
        raise ToolkitInputError("--switching and --margin-only exclude each other")
    args.switching = not args.margin_only
    if args.switching:  # the commit of the code that runs, read now (the run takes minutes)
        from toolkit._provenance import code_commit

        args.commit = code_commit()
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
    if args.switching:
        gain_set = _switching(gain_set, args, quiet)
    if args.spec:
        gain_set = _with_spec_path(gain_set, args.spec)
    path = save_gain_set(gain_set, args.out)
    rows = summary_rows(gain_set)
    schedule = schedule_rows(gain_set)
    switching = switching_rows(gain_set)
    if args.json:
        doc: dict[str, Any] = {"out": str(path), "groups": rows}
        if schedule:
            doc["schedule"] = schedule
        if switching:
            doc["switching"] = switching
            doc["touchdown"] = touchdown_rows(gain_set)
        print(json.dumps(doc, indent=2, allow_nan=False))
    else:
        print(_table(rows))
        if schedule:
            print()
            print(_schedule_table(schedule))
        if switching:
            print()
            print(switching_table(switching))
            print(touchdown_text(touchdown_rows(gain_set)))
        print(f"wrote {path}")
    return 0


def _switching(gain_set, args: argparse.Namespace, quiet: bool):
    """The ``--switching`` step: certified boxes, the proof embedded, provenance recorded."""
    import dataclasses
    import time

    from toolkit._provenance import __version__, dependency_versions
    from toolkit.certify.proof import families_of, switching_gain_set

    start = time.perf_counter()
    out = switching_gain_set(
        gain_set, families_of(gain_set.robot), ki_floor=args.ki_floor, seed=args.seed,
        progress=None if quiet else (lambda msg: print(msg, file=sys.stderr, flush=True)),
    )  # fmt: skip
    prov = dict(out.provenance)
    prov["switching"] = {
        "ki_floor_fraction": args.ki_floor,
        "seed": args.seed,
        "toolkit_version": __version__,
        "versions": dependency_versions(),
        "commit": getattr(args, "commit", None),
        "seconds": round(time.perf_counter() - start, 1),
    }
    return dataclasses.replace(out, provenance=prov)


def _with_spec_path(gain_set, spec_path: str):
    import dataclasses

    prov = dict(gain_set.provenance, spec_file=spec_path)
    return dataclasses.replace(gain_set, provenance=prov)
