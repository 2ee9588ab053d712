"""``sacpid falsify``: the worst gain schedules of a switching-certified set, walked in PyBullet.

``sacpid falsify --gainset G --seconds S --terrain flat|rough:L --seed N [--max-delta F]
[--pairs all|S:W,...] [--no-bang-bang] --json FILE --plot FILE.png`` runs, through the
gain-tuning env (:mod:`toolkit.envs.falsify_runs`): the set's nominal gains; the fixed vertex
schedules (every group at vertex ``S`` of its stance box in stance and ``W`` of its swing box
in swing; all 64 pairs by default); and the bang-bang schedules at the per-decision bound
(``sweep`` corner to opposite corner and back, ``flip`` reversed at every decision, from one
end of each of the four box diagonals). It prints one row per run and a verdict line (all walk
forward without falling, or which do not) and writes the runs, a summary and the provenance
(command, gain-set path and SHA-256, seed, terrain, version, commit, date) to ``--json`` and a
plot of the distance and power of every run, falls marked, to ``--plot``.

Examples
--------
>>> p = argparse.ArgumentParser(); sub = p.add_subparsers(); _ = register(sub)
>>> a = p.parse_args(["falsify"])
>>> a.gainset, a.seconds, a.terrain, a.max_delta, a.pairs
('data/gainsets/solo12_scheduled_switching.json', 10.0, 'flat', 0.2, 'all')
"""

from __future__ import annotations

import argparse
import datetime as _dt
import hashlib
import json
import math
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from toolkit._provenance import code_commit, code_stamp
from toolkit.commands._common import outputs
from toolkit.errors import ToolkitInputError

__all__ = ["DEFAULT_GAIN_SET", "DEFAULT_MAX_DELTA", "cmd_falsify", "plot_runs", "register"]

#: The switching-certified scheduled set the command walks by default.
DEFAULT_GAIN_SET = "data/gainsets/solo12_scheduled_switching.json"

#: :data:`toolkit.envs.falsify_runs.DEFAULT_MAX_DELTA`, written out because that module loads
#: gymnasium, PyBullet and cvxpy, which building the parser must not (tests/test_cli_imports.py
#: checks that the two agree).
DEFAULT_MAX_DELTA = 0.2


def register(subparsers) -> argparse.ArgumentParser:
    """Add the ``falsify`` subcommand to an ``argparse`` subparsers object."""
    p = subparsers.add_parser(
        "falsify",
        help="walk the worst gain schedules of a switching-certified set in PyBullet",
        description="Falsification in PyBullet beside the switching certificate: the fixed "
        "vertex schedules of the stance and swing boxes and bang-bang schedules at the "
        "per-decision bound, through the gain-tuning env (fallback off), against the set's "
        "nominal gains; per run fell (when), distance, speed, power, tracking RMSE, blow-ups.",
    )
    p.add_argument("--gainset", default=DEFAULT_GAIN_SET,
                   help=f"switching-certified gain set (default {DEFAULT_GAIN_SET})")  # fmt: skip
    p.add_argument("--env-config", metavar="TOML",
                   help="EnvConfig TOML of the robot's env (e.g. configs/env_go1.toml for a Go1 "
                   "set: its trot, fall and monitor heights); default the Solo12 env")  # fmt: skip
    p.add_argument("--seconds", type=float, default=10.0, help="gait time per run, s (10)")
    p.add_argument("--terrain", default="flat", help="flat | rough:LEVEL (default flat)")
    p.add_argument("--seed", type=int, default=0, help="env reset seed, draws the terrain (0)")
    p.add_argument("--max-delta", type=float, default=DEFAULT_MAX_DELTA,
                   help="the env's per-decision bound, fraction of the box width "
                   f"(default {DEFAULT_MAX_DELTA:g}, the shipped scheduled configs')")  # fmt: skip
    p.add_argument("--pairs", default="all",
                   help="fixed vertex schedules: all (64), none, or STANCE:SWING vertex "
                   "pairs, e.g. 0:7,7:0 (vertex 4 bKp + 2 bKi + bKd)")  # fmt: skip
    p.add_argument("--no-bang-bang", action="store_true", help="skip the bang-bang schedules")
    p.add_argument("--json", dest="json_out", metavar="FILE", help="write the results JSON here")
    p.add_argument("--plot", metavar="FILE", help="write the distance/power plot (.png) here")
    p.add_argument("--quiet", action="store_true", help="no table on stdout (the verdict only)")
    outputs(p, json_out="file", plot="file")
    p.set_defaults(handler=cmd_falsify)
    return p


def cmd_falsify(args: argparse.Namespace) -> int:
    """Handler of ``sacpid falsify``; returns the exit status (2 on bad input, before work)."""
    code_commit()  # read now: the code that runs, not the checkout when it ends
    from toolkit._io import atomic_write_text, plain_json
    from toolkit.envs.falsify_runs import falsify_schedules, parse_pairs, run_schedule, summarise
    from toolkit.sim.terrain import parse_terrain

    terrain = parse_terrain(args.terrain)
    if not (math.isfinite(args.max_delta) and 0 < args.max_delta <= 1):
        raise ToolkitInputError(f"--max-delta must lie in (0, 1], got {args.max_delta:g}")
    pairs = parse_pairs(args.pairs)
    if args.plot and Path(args.plot).suffix.lower() != ".png":
        raise ToolkitInputError(f"--plot must name a .png file, got {args.plot!r}")
    schedules = falsify_schedules(pairs, bang_bang=not args.no_bang_bang)
    if len(schedules) == 1:
        raise ToolkitInputError("nothing to falsify: --pairs none with --no-bang-bang")
    base = _env_config(args.env_config)
    path, digest = _switching_certified(args.gainset, base.robot)
    started, t0 = _dt.datetime.now(_dt.UTC), time.perf_counter()
    rows = []
    for s in schedules:
        row = run_schedule(s, gain_set=str(path), seconds=args.seconds,
                           terrain_level=terrain.level, seed=args.seed,
                           max_delta=args.max_delta, env_config=base)  # fmt: skip
        rows.append(row)
        if not args.quiet:
            _print_row(row, header=len(rows) == 1)
    summary = summarise(rows)
    argv = sys.argv[1:] if sys.argv[1:2] == ["falsify"] else _argv(args)
    provenance = {
        "command": shlex.join(["sacpid", *argv]),
        "gain_set": {"path": str(args.gainset), "sha256": digest},
        **({"env_config": str(args.env_config)} if args.env_config else {}),
        "terrain": args.terrain,
        "seed": args.seed,
        "seconds": args.seconds,
        "max_delta_fraction": args.max_delta,
        "schedules": _schedule_notes(pairs, not args.no_bang_bang),
        "measures": "env episode metrics over the whole gait from its start (no start-up "
        "skip); fallback off; speed = distance / gait time",
        **code_stamp(started=started),
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    doc = {"provenance": provenance, "summary": summary, "runs": rows}
    if args.plot:
        plot_runs(rows, summary, provenance, args.plot)
        provenance["plot"] = str(args.plot)
    if args.json_out:
        atomic_write_text(args.json_out, json.dumps(plain_json(doc), indent=1) + "\n")
    print(summary["verdict"])
    return 0


def _env_config(path: str | None) -> Any:
    """The env config the runs start from: the TOML file's, else the default (Solo12) env."""
    from toolkit.envs import EnvConfig
    from toolkit.envs.config import load_env_config

    return load_env_config(path) if path else EnvConfig()


def _switching_certified(gainset: str, robot: str) -> tuple[Path, str]:
    """The gain-set file, loaded and re-checked, with its SHA-256; refused (one line) unless it
    is certified, carries a switching certificate and is for the env's ``robot``."""
    from toolkit.certify.gainset import load_gain_set

    path = Path(gainset)
    # First what the file claims, parsed with its switching proof re-checked but without the
    # seconds of plant and box checks, so that a set of the wrong kind is refused at once
    # (and with this command's reason, not advice to pass --uncertified, which it lacks).
    claimed = load_gain_set(path, check_plants=False, verify=False, uncertified=True)
    if not claimed.certified:
        raise ToolkitInputError(
            f'{path} is marked "certified": false; sacpid falsify walks a switching-certified '
            "set only"
        )
    if not claimed.switching_certified:
        raise ToolkitInputError(
            f"{path} carries no switching certificate; sacpid falsify walks a "
            "switching-certified set (sacpid certify writes one)"
        )
    if claimed.robot != robot:
        raise ToolkitInputError(
            f"{path} is a gain set of robot {claimed.robot!r} but the env's robot is "
            f"{robot!r}: pass --env-config with {claimed.robot}'s env (e.g. "
            f"configs/env_{claimed.robot}.toml)"
        )
    load_gain_set(path)  # every check, as the env loads it (then cached for the env)
    return path, hashlib.sha256(path.read_bytes()).hexdigest()


def _schedule_notes(pairs: list[tuple[int, int]] | None, bang_bang: bool) -> dict[str, Any]:
    return {
        "vertex_order": "index 4 bKp + 2 bKi + bKd of the box (toolkit.certify.sdp."
        "box_vertices): 0 all lower, 7 all upper",
        "vertex_pairs": [list(p) for p in pairs]
        if pairs is not None
        else "all 64 (stance vertex, swing vertex) pairs, every group at the same index",
        "bang_bang": "sweep: actions +-1 towards the opposite corner, reversed at each corner; "
        "flip: reversed at every decision; from corners 0, 1, 2, 3 (to 7, 6, 5, 4) of every "
        "stance and swing box"
        if bang_bang
        else "not run",
        "env": "toolkit.envs.gain_tuning, grouping stance_swing, action_mode delta, "
        "fallback off, 50 Hz decisions",
    }


def _argv(args: argparse.Namespace) -> list[str]:
    out = ["falsify", "--gainset", str(args.gainset), "--seconds", f"{args.seconds:g}",
           "--terrain", args.terrain, "--seed", str(args.seed),
           "--max-delta", f"{args.max_delta:g}", "--pairs", args.pairs]  # fmt: skip
    if args.no_bang_bang:
        out.append("--no-bang-bang")
    for flag, value in (("--json", args.json_out), ("--plot", args.plot)):
        if value:
            out += [flag, str(value)]
    return out


def _print_row(row: dict[str, Any], header: bool) -> None:
    if header:
        print(f"{'schedule':16} {'fell':>6} {'dist m':>7} {'v/v_cmd':>7} {'mech W':>7} "
              f"{'RMSE rad':>8} {'blowup':>6}")  # fmt: skip
    fell = f"{row['fell_at_s']:.2f}s" if row["fell"] else "no"
    print(
        f"{row['name']:16} {fell:>6} {row['distance_m']:7.3f} {row['speed_ratio']:7.2f} "
        f"{row['avg_mech_power_w']:7.2f} {row['tracking_rmse_rad']:8.4f} "
        f"{'YES' if row['blowup'] else 'no':>6}",
        flush=True,
    )


def plot_runs(
    rows: list[dict[str, Any]], summary: dict[str, Any], provenance: dict[str, Any], path: str
) -> Path:
    """Distance and mechanical power of every run (falls marked), written atomically as PNG
    with the provenance in its text chunks and in a footer.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> rows = [{"name": "nominal", "kind": "nominal", "fell": False, "distance_m": 1.4,
    ...          "avg_mech_power_w": 4.5, "commanded_speed_m_s": 0.25, "duration_s": 10.0}]
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "f.png"
    >>> plot_runs(rows, {"verdict": "v"}, {"command": "sacpid falsify"}, str(out)).is_file()
    True
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from toolkit._io import atomic_write_figure

    colours = {"nominal": "tab:green", "vertex": "tab:blue", "sweep": "tab:orange",
               "flip": "tab:purple"}  # fmt: skip
    x = list(range(len(rows)))
    fig, axes = plt.subplots(2, 1, figsize=(14, 6.5), sharex=True)
    for ax, key, label in ((axes[0], "distance_m", "forward distance m"),
                           (axes[1], "avg_mech_power_w", "mean mechanical power W")):  # fmt: skip
        values = [float(r[key]) for r in rows]
        ax.bar(x, values, color=[colours.get(r["kind"], "grey") for r in rows], width=0.8)
        fell = [i for i, r in enumerate(rows) if r["fell"]]
        if fell:
            ax.scatter(fell, [values[i] for i in fell], marker="x", color="red", s=60,
                       zorder=3, label="fell")  # fmt: skip
        nominal = next((r for r in rows if r["kind"] == "nominal"), None)
        if nominal is not None:
            ax.axhline(float(nominal[key]), color="tab:green", ls="--", lw=1, label="nominal")
        ax.set_ylabel(label)
    commanded = float(rows[0]["commanded_speed_m_s"]) * float(rows[0]["duration_s"])
    axes[0].axhline(commanded, color="k", ls=":", lw=1, label="commanded speed x time")
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in colours.values()]
    axes[0].legend(handles + axes[0].get_legend_handles_labels()[0],
                   [*colours, *axes[0].get_legend_handles_labels()[1]], fontsize=7,
                   ncol=8, loc="upper left")  # fmt: skip
    # Head room above the commanded distance, so that the legend covers no bar.
    top = max([commanded, *(float(r["distance_m"]) for r in rows)])
    axes[0].set_ylim(top=1.3 * top if top > 0 else 1.0)
    axes[1].set_xticks(x)
    axes[1].set_xticklabels([r["name"] for r in rows], rotation=90, fontsize=6)
    axes[0].set_title(summary["verdict"][:160], fontsize=9)
    footer = " | ".join(
        str(provenance.get(k)) for k in ("command", "version", "commit", "date") if k in provenance
    )
    digest = (provenance.get("gain_set") or {}).get("sha256")
    if digest:
        footer += f" | gain set sha256 {digest[:16]}"
    fig.text(0.01, 0.005, footer, fontsize=6, color="0.35")
    fig.tight_layout(rect=(0, 0.02, 1, 1))
    return atomic_write_figure(path, fig, provenance)
