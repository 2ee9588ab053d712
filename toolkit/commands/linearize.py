"""``sacpid linearize``: linearised joint plants per group and operating point."""

from __future__ import annotations

import argparse

from toolkit.commands._common import print_json, robot_args, robot_families

__all__ = ["cmd_linearize", "register"]


def register(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add ``sacpid linearize`` to the subcommand parsers; returns its parser."""
    p = subparsers.add_parser(
        "linearize", help="linearised joint plants per group and operating point"
    )
    robot_args(p)
    p.set_defaults(handler=cmd_linearize)
    return p


def cmd_linearize(args: argparse.Namespace) -> int:
    """``sacpid linearize``: plant parameters per group and operating point."""
    robot, families = robot_families(args.robot)
    groups = [args.group] if args.group else list(families)
    rows = [p.to_record() for g in groups for p in families[g]]
    if args.json:
        print_json({"robot": robot.name, "plant_hash": families.hash(), "rows": rows})
        return 0
    print(f"Linearised joint plants of {robot.name} (dt = {robot.control_period * 1e3:g} ms)")
    header = f"{'group':6} {'joint':14} {'operating point':16} {'J kg m2':>10} {'k N m/rad':>10}"
    print(header + f" {'b N m s/rad':>11} {'contact':>7}")
    for r in rows:
        print(
            f"{r['group']:6} {r['joint']:14} {r['operating_point']:16} {r['inertia']:10.3e} "
            f"{r['stiffness']:10.3e} {r['damping']:11.3e} {'yes' if r['in_contact'] else 'no':>7}"
        )
    return 0
