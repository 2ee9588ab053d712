"""``sacpid demo``: the Solo12 analysis end to end (margins, certified set, a short trot)."""

from __future__ import annotations

import argparse

import numpy as np

from toolkit._provenance import __version__
from toolkit.commands._common import margin_record, print_margin_table, robot_families

__all__ = ["cmd_demo", "register"]


def register(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add ``sacpid demo`` to the subcommand parsers; returns its parser."""
    p = subparsers.add_parser("demo", help="the main job: Solo12 analysis end to end")
    p.add_argument("--robot", default="solo12")
    p.add_argument("--sim-seconds", type=float, default=4.0, help="trot length per run (4 s)")
    p.add_argument("--no-sim", action="store_true", help="skip the PyBullet runs")
    p.set_defaults(handler=cmd_demo)
    return p


def cmd_demo(args: argparse.Namespace) -> int:
    """``sacpid demo``: linearise the robot and tabulate margins of the hand-tuned gains."""
    from toolkit.loops import family_margins
    from toolkit.pid import HAND_TUNED_GAINS

    robot, families = robot_families(args.robot)
    n_plants = sum(len(f) for f in families.values())
    print(
        f"sac-pid-toolkit {__version__}: {robot.name}, {len(families)} joint groups, "
        f"{n_plants} linearised plants (swing, stance, trot samples, payloads)"
    )
    print(f"PID at {1 / robot.control_period:g} Hz with one sample of computation delay")
    gains = np.array(HAND_TUNED_GAINS)
    print(f"\nWorst-case margins of the hand-tuned gains Kp {gains[0]:g} Kd {gains[2]:g}:")
    rows, notes = [], []
    for group, fam in families.items():
        m = family_margins(gains[None, :], fam)
        record = {"group": group, "joint": f"{len(fam)} plants", "operating_point": "worst"}
        rows.append({**record, **margin_record(m.worst(axis=-1), 0)})
        unstable = sorted({fam.plants[i].operating_point for i in np.flatnonzero(~m.stable[0])})
        if unstable:
            notes.append(
                f"{group}: unstable at {len(unstable)} operating points, e.g. "
                + ", ".join(unstable[:4])
            )
    print_margin_table(rows)
    if notes:
        print("\nStance plants carry the body weight as a destabilising (negative) stiffness;")
        print("Kp must exceed it:")
        for line in notes:
            print("  " + line)
    print("\nA negative GM dB is a gain-reduction margin (open-loop unstable stance plants).")
    print("Per-plant detail: sacpid margins --robot solo12 --kp 3 --kd 0.3")
    gain_set = _demo_gain_set(args.robot)
    if gain_set is None:
        return 0
    _demo_certified(gain_set, families)
    _demo_switching(args.robot)
    # The trot applies gains: from the switching-certified set (the same nominal gains), not
    # from the legacy margin-only one shown above, which applies only when acknowledged.
    sim_path = _shipped_gain_set(f"{args.robot}_switching")
    if not args.no_sim and sim_path is not None:
        from toolkit.certify.gainset import load_gain_set

        _demo_simulation(robot, load_gain_set(sim_path), args.sim_seconds, sim_path.name)
    return 0


def _demo_gain_set(robot_name: str):
    """The committed gain set of the robot, or ``None`` (with a hint) when there is none."""

    from toolkit.certify.gainset import load_gain_set

    path = _shipped_gain_set(robot_name)
    if path is not None:
        return load_gain_set(path)
    print(f"\nNo certified gain set for {robot_name}: run sacpid certify --robot {robot_name} "
          f"--out data/gainsets/{robot_name}.json")  # fmt: skip
    return None


def _demo_switching(robot_name: str) -> None:
    """The switching-certified sets of the robot with their certificates (re-verified)."""

    from toolkit.certify.gainset import load_gain_set
    from toolkit.commands.certify import (
        switching_rows,
        switching_table,
        touchdown_rows,
        touchdown_text,
    )

    for name in (f"{robot_name}_switching", f"{robot_name}_scheduled_switching"):
        path = _shipped_gain_set(name)
        if path is None:
            print(f"\nNo switching-certified set data/gainsets/{name}.json: run sacpid certify"
                  f"{' --scheduled' if 'scheduled' in name else ''} --robot {robot_name} "
                  f"--out data/gainsets/{name}.json")  # fmt: skip
            continue
        gs = load_gain_set(path)  # re-checks the margins on samples and every proof inequality
        print(
            f"\nSwitching-certified set data/gainsets/{name}.json (proof re-verified on load): "
            "the gains may change anywhere in the boxes at every sample and switch with the "
            "gait; every trajectory of the linearised loops decays at least at the rate shown:"
        )
        print(switching_table(switching_rows(gs)))
        print(touchdown_text(touchdown_rows(gs)))


def _demo_certified(gain_set, families) -> None:
    from toolkit.commands.certify import _table, summary_rows
    from toolkit.loops import family_margins

    spec = gain_set.spec
    print(
        f"\nMargin-certified gain set (data/gainsets/{gain_set.robot}.json, for fixed gains: "
        "gains that change in it are covered by the switching-certified sets below): every "
        "fixed gain in each box "
        f"meets GM >= {spec.min_gain_margin_db:g} dB, PM >= {spec.min_phase_margin_deg:g} deg, "
        f"Ms <= {spec.max_ms:g}, delay margin >= {spec.min_delay_margin_s * 1e3:g} ms, "
        f"bandwidth >= {spec.min_bandwidth_rad_s:g} rad/s and the step-torque limit on "
        f"every plant:"
    )
    print(_table(summary_rows(gain_set)))
    rows = []
    for group in gain_set.groups:
        m = family_margins(gain_set.nominal[group][None, :], families[group])
        record = {
            "group": group,
            "joint": f"{len(families[group])} plants",
            "operating_point": "worst",
        }
        rows.append({**record, **margin_record(m.worst(axis=-1), 0)})
    print("\nWorst-case margins of the certified nominal (margin-optimal, max Ki) gains:")
    print_margin_table(rows)


def _demo_simulation(robot, gain_set, seconds: float, name: str = "") -> None:
    from toolkit.commands.simulate import joint_gains
    from toolkit.sim import simulate

    where = f" (nominal gains of data/gainsets/{name})" if name else ""
    print(f"\nPyBullet trot, {seconds:g} s on flat ground (seed 0){where}, the PID carries the "
          "load:")  # fmt: skip
    head = (
        f"{'gains':<8} {'P mech W':>9} {'P batt W':>9} {'CoT_el':>6} {'RMSE rad':>9} "
        f"{'dist m':>7} {'fell':>5}"
    )
    print(head + "\n" + "-" * len(head))
    floor = None
    for name, per_group in (("hand", gain_set.hand_tuned), ("nominal", gain_set.nominal)):
        r = simulate(robot, joint_gains(robot, dict(per_group)), "flat", seconds, seed=0)
        floor = r.id_floor_power_w
        print(
            f"{name:<8} {r.avg_mech_power_w:9.2f} {r.avg_elec_power_w:9.2f} {r.cot:6.2f} "
            f"{r.tracking_rmse_rad:9.4f} {r.distance_m:7.2f} {r.fell!s:>5}"
        )
    print(f"inverse-dynamics floor of the reference gait: {floor:.2f} W (mechanical)")
    print("Longer runs: sacpid simulate --robot solo12 --gains nominal --seconds 10 --json")


def _shipped_gain_set(name: str):
    """``data/gainsets/NAME.json`` under the working directory, else the checkout's; or None."""
    from pathlib import Path

    for root in (Path.cwd(), Path(__file__).resolve().parents[2]):
        path = root / "data" / "gainsets" / f"{name}.json"
        if path.exists():
            return path
    return None
