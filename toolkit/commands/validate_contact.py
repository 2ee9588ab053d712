"""``sacpid validate --contact-certificate``: a gain set's stance boxes on the contact model.

Runs :func:`toolkit.certify.contact_certificate.contact_certificate` on ``--gainset`` and
writes its JSON (provenance: command, gain set path and SHA-256, toolkit version, commit, date)
atomically to ``--out``, and the plot (:func:`toolkit.certify.contact_plot.contact_plot`).
Exit 0 when the fixed-gain check and every one-group switching LMI hold, else 1 (the files are
written either way). The options are checked by :func:`toolkit.commands.validate.cmd_validate`.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import hashlib
import json
import shlex
import sys
from pathlib import Path
from typing import Any

__all__ = ["cmd_contact"]


def cmd_contact(args: argparse.Namespace, robot: Any) -> int:
    """Handler of ``sacpid validate --contact-certificate``; returns the exit status."""
    from toolkit._io import atomic_write_text, plain_json
    from toolkit._provenance import __version__, code_commit, dependency_versions
    from toolkit.certify.contact_certificate import DECAY_FRACTION, contact_certificate
    from toolkit.certify.contact_plot import contact_plot
    from toolkit.certify.gainset_io import load_gain_set
    from toolkit.errors import ToolkitInputError

    commit = code_commit()
    started = _dt.datetime.now(_dt.UTC)
    gain_set = load_gain_set(args.gainset)
    if gain_set.robot != robot.name:
        raise ToolkitInputError(
            f"--gainset {args.gainset} is for {gain_set.robot}, not {robot.name}"
        )
    payloads = tuple(args.stance_payloads) if args.stance_payloads else (0.0, 0.25, 0.5)
    solver = args.solver or "CLARABEL"
    groups = tuple(dict.fromkeys(args.group)) if args.group else None
    sdp = bool(getattr(args, "all_groups_sdp", False))

    def progress(message: str) -> None:  # stderr: stdout stays the result (--json)
        print(f"sacpid validate: {message}", file=sys.stderr, flush=True)

    result = contact_certificate(
        gain_set,
        robot,
        payloads=payloads,
        lmi_groups=groups,
        all_groups_sdp=sdp,
        solver=solver,
        progress=progress,
    )
    plot = Path(args.plot) if args.plot else Path(args.out).with_suffix(".png")
    argv = sys.argv[1:] if sys.argv[1:] and sys.argv[1] == "validate" else None
    command = "sacpid " + shlex.join(argv) if argv else _command_of(args)
    prov = {
        "command": command,
        "robot": robot.name,
        "gain_set": {
            "path": str(args.gainset),
            "sha256": hashlib.sha256(Path(args.gainset).read_bytes()).hexdigest(),
            "plant_hash": gain_set.plant_hash,
            "switching_certified": gain_set.switching_certified,
            "scheduled": gain_set.scheduled,
        },
        "config": {
            "payloads": list(payloads),
            "solver": solver,
            "lmi_groups": groups,
            "decay_fraction": DECAY_FRACTION,
            "all_groups_sdp": sdp,
            "stance_model": "contact_mimo",
        },
        "seed": 0,
        "deterministic": True,
        "toolkit_version": __version__,
        "versions": dependency_versions(),
        "code_commit": commit,
        "date": started.isoformat(timespec="seconds"),
        "seconds": round((_dt.datetime.now(_dt.UTC) - started).total_seconds(), 1),
        "plots": [str(plot)],
    }
    doc = {"provenance": prov, **result.as_dict()}
    path = atomic_write_text(args.out, json.dumps(plain_json(doc), indent=1) + "\n")
    contact_plot(result, plot, prov)
    one_group = [v for v in result.lmi if len(v.varying) == 1]
    ok = result.fixed_certified and all(v.certified for v in one_group)
    if args.json:
        print(
            json.dumps(
                plain_json(
                    {
                        "out": str(path),
                        "plot": str(plot),
                        "certified": ok,
                        "fixed": list(result.fixed),
                        "lmi": [v.as_dict() for v in result.lmi],
                    }
                )
            )
        )
        return 0 if ok else 1
    for row in result.fixed:
        print(
            f"payload {row['payload']:.2f}: worst vertex radius {row['worst_radius']:.8f} "
            f"(centre {row['centre_radius']:.8f}) {'< 1' if row['all_below_1'] else '>= 1'}"
        )
    for v in result.lmi:
        bound = "-" if v.bound is None else f"{v.bound:.8f}"
        print(
            f"payload {v.payload:.2f} {'+'.join(v.varying):11} {v.vertices:4d} vertices: "
            f"bound {bound} {'CERTIFIED' if v.certified else 'not certified'} "
            f"({v.method}, {v.seconds:.1f} s)"
        )
    print(f"wrote {path} and {plot}; {'certified' if ok else 'NOT certified'} on the contact model")
    return 0 if ok else 1


def _command_of(args: argparse.Namespace) -> str:
    """The command line of ``args`` (a call of the handler not from the shell)."""
    words = ["sacpid", "validate", "--contact-certificate", "--gainset", str(args.gainset)]
    for g in args.group or ():
        words += ["--group", g]
    if args.stance_payloads:
        words += ["--payload", *map(str, args.stance_payloads)]
    if args.solver:
        words += ["--solver", args.solver]
    if getattr(args, "all_groups_sdp", False):
        words += ["--all-groups-sdp"]
    return shlex.join([*words, "--out", str(args.out)])
