"""``sacpid export``: a trained policy and its certified gain set as a deploy bundle.

Writes ``actor.onnx``, ``gainset.json`` and ``manifest.json`` into a new folder
(:func:`toolkit.deploy.export.export_bundle`), which :class:`toolkit.deploy.SafeGainScheduler`
loads with numpy and onnxruntime only. ``--policy`` is a model zip or a shipped policy bundle.
Refuses, in one line with exit status 2 and nothing written, a gain set other than the one the
policy trained in, a missing policy or metadata, and an output folder that exists and is not
empty.

``sacpid export --ship --policy runs/NAME/policy.zip --out data/policies/NAME`` writes the
policy bundle that the repository ships instead of the zip
(:func:`toolkit.deploy.ship.ship_policy`: ``actor.onnx``, ``NAME.json``, ``NAME.csv``,
``manifest.json``, the ONNX actions checked against the zip's within 1e-5); ``sacpid
evaluate --policy`` reads it as it reads a zip.
"""

from __future__ import annotations

import argparse
import shlex
import sys

from toolkit.commands._common import print_json

__all__ = ["cmd_export", "register"]


def register(subparsers) -> argparse.ArgumentParser:
    """Add the ``export`` subcommand to an ``argparse`` subparsers object.

    Examples
    --------
    >>> p = argparse.ArgumentParser(); sub = p.add_subparsers(); _ = register(sub)
    >>> p.parse_args(["export", "--policy", "p.zip", "--gainset", "g.json", "--out", "b"]).out
    'b'
    """
    p = subparsers.add_parser(
        "export",
        help="export a trained policy and its certified gain set as an ONNX deploy bundle",
        description="Write DIR/actor.onnx (the deterministic actor), DIR/gainset.json (the "
        "certified set the policy trained in, copied) and DIR/manifest.json (observation "
        "layout and scaling, action mapping, rates, phase schedule, fallback, hashes), for "
        "toolkit.deploy.SafeGainScheduler.",
    )
    p.add_argument(
        "--policy", required=True,
        help="policy zip (with its .json metadata) or shipped policy bundle folder",
    )  # fmt: skip
    p.add_argument("--gainset", help="the certified gain-set file it trained in")
    p.add_argument("--out", required=True, help="bundle folder to create (new or empty)")
    p.add_argument(
        "--ship", action="store_true",
        help="write the small policy bundle to ship in data/policies (actor.onnx, NAME.json, "
        "NAME.csv, manifest.json; parity with the zip checked) instead of a deploy bundle",
    )  # fmt: skip
    p.add_argument("--json", action="store_true", help="print the manifest as JSON")
    p.set_defaults(handler=cmd_export)
    return p


def cmd_export(args: argparse.Namespace) -> int:
    """Run ``sacpid export``; returns the exit status."""
    from toolkit.errors import ToolkitInputError

    command = shlex.join(["sacpid", *sys.argv[1:]]) if sys.argv[1:2] == ["export"] else ""
    if args.ship:
        if args.gainset is not None:
            raise ToolkitInputError("--ship writes no gain set: drop --gainset")
        return _ship(args, command)
    if args.gainset is None:
        raise ToolkitInputError("--gainset is required (or --ship for a policy bundle)")
    from toolkit.deploy.export import export_bundle

    manifest = export_bundle(args.policy, args.gainset, args.out, command=command)
    if args.json:
        print_json(manifest)
    else:
        obs, act, rates = manifest["observation"], manifest["action"], manifest["rates"]
        print(
            f"wrote {args.out}: actor.onnx ({obs['size']} observations -> {act['size']} "
            f"actions, {rates['decision_hz']:g} Hz decisions over a "
            f"{rates['joint_hz']:g} Hz PID), gainset.json, manifest.json"
        )
    return 0


def _ship(args: argparse.Namespace, command: str) -> int:
    from toolkit.deploy.ship import ship_policy

    manifest = ship_policy(args.policy, args.out, command=command)
    if args.json:
        print_json(manifest)
    else:
        par, act = manifest["parity"], manifest["actor"]
        print(
            f"wrote {args.out}: actor.onnx ({act['bytes'] / 1e3:.0f} kB, the zip "
            f"{manifest['policy']['bytes'] / 1e6:.2f} MB), {manifest['metadata']}, "
            f"{manifest['curve']}, manifest.json; ONNX vs zip on {par['observations']} recorded "
            f"observations: max |error| {par['max_abs_error']:.2g}"
        )
    return 0
