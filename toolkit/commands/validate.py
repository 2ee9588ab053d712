"""``sacpid validate``: sim-versus-model validation of the joint loops, written as JSON.

Runs :func:`toolkit.sim.validation.validate` (per joint group: step response, Kp limit and Kd
chatter limit, PyBullet against the discrete analysis) and writes the results with provenance
(command, configuration, seed, toolkit and PyBullet versions, date) atomically to ``--out``.
The run is deterministic (no random input); the seed is recorded as 0 for the format's sake.
Exit status 0 when every check passes, 1 when one fails (the file is written either way).

``--stance`` validates the dead-load stance model instead (:mod:`toolkit.sim.stance_validation`:
base free, feet on the ground, ``--payload`` fractions; JSON and a plot, exit 0: the 20% target
is reported per onset, not failed), and ``--substep-table`` measures the swing and stance
limits at each ``--substeps`` count against the ZOH analysis (:mod:`toolkit.sim.substep_limits`).
``--stance-model contact_mimo`` scores the stance onsets against the whole-body model of
:mod:`toolkit.stance_model` instead of the dead-load plants, and ``--measured FILE`` takes the
measurements of a stored ``--stance`` run instead of simulating
(:func:`toolkit.sim.stance_scoring.stance_rescore`). ``--contact-certificate --gainset FILE``
checks a gain set's stance boxes on that whole-body model, fixed gains and switching
(:mod:`toolkit.certify.contact_certificate`; JSON and a plot, exit 0 when both hold, else 1).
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

#: Default output of each mode.
DEFAULT_OUT = {"swing": "data/results/sim_vs_model.json",
               "stance": "data/results/stance_validation.json",
               "substeps": "data/results/substep_limits.json",
               "contact": "data/results/contact_certificate.json"}  # fmt: skip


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
        "analysis' predictions. --stance: the robot standing (base free, feet on the ground, "
        "payloads), each group's Kp and Kd instability onsets against the dead-load stance "
        "model. --substep-table: both limits per physics sub-step count against the ZOH "
        "analysis.",
    )
    p.add_argument("--robot", default="solo12", help="robot name (default solo12)")
    p.add_argument("--leg", default=None, help="leg whose joints are tested (default: first)")
    p.add_argument("--group", action="append", help="only this group (repeatable)")
    p.add_argument(
        "--substeps", type=int, nargs="+", default=None,
        help="PyBullet physics sub-steps per 1 kHz control period (default 1 8; --stance: 1; "
        "--substep-table: 1 2 4 8)",
    )  # fmt: skip
    mode = p.add_mutually_exclusive_group()
    mode.add_argument(
        "--stance",
        action="store_true",
        help="validate the dead-load stance model: base free, feet on the ground",
    )
    mode.add_argument(
        "--substep-table",
        action="store_true",
        help="swing and stance limits against the ZOH analysis per --substeps",
    )
    mode.add_argument(
        "--contact-certificate",
        action="store_true",
        help="check --gainset's stance boxes on the whole-body contact stance model: every "
        "vertex's spectral radius and a switching LMI per group, per --payload",
    )
    p.add_argument(
        "--gainset",
        default=None,
        help="--contact-certificate: the gain set whose stance boxes are checked",
    )
    p.add_argument(
        "--all-groups-sdp",
        action="store_true",
        help="--contact-certificate: also solve the LMI of all groups switching at once "
        "(cutting planes over every vertex; 10-25 min per payload for Solo12, each round "
        "reported on stderr)",
    )
    p.add_argument(
        "--solver",
        choices=("CLARABEL", "SCS"),
        default=None,
        help="--contact-certificate: cvxpy solver of the LMI (default CLARABEL)",
    )
    p.add_argument(
        "--payload",
        dest="stance_payloads",  # a list: not the scalar --payload rule of evaluate/simulate
        type=float,
        nargs="+",
        default=None,
        help="--stance, --contact-certificate: base payload fractions (default 0 0.25 0.5)",
    )
    p.add_argument(
        "--onset",
        action="append",
        choices=("kp_low", "kp_high", "kd_high"),
        help="--stance: only this onset (repeatable; default all three)",
    )
    p.add_argument(
        "--stance-model",
        choices=("dead_load", "contact_mimo"),
        default=None,
        help="--stance: the model the onsets are predicted with (default dead_load; "
        "contact_mimo: the whole standing robot's joint loops, toolkit.stance_model)",
    )
    p.add_argument(
        "--hold-settled",
        action="store_true",
        help="--stance: switch the gains bumplessly about the settled pose (the reference "
        "becomes the settled pose, the PID's static torque joins the feedforward) instead of "
        "on the settling error, which saturates the high-Kp runs",
    )
    p.add_argument(
        "--measured",
        default=None,
        help="--stance: score the measurements of this stored --stance JSON instead of "
        "simulating (its rows' groups, payloads and onsets)",
    )
    p.add_argument(
        "--plot",
        default=None,
        help="--stance, --contact-certificate: PNG of the result (default: --out with .png)",
    )
    p.add_argument("--rotor-inertia", choices=("gear", "links"), default="gear",
                   help="PyBullet's rotor model (toolkit.sim.world; default gear)")  # fmt: skip
    p.add_argument("--out", default=None,
                   help="output JSON file (default data/results/sim_vs_model.json, "
                   "stance_validation.json with --stance, substep_limits.json with "
                   "--substep-table)")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print the summary rows as JSON")
    outputs(p, out="file", plot="file")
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
    from toolkit.errors import ToolkitInputError
    from toolkit.robots import load_robot

    mode = "stance" if args.stance else "substeps" if args.substep_table else "swing"
    if getattr(args, "contact_certificate", False):
        mode = "contact"
    sdp = getattr(args, "all_groups_sdp", False) or None
    solver = getattr(args, "solver", None)
    contact_only = (("--gainset", getattr(args, "gainset", None)), ("--solver", solver),
                    ("--all-groups-sdp", sdp))  # fmt: skip
    for flag, value in contact_only:
        if value is not None and mode != "contact":
            raise ToolkitInputError(f"{flag} needs --contact-certificate")
    if args.stance_payloads is not None and mode not in ("stance", "contact"):
        raise ToolkitInputError("--payload needs --stance or --contact-certificate")
    if args.plot is not None and mode not in ("stance", "contact"):
        raise ToolkitInputError("--plot needs --stance or --contact-certificate")
    if args.onset is not None and mode != "stance":
        raise ToolkitInputError("--onset needs --stance")
    for flag, value in (("--stance-model", args.stance_model), ("--measured", args.measured),
                        ("--hold-settled", args.hold_settled or None)):  # fmt: skip
        if value is not None and mode != "stance":
            raise ToolkitInputError(f"{flag} needs --stance")
    if mode != "swing" and (args.leg is not None or args.rotor_inertia != "gear"):
        raise ToolkitInputError("--leg and --rotor-inertia apply to the swing-leg validation only")
    if args.substeps is not None and any(not 1 <= n <= 64 for n in args.substeps):
        raise ToolkitInputError(f"--substeps must be integers in 1..64, got {args.substeps}")
    if mode == "contact":
        _check_contact(args)
    if mode == "stance" and args.substeps is not None and len(args.substeps) != 1:
        raise ToolkitInputError("--stance takes one --substeps count (use --substep-table)")
    args.out = args.out or DEFAULT_OUT[mode]
    robot = load_robot(args.robot)
    for g in args.group or ():
        if g not in robot.groups:
            raise ToolkitInputError(f"unknown group {g!r}; groups: {', '.join(robot.groups)}")
    if mode == "contact":
        from toolkit.commands.validate_contact import cmd_contact

        return cmd_contact(args, robot)
    if mode == "stance":
        return _cmd_stance(args, robot)
    if mode == "substeps":
        return _cmd_substep_table(args, robot)
    return _cmd_swing(args, robot)


def _check_contact(args: argparse.Namespace) -> None:
    """Refuse what ``--contact-certificate`` cannot use, before any work."""
    from pathlib import Path

    from toolkit.errors import ToolkitInputError

    if args.gainset is None:
        raise ToolkitInputError("--contact-certificate needs --gainset FILE")
    if not Path(args.gainset).is_file():
        raise ToolkitInputError(f"--gainset {args.gainset}: no such file")
    if args.substeps is not None:
        raise ToolkitInputError("--substeps does not apply to --contact-certificate (ZOH model)")
    for p in args.stance_payloads or ():
        if not (math.isfinite(p) and 0.0 <= p <= 2.0):
            raise ToolkitInputError(f"--payload fractions must lie in [0, 2], got {p:g}")


def _provenance(args: argparse.Namespace, robot: Any, config: dict[str, Any], started) -> dict:
    import pybullet

    from toolkit._provenance import __version__, dependency_versions

    argv = sys.argv[1:] if sys.argv[1:] and sys.argv[1] == "validate" else None
    command = "sacpid " + shlex.join(argv) if argv else _command_of(args)
    return {
        "command": command,
        "robot": robot.name,
        "config": config,
        "seed": 0,
        "deterministic": True,
        "toolkit_version": __version__,
        "versions": dependency_versions(),
        "pybullet_api_version": pybullet.getAPIVersion(),
        "date": started.isoformat(timespec="seconds"),
    }


def _command_of(args: argparse.Namespace) -> str:
    """The command line of ``args`` (a call of the handler not from the shell)."""
    words = ["sacpid", "validate"]
    words += ["--stance"] if args.stance else ["--substep-table"] if args.substep_table else []
    for flag, values in (("--group", args.group), ("--onset", args.onset)):
        for v in values or ():
            words += [flag, v]
    for flag, values in (("--payload", args.stance_payloads), ("--substeps", args.substeps)):
        if values:
            words += [flag, *map(str, values)]
    for flag, value in (("--stance-model", getattr(args, "stance_model", None)),
                        ("--measured", getattr(args, "measured", None))):  # fmt: skip
        if value is not None:
            words += [flag, str(value)]
    if getattr(args, "hold_settled", False):
        words += ["--hold-settled"]
    return shlex.join([*words, "--out", str(args.out)])


def _cmd_stance(args: argparse.Namespace, robot: Any) -> int:
    from pathlib import Path

    from toolkit._io import atomic_write_text
    from toolkit.errors import ToolkitInputError
    from toolkit.pid import HAND_TUNED_GAINS
    from toolkit.sim.stance_scoring import stance_rescore
    from toolkit.sim.stance_validation import StanceConfig, stance_plot, stance_validate

    if args.measured is not None and (args.stance_payloads or args.group or args.onset
                                      or args.substeps or args.hold_settled):  # fmt: skip
        raise ToolkitInputError(
            "--measured scores the stored run's rows: --payload, --group, --onset, "
            "--substeps and --hold-settled do not apply"
        )
    stored = _stored_stance(args.measured, robot.name) if args.measured is not None else None
    # The stored run's nominal gains, so its rows are predicted at the gains they were run at.
    stored_cfg = ((stored or {}).get("provenance") or {}).get("config") or {}
    nominal = tuple(float(g) for g in stored_cfg.get("nominal", HAND_TUNED_GAINS))
    config = StanceConfig(
        nominal=(nominal[0], nominal[1], nominal[2]),
        payloads=tuple(args.stance_payloads) if args.stance_payloads else (0.0, 0.25, 0.5),
        groups=tuple(args.group) if args.group else None,
        substeps=int(args.substeps[0]) if args.substeps else 1,
        onsets=tuple(dict.fromkeys(args.onset)) if args.onset else ("kp_low", "kp_high", "kd_high"),
        stance_model=args.stance_model or "dead_load",
        hold_settled=bool(args.hold_settled),
    )
    started = _dt.datetime.now(_dt.UTC)
    extra: dict[str, Any] = {}
    if stored is not None:
        if Path(args.measured).resolve() == Path(args.out).resolve():
            raise ToolkitInputError("--out must differ from --measured (the stored run is kept)")
        result = stance_rescore(robot, stored, config)
        # The measurements' own provenance: which run, which command, which simulator.
        extra["measured"] = {"file": str(args.measured),
                             "provenance": stored.get("provenance")}  # fmt: skip
    else:
        result = stance_validate(robot, config)
    plot = Path(args.plot) if args.plot else Path(args.out).with_suffix(".png")
    prov = {**_provenance(args, robot, config.as_dict(), started), **extra, "plots": [str(plot)]}
    doc = {"provenance": prov, **result}
    path = atomic_write_text(args.out, json.dumps(_clean(doc), indent=1) + "\n")
    stance_plot(result, plot, prov)
    rows = result["rows"]
    if args.json:
        print(json.dumps(_clean({"out": str(path), "plot": str(plot), "rows": rows})))
        return 0
    print(f"{'group':5} {'payload':>7} {'onset':8} {'predicted':>10} {'measured':>10} "
          f"{'rel.err':>8}  within 20%")  # fmt: skip
    for r in rows:
        rel = "" if not math.isfinite(r["rel_error"]) else f"{r['rel_error']:+8.3f}"
        ok = "yes" if r["within_target"] else "NO"
        print(f"{r['group']:5} {r['payload']:7.2f} {r['onset']:8} {r['predicted']:10.4g} "
              f"{r['measured']:10.4g} {rel:>8}  {ok}")  # fmt: skip
    print(f"wrote {path} and {plot}")
    return 0


def _stored_stance(path: str, robot: str) -> dict[str, Any]:
    """The stored ``--stance`` document at ``path``, refused in one line if it is not one."""
    from pathlib import Path

    from toolkit.errors import ToolkitInputError

    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise ToolkitInputError(f"--measured {path}: cannot read a JSON document ({exc})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("rows"), list):
        raise ToolkitInputError(f"--measured {path}: not a --stance result (no rows)")
    stored_robot = (doc.get("provenance") or {}).get("robot")
    if stored_robot not in (None, robot):
        raise ToolkitInputError(f"--measured {path} was measured on {stored_robot}, not {robot}")
    return doc


def _cmd_substep_table(args: argparse.Namespace, robot: Any) -> int:
    from toolkit._io import atomic_write_text
    from toolkit.sim.substep_limits import substep_limits

    substeps = tuple(args.substeps) if args.substeps else (1, 2, 4, 8)
    groups = tuple(args.group) if args.group else None
    started = _dt.datetime.now(_dt.UTC)
    result = substep_limits(robot, substeps, groups=groups)
    config = {"substeps": list(substeps), "groups": groups, "swing": "ValidationConfig()",
              "stance": "StanceConfig(payloads=(0.0,), onsets=('kp_high', 'kd_high'))"}  # fmt: skip
    doc = {"provenance": _provenance(args, robot, config, started), **result}
    path = atomic_write_text(args.out, json.dumps(_clean(doc), indent=1) + "\n")
    if args.json:
        print(json.dumps(_clean({"out": str(path), **result})))
        return 0
    print(f"{'part':6} {'group':5} {'limit':8} {'sub':>3} {'predicted':>10} {'measured':>10} "
          f"{'rel.err':>8}")  # fmt: skip
    for r in result["rows"]:
        print(
            f"{r['part']:6} {r['group']:5} {r['limit']:8} {r['substeps']:>3} "
            f"{r['predicted']:10.4g} {r['measured']:10.4g} {r['rel_error']:+8.3f}"
        )
    print(f"smallest sub-step count within 10%: {result['smallest_within_10pct']}; wrote {path}")
    return 0


def _cmd_swing(args: argparse.Namespace, robot: Any) -> int:
    from toolkit._io import atomic_write_text
    from toolkit.errors import ToolkitInputError
    from toolkit.sim.validation import ValidationConfig, validate

    leg = args.leg or robot.legs[0]
    if leg not in robot.legs:
        raise ToolkitInputError(f"unknown leg {leg!r}; legs: {', '.join(robot.legs)}")
    config = ValidationConfig(
        leg=leg,
        substeps=tuple(args.substeps) if args.substeps else (1, 8),
        groups=tuple(args.group) if args.group else None,
        rotor_inertia=args.rotor_inertia,
    )
    started = _dt.datetime.now(_dt.UTC)
    result = validate(robot, config)
    rows = summary_rows(result)
    doc = {
        "provenance": _provenance(args, robot, config.as_dict(), started),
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
