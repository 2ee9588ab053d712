"""``sacpid simulate``: one fixed-gain trot in PyBullet, its power, tracking and stability.

Gains: ``hand`` (Kp 3, Ki 0, Kd 0.3 on every joint), ``nominal`` (the certified nominal gains
of each group, from ``data/gainsets/ROBOT_switching.json`` or ``--gainset``; a legacy set needs
``--legacy-gain-set``) or ``KP,KI,KD`` for every joint. Per-group gains are spread to the
joints with :meth:`toolkit.robots.Robot.group_of`.
The run is :func:`toolkit.sim.simulate` (``--seconds`` measured after 0.3 s of standing and
1 s of unmeasured gait). ``--gif`` renders PyBullet's TinyRenderer (headless) at about 20 fps
over the whole gait and writes the animation atomically.

``--baseline FILE`` instead runs the fixed-gain baseline of the issue: the hand-tuned gains (and
the certified nominal gains when the gain-set file exists) on flat ground and on ``rough:2``
for every seed of ``--baseline-seeds``, ``--seconds`` each, and writes every run, a summary per
gains and terrain, and provenance (command, seeds, toolkit version, date) atomically to FILE.

Examples
--------
>>> parse_gains("3,0,0.3")
(3.0, 0.0, 0.3)
>>> parse_gains("3,0")
Traceback (most recent call last):
...
toolkit.errors.ToolkitInputError: --gains must be 'hand', 'nominal' or KP,KI,KD; got '3,0'
"""

from __future__ import annotations

import argparse
import io
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.commands._common import default_gain_set_path, legacy_arg, outputs
from toolkit.errors import ToolkitInputError

__all__ = [
    "BASELINE_TERRAINS",
    "JSON_KEYS",
    "SCENARIO_OPTIONS",
    "GifRecorder",
    "cmd_simulate",
    "fixed_gain_baseline",
    "joint_gains",
    "parse_gains",
    "register",
    "scenario_args",
    "scenario_of_args",
]

#: The scenario options (dest -> :class:`~toolkit.envs.scenario.Scenario` field), shared with
#: ``sacpid evaluate``; their ranges are in :data:`toolkit.commands._common.OPTION_RULES`.
SCENARIO_OPTIONS = {
    "payload": "payload_fraction",
    "speed": "speed_mps",
    "pushes": "push_force_n",
    "friction": "foot_friction",
    "kt_scale": "kt_scale",
}

#: Terrains of the fixed-gain baseline.
BASELINE_TERRAINS = ("flat", "rough:2")

#: The keys of ``--json``, in order: the fixed-gain metrics, then energy and speed tracking
#: (``cot`` is the electrical CoT, the same number as ``cot_elec``). Built on first use by the
#: module ``__getattr__`` below: ``toolkit.sim`` loads PyBullet and python-control, which
#: building the ``sacpid`` parser must not.
JSON_KEYS: tuple[str, ...]


def __getattr__(name: str) -> tuple[str, ...]:
    if name == "JSON_KEYS":
        return _json_keys()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _json_keys() -> tuple[str, ...]:
    from toolkit.sim.runner import ENERGY_KEYS, SIMULATE_KEYS

    return (*SIMULATE_KEYS, *ENERGY_KEYS)


#: Keys of the text output's lines that repeat another one (``cot_elec`` is ``cot``).
_TEXT_SKIP = frozenset({"cot_elec"})

_LABELS = {
    "avg_mech_power_w": ("average mechanical power", "W"),
    "avg_elec_power_w": ("average electrical power (battery)", "W"),
    "cot": ("electrical cost of transport CoT_elec", ""),
    "tracking_rmse_rad": ("joint tracking RMSE", "rad"),
    "roll_pitch_var": ("roll-pitch variance", "rad^2"),
    "distance_m": ("distance walked", "m"),
    "fell": ("fell", ""),
    "id_floor_power_w": ("inverse-dynamics floor", "W"),
    "cot_mech": ("mechanical cost of transport CoT_mech", ""),
    "cot_elec": ("electrical cost of transport CoT_elec", ""),
    "battery_j_per_m": ("battery energy per metre", "J/m"),
    "pos_mech_work_j": ("positive mechanical work", "J"),
    "commanded_speed_mps": ("commanded forward speed", "m/s"),
    "speed_mps": ("achieved forward speed", "m/s"),
    "speed_ratio": ("achieved / commanded speed", ""),
    "short_distance": ("short (< 70% of commanded)", ""),
}


def register(subparsers) -> argparse.ArgumentParser:
    """Add the ``simulate`` subcommand to an ``argparse`` subparsers object.

    Examples
    --------
    >>> p = argparse.ArgumentParser(); sub = p.add_subparsers(); _ = register(sub)
    >>> a = p.parse_args(["simulate", "--gains", "nominal"])
    >>> a.gains, a.terrain, a.seconds
    ('nominal', 'flat', 10.0)
    """
    p = subparsers.add_parser(
        "simulate",
        help="trot in PyBullet under fixed PID gains: power, CoT, tracking, stability",
        description="One fixed-gain trot of the robot in PyBullet at 1 kHz under the toolkit's "
        "PID; prints average mechanical and electrical power, cost of transport, tracking "
        "RMSE, roll-pitch variance, distance, whether it fell, and the inverse-dynamics floor.",
    )
    p.add_argument("--robot", default="solo12", help="robot name (default solo12)")
    p.add_argument("--gains", default="hand", help="hand | nominal | KP,KI,KD (default hand)")
    p.add_argument("--gainset", help="gain-set file for --gains nominal "
                   "(default data/gainsets/ROBOT_switching.json)")  # fmt: skip
    legacy_arg(p)
    p.add_argument("--uncertified", action="store_true",
                   help="accept a gain-set file marked \"certified\": false (a notice on "
                   "stderr; recorded in --baseline provenance)")  # fmt: skip
    p.add_argument("--terrain", default="flat", help="flat | rough:LEVEL (default flat)")
    p.add_argument("--seconds", type=float, default=10.0, help="measured time, s (default 10)")
    p.add_argument("--seed", type=int, default=0, help="terrain seed (default 0)")
    p.add_argument("--feedforward", choices=("static", "id"), help="add a model feedforward")
    p.add_argument(
        "--regeneration",
        action="store_true",
        help="braking energy charges the battery (default: it is dissipated in the drives)",
    )
    p.add_argument("--gif", help="write an animation (TinyRenderer, ~20 fps) to this file")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.add_argument(
        "--baseline",
        metavar="FILE",
        help="run the fixed-gain baseline (hand and "
        "nominal gains, flat and rough:2, --baseline-seeds) and write FILE",
    )
    p.add_argument("--baseline-seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4],
                   help="seeds of --baseline (default 0 1 2 3 4)")  # fmt: skip
    scenario_args(p)
    outputs(p, gif="file", baseline="file")
    p.set_defaults(handler=cmd_simulate)
    return p


def scenario_args(p: argparse.ArgumentParser) -> None:
    """Add ``--payload``, ``--speed``, ``--pushes``, ``--friction`` and ``--kt-scale``."""
    p.add_argument("--payload", type=float, metavar="FRACTION",
                   help="added base mass over nominal, 0..0.5 (default 0)")  # fmt: skip
    p.add_argument("--speed", type=float, metavar="M_S",
                   help="commanded forward speed, m/s (default the gait's, 0.25)")  # fmt: skip
    p.add_argument("--pushes", type=float, metavar="N",
                   help="force of the pushes on the base, N (0 = off; from 1 s every 2 s for "
                   "0.1 s, random directions)")  # fmt: skip
    p.add_argument("--friction", type=float, metavar="MU",
                   help="foot lateral friction (default 1.0)")  # fmt: skip
    p.add_argument("--kt-scale", type=float, metavar="S",
                   help="motor torque constant over nominal, 0.8..1.2 (default 1)")  # fmt: skip


def scenario_of_args(args: argparse.Namespace, base: Any = None) -> Any:
    """The :class:`~toolkit.envs.scenario.Scenario` of the scenario options over ``base``
    (default the nominal), or ``None`` when none was given.

    Examples
    --------
    >>> scenario_of_args(argparse.Namespace(payload=0.25, speed=None)).payload_fraction
    0.25
    >>> scenario_of_args(argparse.Namespace(payload=None)) is None
    True
    """
    from toolkit.envs.scenario import Scenario

    given = {f: getattr(args, d) for d, f in SCENARIO_OPTIONS.items()
             if getattr(args, d, None) is not None}  # fmt: skip
    if not given:
        return None
    return (base or Scenario()).replace(**given)


def parse_gains(text: str) -> str | tuple[float, float, float]:
    """``"hand"``, ``"nominal"`` or a checked ``(kp, ki, kd)`` from ``"KP,KI,KD"``.

    Examples
    --------
    >>> parse_gains("hand")
    'hand'
    >>> parse_gains("3,nan,0.3")
    Traceback (most recent call last):
    ...
    toolkit.errors.ToolkitInputError: --gains ki must be finite, got nan
    >>> parse_gains("3,0,-0.3")
    Traceback (most recent call last):
    ...
    toolkit.errors.ToolkitInputError: --gains kd must be >= 0, got -0.3
    """
    s = str(text).strip().lower()
    if s in ("hand", "nominal"):
        return s
    parts = [x.strip() for x in s.split(",")]
    bad = ToolkitInputError(f"--gains must be 'hand', 'nominal' or KP,KI,KD; got {text!r}")
    if len(parts) != 3:
        raise bad
    try:
        values = tuple(float(x) for x in parts)
    except ValueError:
        raise bad from None
    for name, v in zip(("kp", "ki", "kd"), values, strict=True):
        if not math.isfinite(v):
            raise ToolkitInputError(f"--gains {name} must be finite, got {v}")
        if v < 0:
            raise ToolkitInputError(f"--gains {name} must be >= 0, got {v:g}")
    return values  # type: ignore[return-value]


def joint_gains(robot, per_group: dict[str, Any]):
    """Per-joint :class:`toolkit.pid.PIDGains` from ``{group: (kp, ki, kd)}``.

    Examples
    --------
    >>> from toolkit.robots import load_robot
    >>> g = joint_gains(load_robot("solo12"), {"HAA": (1, 0, 0.1), "HFE": (2, 0, 0.2),
    ...                                        "KFE": (3, 0, 0.3)})
    >>> g.kp[:3].tolist(), g.kd[-1]
    ([1.0, 2.0, 3.0], np.float64(0.3))
    """
    from toolkit.pid import PIDGains

    missing = [g for g in robot.group_names if g not in per_group]
    if missing:
        raise ToolkitInputError(f"gains lack group(s) {missing}")
    rows = np.array(
        [np.asarray(per_group[robot.group_of(j)], dtype=float) for j in robot.joint_names]
    )
    if rows.shape != (len(robot.joint_names), 3):
        raise ToolkitInputError(f"per-group gains must be (kp, ki, kd) triples, got {rows.shape}")
    return PIDGains(rows[:, 0], rows[:, 1], rows[:, 2])


def _resolve_gains(args: argparse.Namespace, robot):
    from toolkit.pid import PIDGains

    choice = parse_gains(args.gains)
    if choice == "hand":  # the robot's hand-tuned gains (robots.toml [design])
        kp, ki, kd = robot.design.hand_tuned
        return PIDGains(kp, ki, kd), f"hand ({kp:g}, {ki:g}, {kd:g})"
    if choice == "nominal":
        path = default_gain_set_path(args.gainset, robot.name)
        if not path.is_file():
            raise ToolkitInputError(
                f"--gains nominal needs the gain-set file {path}, which does not exist "
                "(run sacpid certify, or pass --gainset FILE)"
            )
        from toolkit.certify.gainset import load_gain_set

        uncertified = bool(getattr(args, "uncertified", False))
        from toolkit.certify.gainset import check_legacy

        gain_set = load_gain_set(path, uncertified=uncertified)
        args.used_uncertified = not gain_set.certified  # the baseline's provenance says so
        args.used_legacy = check_legacy(gain_set, path, acknowledged=args.legacy_gain_set,
                                        command="sacpid simulate")  # fmt: skip
        if not gain_set.certified:
            print(f"sacpid simulate: notice: {path} is an UNCERTIFIED gain set (--uncertified)",
                  file=sys.stderr)  # fmt: skip
        if gain_set.robot != robot.name:
            raise ToolkitInputError(f"{path} is for robot {gain_set.robot!r}, not {robot.name!r}")
        nominal = {g: np.asarray(gain_set.nominal[g], dtype=float) for g in gain_set.groups}
        return joint_gains(robot, nominal), f"nominal from {path}"
    return PIDGains(*choice), "kp,ki,kd = " + ",".join(f"{v:g}" for v in choice)


class GifRecorder:
    """Collects TinyRenderer frames during a run (an ``on_step`` callback) and writes a GIF.

    Parameters
    ----------
    fps : float
        Frames per second of simulated time (and of the animation).
    width, height : int
        Frame size, pixels.
    """

    def __init__(self, fps: float = 20.0, width: int = 320, height: int = 240) -> None:
        self.fps, self.width, self.height = float(fps), int(width), int(height)
        self.frames: list[np.ndarray] = []
        self._next_t = 0.0

    def __call__(self, sim, record) -> None:
        """Render a frame when the gait clock reaches the next frame time."""
        if record.t + 1e-9 < self._next_t or record.done:
            return
        self._next_t += 1.0 / self.fps
        from toolkit._pybullet import p

        c = sim.world.client
        target = [float(record.base_position[0]), float(record.base_position[1]), 0.15]
        view = c.computeViewMatrixFromYawPitchRoll(target, 0.9, 50.0, -25.0, 0.0, 2)
        proj = c.computeProjectionMatrixFOV(55.0, self.width / self.height, 0.02, 10.0)
        _, _, rgba, _, _ = c.getCameraImage(
            self.width, self.height, view, proj, renderer=p.ER_TINY_RENDERER
        )
        img = np.reshape(np.asarray(rgba, dtype=np.uint8), (self.height, self.width, 4))
        self.frames.append(img[:, :, :3].copy())

    def write(self, path: str | Path) -> Path:
        """Write the frames as an animated GIF, atomically."""
        from PIL import Image

        from toolkit._io import atomic_write_bytes

        if not self.frames:
            raise ToolkitInputError("no frames were rendered (the run ended at once)")
        images = [Image.fromarray(f) for f in self.frames]
        buf = io.BytesIO()
        images[0].save(
            buf, format="GIF", save_all=True, append_images=images[1:],
            duration=round(1000 / self.fps), loop=0,
        )  # fmt: skip
        return atomic_write_bytes(path, buf.getvalue())


def _jsonable(value: Any) -> Any:
    if isinstance(value, bool | np.bool_):
        return bool(value)
    v = float(value)
    return v if math.isfinite(v) else None


def fixed_gain_baseline(
    robot, gains: dict[str, Any], terrains=BASELINE_TERRAINS, seeds=(0, 1, 2), seconds=10.0
) -> dict[str, Any]:
    """Every ``(gains, terrain, seed)`` run and a summary per gains and terrain.

    Examples
    --------
    >>> from toolkit.pid import PIDGains
    >>> from toolkit.robots import load_robot
    >>> b = fixed_gain_baseline(load_robot("solo12"), {"hand": PIDGains(3.0, 0.0, 0.3)},
    ...                         ("flat",), (0,), seconds=0.1)
    >>> b["summary"][0]["falls"], len(b["runs"])
    (0, 1)
    """
    from toolkit.sim import simulate

    runs, summary = [], []
    for name, g in gains.items():
        for terrain in terrains:
            rows = []
            for seed in seeds:
                res = simulate(robot, g, terrain, seconds=seconds, seed=int(seed))
                d = res.as_dict()
                row = {"gains": name, "terrain": terrain, "seed": int(seed),
                       **{k: _jsonable(d[k]) for k in _json_keys()},
                       "duration_s": res.duration_s, "blowups": res.blowups,
                       "base_height_m": _jsonable(res.base_height_m)}  # fmt: skip
                rows.append(row)
            runs += rows

            def stats(key: str, rows=rows) -> dict[str, float]:
                v = np.array([r[key] for r in rows if r[key] is not None], dtype=float)
                return {"mean": float(v.mean()), "min": float(v.min()), "max": float(v.max())}

            summary.append({
                "gains": name, "terrain": terrain, "seeds": [int(x) for x in seeds],
                "falls": sum(bool(r["fell"]) for r in rows),
                "blowups": sum(r["blowups"] for r in rows),
                "walked_forward": all(r["distance_m"] > 0 for r in rows),
                "short_distance": sum(bool(r["short_distance"]) for r in rows),
                **{k: stats(k) for k in ("avg_mech_power_w", "avg_elec_power_w", "cot",
                                         "tracking_rmse_rad", "distance_m", "roll_pitch_var",
                                         "cot_mech", "battery_j_per_m", "speed_ratio")},
                "id_floor_power_w": rows[0]["id_floor_power_w"],
            })  # fmt: skip
    return {"runs": runs, "summary": summary}


def _cmd_baseline(args: argparse.Namespace, robot) -> int:
    import datetime as _dt
    import shlex

    from toolkit._io import atomic_write_text
    from toolkit._provenance import __version__, dependency_versions
    from toolkit.pid import HAND_TUNED_GAINS, PIDGains

    gains: dict[str, Any] = {"hand": PIDGains(*HAND_TUNED_GAINS)}
    path = default_gain_set_path(args.gainset, robot.name)
    note = f"nominal gains: {path} not found, not run"
    if path.is_file():
        args.gains = "nominal"
        gains["nominal"], note = _resolve_gains(args, robot)
    started = _dt.datetime.now(_dt.UTC)
    result = fixed_gain_baseline(robot, gains, BASELINE_TERRAINS, args.baseline_seeds,
                                 args.seconds)  # fmt: skip
    argv = sys.argv[1:] if sys.argv[1:] and sys.argv[1] == "simulate" else None
    command = (
        "sacpid " + shlex.join(argv) if argv else f"sacpid simulate --baseline {args.baseline}"
    )
    doc = {
        "provenance": {
            "command": command,
            "robot": robot.name,
            "seconds": args.seconds,
            "seeds": list(args.baseline_seeds),
            "terrains": list(BASELINE_TERRAINS),
            "gains_per_joint": {k: v.as_array().tolist() for k, v in gains.items()},
            "nominal": note,
            **({"uncertified": True} if getattr(args, "used_uncertified", False) else {}),
            **({"legacy_gain_set": True} if getattr(args, "used_legacy", False) else {}),
            "toolkit_version": __version__,
            "versions": dependency_versions(),
            "date": started.isoformat(timespec="seconds"),
        },
        **result,
    }
    out = atomic_write_text(args.baseline, json.dumps(doc, indent=1) + "\n")
    if args.json:
        print(json.dumps({"out": str(out), "summary": result["summary"]}))
        return 0
    floor = result["summary"][0]["id_floor_power_w"]
    print(
        f"{'gains':8} {'terrain':8} falls  mech W  batt W CoT_elec CoT_mech   RMSE  speed %"
        "  short  distance m (min..max)"
    )
    for r in result["summary"]:
        d, mean = r["distance_m"], {k: v["mean"] for k, v in r.items() if isinstance(v, dict)}
        print(
            f"{r['gains']:8} {r['terrain']:8} {r['falls']:>5} {mean['avg_mech_power_w']:7.3f} "
            f"{mean['avg_elec_power_w']:7.2f} {mean['cot']:8.2f} {mean['cot_mech']:8.3f} "
            f"{mean['tracking_rmse_rad']:6.3f} {100 * mean['speed_ratio']:7.1f} "
            f"{r['short_distance']:>6}  {d['mean']:.3f} ({d['min']:.3f}..{d['max']:.3f})"
        )
    print(
        f"inverse-dynamics floor {floor:.3f} W; CoT_elec = battery energy / (m g d), CoT_mech = "
        f"sum |tau qdot| dt / (m g d) (the paper's); short = runs under 70% of the commanded "
        f"distance; wrote {out}; {note}"
    )
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    """Handler of ``sacpid simulate``; returns the exit status."""
    from toolkit.robots import load_robot
    from toolkit.sim import parse_terrain, simulate

    terrain = parse_terrain(args.terrain)
    scenario = scenario_of_args(args)
    if scenario is not None:
        scenario = scenario.replace(terrain_level=terrain.level)
    robot = load_robot(args.robot)
    if args.baseline:
        if scenario is not None:
            raise ToolkitInputError(
                "--baseline runs the nominal condition; drop the scenario options "
                "(--payload, --speed, --pushes, --friction, --kt-scale)"
            )
        return _cmd_baseline(args, robot)
    gains, described = _resolve_gains(args, robot)
    if args.gif and Path(args.gif).suffix.lower() != ".gif":
        raise ToolkitInputError(f"--gif must name a .gif file, got {args.gif!r}")
    recorder = GifRecorder() if args.gif else None
    trot, prepare = None, None
    if scenario is not None:
        from toolkit.envs.scenario import simulation_setup
        from toolkit.gait import TrotConfig

        trot = TrotConfig(speed=scenario.speed_mps)
        prepare = simulation_setup(scenario, seed=args.seed)
    res = simulate(
        robot, gains, terrain, seconds=args.seconds, seed=args.seed,
        feedforward=args.feedforward, on_step=recorder, trot=trot, prepare=prepare,
        regeneration=bool(getattr(args, "regeneration", False)),
    )  # fmt: skip
    values = res.as_dict()
    out: dict[str, Any] = {k: _jsonable(values[k]) for k in _json_keys()}
    if scenario is not None:  # only then: the nominal output keeps its keys
        out["scenario"] = scenario.to_dict()
    if recorder is not None:
        recorder.write(args.gif)
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"{robot.name}, gains {described}, terrain {args.terrain}, seed {args.seed}, "
          f"{args.seconds:g} s measured (ran {res.duration_s:g} s)")  # fmt: skip
    if scenario is not None:
        print("scenario: " + ", ".join(f"{k} {v:g}" for k, v in scenario.to_dict().items()))
    for key in _json_keys():
        if key in _TEXT_SKIP:
            continue
        label, unit = _LABELS[key]
        v = values[key]
        text = ("yes" if v else "no") if key in ("fell", "short_distance") else f"{v:.4g}"
        print(f"  {label:38} {text} {unit}".rstrip())
    if recorder is not None:
        print(f"wrote {args.gif} ({len(recorder.frames)} frames)")
    return 0
