"""The ``sacpid`` command line: one thin function per stage.

Every subcommand takes ``--json`` and then prints one JSON document on stdout. Infinite margins
(no crossover) are written as ``null`` in JSON, since JSON has no infinity. Bad input prints a
one-line ``sacpid: error: ...`` message on stderr and exits with status 2.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import sys
from collections.abc import Sequence

import numpy as np

from toolkit import __version__
from toolkit.errors import ToolkitInputError

__all__ = ["build_parser", "main"]

#: Gains used on the real Solo12 (quadruped-reactive-walking): Kp 3, Ki 0, Kd 0.3.
HAND_TUNED_GAINS = (3.0, 0.0, 0.3)

#: Subcommand modules in ``toolkit.commands``, in the order ``sacpid --help`` lists them.
COMMAND_MODULES: tuple[str, ...] = (
    "certify",
    "report",
    "train",
    "tune",
    "evaluate",
    "curves",
    "simulate",
    "validate",
)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (2 on bad input).

    Examples
    --------
    >>> main(["margins", "--num", "1", "--den", "1", "1", "0", "--kp", "1", "--json"])
    ... # doctest: +ELLIPSIS
    {...}
    0
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "handler", None):
        parser.print_help()
        return 2
    try:
        return int(args.handler(args) or 0)
    except ToolkitInputError as exc:
        print(f"sacpid: error: {exc}", file=sys.stderr)
        return 2


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``sacpid`` (also used to generate the CLI reference)."""
    parser = argparse.ArgumentParser(
        prog="sacpid",
        description="Classical control analysis of legged-robot joint PID gains.",
    )
    parser.add_argument("--version", action="version", version=f"sacpid {__version__}")
    sub = parser.add_subparsers(title="commands", metavar="COMMAND")

    p = sub.add_parser("linearize", help="linearised joint plants per group and operating point")
    _robot_args(p)
    p.set_defaults(handler=cmd_linearize)

    p = sub.add_parser(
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
    _gain_args(p)
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(handler=cmd_margins)

    # Each stage's command lives in its own module under toolkit/commands with `register(sub)`.
    import importlib

    for name in COMMAND_MODULES:
        importlib.import_module(f"toolkit.commands.{name}").register(sub)

    p = sub.add_parser("demo", help="the main job: Solo12 analysis end to end")
    p.add_argument("--robot", default="solo12")
    p.add_argument("--sim-seconds", type=float, default=4.0, help="trot length per run (4 s)")
    p.add_argument("--no-sim", action="store_true", help="skip the PyBullet runs")
    p.set_defaults(handler=cmd_demo)
    return parser


def _robot_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", default="solo12", help="robot name (default solo12)")
    p.add_argument("--group", help="only this joint group")
    p.add_argument("--json", action="store_true", help="print one JSON document")


def _gain_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--kp", type=float, default=None, help="proportional gain (default 3)")
    p.add_argument("--ki", type=float, default=0.0, help="integral gain (default 0)")
    p.add_argument("--kd", type=float, default=None, help="derivative gain (default 0.3)")
    p.add_argument(
        "--derivative-cutoff-hz",
        type=float,
        default=None,
        help="derivative filter cutoff in Hz (robots: 200; needed with --kd for --num/--den)",
    )
    p.add_argument("--delay", type=int, default=1, help="computation delay in samples (default 1)")


def cmd_linearize(args: argparse.Namespace) -> int:
    """``sacpid linearize``: plant parameters per group and operating point."""
    robot, families = _families(args.robot)
    groups = [args.group] if args.group else list(families)
    rows = [p.to_record() for g in groups for p in families[g]]
    if args.json:
        _print_json({"robot": robot.name, "plant_hash": families.hash(), "rows": rows})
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


def cmd_margins(args: argparse.Namespace) -> int:
    """``sacpid margins``: per-group margins over the plant family, worst case first."""
    kp = 3.0 if args.kp is None else args.kp
    kd = (0.3 if args.num is None else 0.0) if args.kd is None else args.kd
    gains = np.array([kp, args.ki, kd])
    _check_gains(gains)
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
        _print_json({"gains": {"kp": kp, "ki": args.ki, "kd": kd}, "rows": rows})
        return 0
    print(f"Margins of Kp {kp:g}, Ki {args.ki:g}, Kd {kd:g} for {title} (worst case first)")
    _print_margin_table(rows)
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """``sacpid demo``: linearise the robot and tabulate margins of the hand-tuned gains."""
    from toolkit.loops import family_margins

    robot, families = _families(args.robot)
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
        rows.append({**record, **_margin_record(m.worst(axis=-1), 0)})
        unstable = sorted({fam.plants[i].operating_point for i in np.flatnonzero(~m.stable[0])})
        if unstable:
            notes.append(
                f"{group}: unstable at {len(unstable)} operating points, e.g. "
                + ", ".join(unstable[:4])
            )
    _print_margin_table(rows)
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
    if not args.no_sim:
        _demo_simulation(robot, gain_set, args.sim_seconds)
    return 0


def _demo_gain_set(robot_name: str):
    """The committed gain set of the robot, or ``None`` (with a hint) when there is none."""
    from pathlib import Path

    from toolkit.gainset import load_gain_set

    for root in (Path.cwd(), Path(__file__).resolve().parents[1]):
        path = root / "data" / "gainsets" / f"{robot_name}.json"
        if path.exists():
            return load_gain_set(path)
    print(f"\nNo certified gain set for {robot_name}: run sacpid certify --robot {robot_name} "
          f"--out data/gainsets/{robot_name}.json")  # fmt: skip
    return None


def _demo_certified(gain_set, families) -> None:
    from toolkit.commands.certify import _table, summary_rows
    from toolkit.loops import family_margins

    spec = gain_set.spec
    print(
        f"\nCertified gain set (data/gainsets/{gain_set.robot}.json): every gain in each box "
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
        rows.append({**record, **_margin_record(m.worst(axis=-1), 0)})
    print("\nWorst-case margins of the certified nominal (margin-optimal, max Ki) gains:")
    _print_margin_table(rows)


def _demo_simulation(robot, gain_set, seconds: float) -> None:
    from toolkit.commands.simulate import joint_gains
    from toolkit.sim import simulate

    print(f"\nPyBullet trot, {seconds:g} s on flat ground (seed 0), the PID carries the load:")
    head = (
        f"{'gains':<8} {'P mech W':>9} {'P elec W':>9} {'CoT':>6} {'RMSE rad':>9} "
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


@functools.lru_cache(maxsize=4)
def _families(robot_name: str):
    """Linearised plant families of a robot, cached for repeated calls in one process."""
    from toolkit.plants import linearize
    from toolkit.robots import load_robot

    robot = load_robot(robot_name)
    return robot, linearize(robot)


def _check_gains(gains: np.ndarray) -> None:
    for name, value in zip(("kp", "ki", "kd"), gains, strict=True):
        if not math.isfinite(value):
            raise ToolkitInputError(f"--{name} must be finite, got {value}")
        if value < 0:
            raise ToolkitInputError(f"--{name} must be >= 0, got {value:g}")


def _robot_margin_rows(args: argparse.Namespace, gains: np.ndarray) -> list[dict]:
    from toolkit.loops import family_margins
    from toolkit.pid import PIDConfig

    robot, families = _families(args.robot or "solo12")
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
                **_margin_record(m, (0, i)),
            }
            for i, p in enumerate(fam)
        ]
        group_rows.sort(key=lambda r: (r["stable"], -r["ms"]))
        rows.append(
            {
                "group": group,
                "joint": f"{len(fam)} plants",
                "operating_point": "worst",
                **_margin_record(worst, 0),
            }
        )
        rows.extend(group_rows)
    return rows


def _tf_margin_rows(args: argparse.Namespace, gains: np.ndarray) -> list[dict]:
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
    ln, ld = np.polymul(cn, num), np.polymul(cd, den)
    width = max(ln.size, ld.size)
    ln = np.concatenate([np.zeros(width - ln.size), ln])
    ld = np.concatenate([np.zeros(width - ld.size), ld])
    m = margins(TransferFunctionLoops(ln[None, :], ld[None, :], dt=dt))
    return [{"group": "loop", "joint": "-", "operating_point": "-", **_margin_record(m, 0)}]


def _margin_record(m, index) -> dict:
    def val(name: str) -> float:
        return float(np.asarray(getattr(m, name))[index])

    return {
        "gain_margin_db": val("gain_margin_db"),
        "phase_margin_deg": val("phase_margin_deg"),
        "delay_margin_s": val("delay_margin_s"),
        "ms": val("ms"),
        "mt": val("mt"),
        "gain_crossover_rad_s": val("gain_crossover_rad_s"),
        "phase_crossover_rad_s": val("phase_crossover_rad_s"),
        "stable": bool(np.asarray(m.stable)[index]),
    }


def _print_margin_table(rows: list[dict]) -> None:
    print(
        f"{'group':6} {'joint':14} {'operating point':16} {'GM dB':>7} {'PM deg':>7} "
        f"{'DM ms':>7} {'Ms':>6} {'Mt':>6} {'wc rad/s':>9} {'stable':>6}"
    )
    for r in rows:
        print(
            f"{r['group']:6} {r['joint']:14} {r['operating_point']:16} "
            f"{_fmt(r['gain_margin_db'], 7, 2)} {_fmt(r['phase_margin_deg'], 7, 1)} "
            f"{_fmt(r['delay_margin_s'] * 1e3, 7, 2)} {_fmt(r['ms'], 6, 2)} {_fmt(r['mt'], 6, 2)} "
            f"{_fmt(r['gain_crossover_rad_s'], 9, 1)} {'yes' if r['stable'] else 'NO':>6}"
        )


def _fmt(x: float, width: int, digits: int) -> str:
    if math.isnan(x):
        return f"{'-':>{width}}"
    if math.isinf(x):
        return f"{'inf' if x > 0 else '-inf':>{width}}"
    return f"{x:{width}.{digits}f}"


def _print_json(doc: object) -> None:
    print(json.dumps(_finite(doc), indent=2, allow_nan=False))


def _finite(obj: object) -> object:
    """Replace inf/nan by None recursively (JSON has neither)."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj
