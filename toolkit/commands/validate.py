"""``sacpid validate``: sim-versus-model validation of the joint loops, written as JSON.

Runs :func:`toolkit.sim.validation.validate` (per joint group: step response, Kp limit and Kd
chatter limit, PyBullet against the discrete analysis) and writes the results with provenance
(command, configuration, seed, toolkit and PyBullet versions, date) atomically to ``--out``.
The run is deterministic (no random input); the seed is recorded as 0 for the format's sake.
Exit status 0 when every check passes, 1 when one fails (the file is written either way).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import shlex
import sys
from typing import Any

from toolkit.commands._common import outputs

__all__ = ["cmd_validate", "register", "summary_rows"]


def register(subparsers) -> argparse.ArgumentParser:
    """Add the ``validate`` subcommand to an ``argparse`` subparsers object.

    Examples
    --------
    >>> p = argparse.ArgumentParser(); sub = p.add_subparsers(); _ = register(sub)
    >>> p.parse_args(["validate", "--out", "v.json"]).robot
    'solo12'
    """
    p = subparsers.add_parser(
        "validate",
        help="sim-versus-model validation: PyBullet step responses and stability limits "
        "against the discrete analysis",
        description="Per joint group, with the base fixed and the leg in the air: the step "
        "response, the Kp limit and the Kd (chatter) limit measured in PyBullet against the "
        "analysis' predictions.",
    )
    p.add_argument("--robot", default="solo12", help="robot name (default solo12)")
    p.add_argument("--leg", default=None, help="leg whose joints are tested (default: first)")
    p.add_argument("--group", action="append", help="only this group (repeatable)")
    p.add_argument(
        "--substeps", type=int, nargs="+", default=[1, 8], help="PyBullet substeps (1 8)"
    )
    p.add_argument("--rotor-inertia", choices=("gear", "links"), default="gear",
                   help="PyBullet's rotor model (toolkit.sim.world; default gear)")  # fmt: skip
    p.add_argument("--out", default="data/results/sim_vs_model.json", help="output JSON file")
    p.add_argument("--json", action="store_true", help="print the summary rows as JSON")
    outputs(p, out="file")
    p.set_defaults(handler=cmd_validate)
    return p


def summary_rows(result: dict[str, Any]) -> list[dict[str, Any]]:
    """One flat row per check of a :func:`toolkit.sim.validation.validate` result.

    Examples
    --------
    >>> summary_rows({"groups": {}, "passed": True})
    []
    """
    rows = []
    for group, res in result["groups"].items():
        for run in res["runs"]:
            sub = run["substeps"]
            for step in run["steps"]:
                for metric in ("rise_time_s", "overshoot_pct"):
                    pred, meas = step["predicted"][metric], step["measured"][metric]
                    rows.append({
                        "group": group, "check": f"step {metric}", "gains": step["gains"],
                        "substeps": sub, "predicted": pred,
                        "predicted_sim_integrator": step["predicted_sim_integrator"][metric],
                        "measured": meas,
                        "rel_error": meas / pred - 1 if pred else None,
                        "tolerance": step["tolerance"], "passed": step["passed"],
                    })  # fmt: skip
            limits = [(k, v) for k, v in run["limits"].items()]
            limits += [(f"{k} free leg", v) for k, v in run.get("free_leg", {}).items()]
            for which, lim in limits:
                rows.append({
                    "group": group, "check": f"{which} limit", "fixed": lim["fixed"],
                    "substeps": sub, "predicted": lim["predicted"],
                    "predicted_sim_integrator": lim["predicted_sim_integrator"],
                    "measured": lim["measured"], "rel_error": lim["rel_error"],
                    "rel_error_sim_integrator": lim["rel_error_sim_integrator"],
                    "tolerance": lim["tolerance_sim_integrator"],
                    "analysis_rule": lim["analysis_rule"], "passed": lim["passed"],
                })  # fmt: skip
    return rows


def _clean(obj: Any) -> Any:
    """Non-finite floats become ``None`` (JSON has no infinity)."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if hasattr(obj, "item") and not isinstance(obj, str):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def cmd_validate(args: argparse.Namespace) -> int:
    """Handler of ``sacpid validate``; returns the exit status."""
    import pybullet

    from toolkit._io import atomic_write_text
    from toolkit._provenance import __version__
    from toolkit.errors import ToolkitInputError
    from toolkit.robots import load_robot
    from toolkit.sim.validation import ValidationConfig, validate

    robot = load_robot(args.robot)
    leg = args.leg or robot.legs[0]
    if leg not in robot.legs:
        raise ToolkitInputError(f"unknown leg {leg!r}; legs: {', '.join(robot.legs)}")
    for g in args.group or ():
        if g not in robot.groups:
            raise ToolkitInputError(f"unknown group {g!r}; groups: {', '.join(robot.groups)}")
    config = ValidationConfig(
        leg=leg,
        substeps=tuple(args.substeps),
        groups=tuple(args.group) if args.group else None,
        rotor_inertia=args.rotor_inertia,
    )
    started = _dt.datetime.now(_dt.UTC)
    result = validate(robot, config)
    rows = summary_rows(result)
    argv = sys.argv[1:] if sys.argv[1:] and sys.argv[1] == "validate" else None
    command = "sacpid " + shlex.join(argv) if argv else f"sacpid validate --out {args.out}"
    doc = {
        "provenance": {
            "command": command,
            "robot": robot.name,
            "config": config.as_dict(),
            "seed": 0,
            "deterministic": True,
            "toolkit_version": __version__,
            "pybullet_api_version": pybullet.getAPIVersion(),
            "date": started.isoformat(timespec="seconds"),
        },
        "passed": result["passed"],
        "summary": rows,
        "groups": result["groups"],
    }
    path = atomic_write_text(args.out, json.dumps(_clean(doc), indent=1) + "\n")
    if args.json:
        print(json.dumps(_clean({"out": str(path), "passed": result["passed"], "rows": rows})))
    else:
        print(f"{'group':5} {'check':20} {'sub':>3} {'predicted':>10} {'sim-int':>10} "
              f"{'measured':>10} {'rel.err':>8}  pass")  # fmt: skip
        for r in rows:
            rel = "" if r["rel_error"] is None else f"{r['rel_error']:+8.3f}"
            print(f"{r['group']:5} {r['check']:20} {r['substeps']:>3} {r['predicted']:10.4g} "
                  f"{r['predicted_sim_integrator']:10.4g} {r['measured']:10.4g} {rel:>8}  "
                  f"{'yes' if r['passed'] else 'NO'}")  # fmt: skip
        print(f"wrote {path}; {'all checks passed' if result['passed'] else 'a check FAILED'}")
    return 0 if result["passed"] else 1
