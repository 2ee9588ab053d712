"""Falsification in PyBullet: worst-case gain schedules of a switching-certified set, walked.

The switching certificate (:mod:`toolkit.certify.lmi`) and the linear falsifier
(:mod:`toolkit.certify.falsify`) speak of the linear joint loops. This module runs the extreme
schedules they cover on the whole robot in PyBullet, through the gain-tuning env itself
(:class:`~toolkit.envs.gain_tuning.Solo12GainTuningEnv`, ``"stance_swing"`` grouping, delta
actions, the fallback off so that nothing replaces the schedule), so that exactly the env's
action map, projection and stance/swing switching apply the gains:

- ``nominal``: the set's nominal gains, actions 0 (the reference the others are compared to);
- ``vertex``: every group at vertex ``s`` of its stance box while its leg is in stance and at
  vertex ``w`` of its swing box in swing (vertices in the certificate's order,
  :func:`toolkit.certify.sdp.box_vertices`: index ``4 bKp + 2 bKi + bKd``, 0 the all-lower
  corner, 7 the all-upper one), actions 0;
- ``sweep``: bang-bang at the per-decision bound from corner ``c`` (stance and swing boxes):
  every action entry is ``+1`` or ``-1`` towards the opposite corner ``7 - c``, so the gains
  move by the largest step the env allows, and turn back when they reach it;
- ``flip``: bang-bang from corner ``c`` reversed at every decision (``+1, -1, +1, ...``
  towards ``7 - c`` and back): the fastest switching the bound allows.

Each run reports whether the robot fell (and when), the forward distance, the mean forward
speed against the commanded one, mechanical power, tracking RMSE and blow-ups (the env's
episode metrics, over the whole gait from the start, no start-up skip), and checks what was
applied: the action-group gains of every decision against the schedule, and the PID's
per-joint gains at the end of every decision against the stance or swing gains of the joint.

Examples
--------
>>> [s.name for s in bang_bang_schedules((0,))]
['sweep 0<->7', 'flip 0<->7']
>>> len(vertex_schedules()), vertex_schedules()[9].name
(64, 'vertex s1/w1')
"""

from __future__ import annotations

__all__ = [
    "DEFAULT_MAX_DELTA",
    "FALSIFY_KINDS",
    "RunSchedule",
    "bang_bang_schedules",
    "falsify_schedules",
    "parse_pairs",
    "run_schedule",
    "schedule_gains",
    "summarise",
    "vertex_schedules",
]

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from toolkit.certify.sdp import box_vertices
from toolkit.envs.config import EnvConfig
from toolkit.envs.gain_tuning import Solo12GainTuningEnv
from toolkit.errors import ToolkitInputError

#: The per-decision bound of the shipped scheduled training configs
#: (``configs/sac_solo12_scheduled*.toml``) and of the linear falsifier's gait search.
DEFAULT_MAX_DELTA = 0.2

#: Schedule kinds, in the order they are run and reported.
FALSIFY_KINDS = ("nominal", "vertex", "sweep", "flip")

#: Bang-bang start corners: one end of each of the box's four diagonals (the other is 7 - c).
_DIAGONALS = (0, 1, 2, 3)


@dataclass(frozen=True)
class RunSchedule:
    """One schedule to walk.

    Attributes
    ----------
    kind : str
        One of :data:`FALSIFY_KINDS`.
    stance_vertex, swing_vertex : int or None
        The vertex of the stance and swing boxes the run starts at (``None``: nominal).
    """

    kind: str
    stance_vertex: int | None = None
    swing_vertex: int | None = None

    @property
    def name(self) -> str:
        """Short label: ``nominal``, ``vertex s3/w5``, ``sweep 0<->7``, ``flip 1<->6``."""
        if self.kind == "nominal":
            return "nominal"
        if self.kind == "vertex":
            return f"vertex s{self.stance_vertex}/w{self.swing_vertex}"
        return f"{self.kind} {self.stance_vertex}<->{7 - int(self.stance_vertex or 0)}"


def vertex_schedules(pairs: Sequence[tuple[int, int]] | None = None) -> list[RunSchedule]:
    """The fixed vertex schedules: all 64 ``(stance, swing)`` vertex pairs, or ``pairs``.

    >>> [s.name for s in vertex_schedules([(0, 7)])]
    ['vertex s0/w7']
    """
    chosen = pairs if pairs is not None else [(s, w) for s in range(8) for w in range(8)]
    return [RunSchedule("vertex", int(s), int(w)) for s, w in chosen]


def bang_bang_schedules(corners: Sequence[int] = _DIAGONALS) -> list[RunSchedule]:
    """A ``sweep`` and a ``flip`` schedule from each start corner (both phases there).

    >>> [s.name for s in bang_bang_schedules((3,))]
    ['sweep 3<->4', 'flip 3<->4']
    """
    out = []
    for c in corners:
        if not 0 <= int(c) <= 7:
            raise ToolkitInputError(f"a box corner index lies in 0..7, got {c}")
        out += [RunSchedule("sweep", int(c), int(c)), RunSchedule("flip", int(c), int(c))]
    return out


def parse_pairs(text: str) -> list[tuple[int, int]] | None:
    """``--pairs``: ``"all"`` (``None``: all 64), ``"none"`` (``[]``) or ``S:W[,S:W...]``.

    Examples
    --------
    >>> parse_pairs("0:7,7:0"), parse_pairs("all"), parse_pairs("none")
    ([(0, 7), (7, 0)], None, [])
    >>> parse_pairs("0:8")
    Traceback (most recent call last):
    ...
    toolkit.errors.ToolkitInputError: --pairs must be all, none or STANCE:SWING vertex pairs \
in 0..7 (e.g. 0:7,7:0); got '0:8'
    """
    s = str(text).strip().lower()
    if s == "all":
        return None
    if s == "none":
        return []
    bad = ToolkitInputError(
        "--pairs must be all, none or STANCE:SWING vertex pairs in 0..7 (e.g. 0:7,7:0); "
        f"got {text!r}"
    )
    out = []
    for item in s.split(","):
        a, colon, b = item.strip().partition(":")
        if not colon or not a.strip().isdigit() or not b.strip().isdigit():
            raise bad
        pair = (int(a), int(b))
        if not (0 <= pair[0] <= 7 and 0 <= pair[1] <= 7):
            raise bad
        if pair not in out:
            out.append(pair)
    return out


def falsify_schedules(
    pairs: Sequence[tuple[int, int]] | None = None, bang_bang: bool = True
) -> list[RunSchedule]:
    """Nominal, the vertex schedules of ``pairs`` (all 64 by default) and the bang-bang ones.

    >>> len(falsify_schedules()), len(falsify_schedules([(0, 0)], bang_bang=False))
    (73, 2)
    """
    return [
        RunSchedule("nominal"),
        *vertex_schedules(pairs),
        *(bang_bang_schedules() if bang_bang else []),
    ]


def schedule_gains(env: Solo12GainTuningEnv, schedule: RunSchedule) -> np.ndarray:
    """The action-group gains ``(n_groups, 3)`` a schedule starts at in ``env``: each group at
    its stance or swing vertex of the box the env's action map projects it into.

    >>> env = Solo12GainTuningEnv(grouping="stance_swing",
    ...                           gain_set="data/gainsets/solo12_scheduled_switching.json")
    >>> g = schedule_gains(env, RunSchedule("vertex", 0, 7))
    >>> lo, hi = env.action_map.lower, env.action_map.upper
    >>> bool((g[:3] == lo[:3]).all()), bool((g[3:] == hi[3:]).all())  # stance rows, then swing
    (True, True)
    >>> env.close()
    """
    amap = env.action_map
    if schedule.kind == "nominal":
        return amap.project(amap.nominal)
    phases = env.grouping.phase_of_group()
    rows = []
    for g, phase in enumerate(phases):
        v = schedule.swing_vertex if phase == "swing" else schedule.stance_vertex
        rows.append(box_vertices(amap.lower[g], amap.upper[g])[int(v or 0)])
    return np.array(rows)


def run_schedule(
    schedule: RunSchedule,
    *,
    gain_set: str,
    seconds: float,
    terrain_level: int = 0,
    seed: int = 0,
    max_delta: float = DEFAULT_MAX_DELTA,
    env_config: EnvConfig | None = None,
) -> dict[str, Any]:
    """Walk one schedule in the env for ``seconds`` of gait; one JSON-ready row.

    Parameters
    ----------
    schedule : RunSchedule
    gain_set : str
        Path of the (switching-certified) gain-set file the env projects into.
    seconds : float
        Gait time, s (``round(seconds * decision_hz)`` decisions).
    terrain_level, seed : int
        Env terrain level (0 flat) and reset seed (which draws the terrain).
    max_delta : float
        The env's per-decision bound (``max_delta_fraction``), fraction of the box width.
    env_config : EnvConfig, optional
        The env the runs start from (its robot, trot, fall and monitor heights; e.g. Go1's
        ``configs/env_go1.toml``); default the default (Solo12) env. The gain set, grouping,
        action mode, bound, fallback and terrain level above replace its own.

    Returns
    -------
    dict
        Measures (``fell``, ``fell_at_s``, ``blowup``, ``distance_m``, ``speed_m_s``,
        ``commanded_speed_m_s``, ``speed_ratio``, ``avg_mech_power_w``, ``tracking_rmse_rad``,
        ...), ``walked_forward`` and the checks of the applied gains (``applied``).

    Examples
    --------
    >>> row = run_schedule(RunSchedule("vertex", 7, 0), gain_set="data/gainsets/"
    ...                    "solo12_scheduled_switching.json", seconds=0.1)
    >>> row["fell"], row["applied"]["off_schedule"], row["applied"]["pid_rows_off"]
    (False, 0.0, 0)
    """
    cfg = (env_config or EnvConfig()).replace(
        gain_set=gain_set, grouping="stance_swing", action_mode="delta",
        max_delta_fraction=float(max_delta), fallback=False, terrain_level=int(terrain_level),
    )  # fmt: skip
    probe = Solo12GainTuningEnv(cfg)
    start = schedule_gains(probe, schedule)
    probe.close()
    env = Solo12GainTuningEnv(cfg.replace(initial_gains=tuple(map(tuple, start.tolist()))))
    try:
        return _walk(env, schedule, start, seconds, seed)
    finally:
        env.close()


def _walk(
    env: Solo12GainTuningEnv,
    schedule: RunSchedule,
    start: np.ndarray,
    seconds: float,
    seed: int,
) -> dict[str, Any]:
    amap, cfg = env.action_map, env.config
    _, info = env.reset(seed=int(seed))
    if not np.array_equal(info["gains"], start):
        # Not bad input: the env's initial gains and projection disagree with this module.
        raise RuntimeError(f"{schedule.name}: the env started at other gains than asked")
    policy = _policy(schedule, amap.lower, amap.upper, start, amap.max_delta_fraction)
    stance_rows, swing_rows = env.grouping.joint_group  # action group of each joint
    n = max(1, round(seconds * cfg.decision_hz))
    width = amap.width
    lo_seen, hi_seen = start.copy(), start.copy()
    prev = start
    max_step = off_schedule = 0.0
    pid_stance = pid_swing = pid_off = projected = outside_cert = decisions = 0
    certificate_reported = False
    terminated = False
    for k in range(n):
        action, expected = policy(k, prev)
        _, _, terminated, _, info = env.step(action)
        decisions += 1
        gains = info["gains"]
        # What the action map applied, against the schedule's own arithmetic.
        off_schedule = max(off_schedule, float(np.max(np.abs(gains - expected))))
        step = np.divide(np.abs(gains - prev), width, out=np.zeros_like(width), where=width > 0)
        max_step = max(max_step, float(step.max()))
        lo_seen, hi_seen = np.minimum(lo_seen, gains), np.maximum(hi_seen, gains)
        projected += int(info["projected"])
        if "in_certificate" in info:  # reported by envs that know their certificate
            certificate_reported = True
            outside_cert += int(not info["in_certificate"])
        # The PID's per-joint gains: each row is its joint's stance or swing gains (a row
        # equal to both, as under the nominal gains, counts as stance).
        pid = env.sim.pid.gains if env.sim is not None else np.empty((0, 3))
        is_stance = (pid == gains[stance_rows]).all(axis=1)
        is_swing = (pid == gains[swing_rows]).all(axis=1)
        pid_stance += int(is_stance.sum())
        pid_swing += int((is_swing & ~is_stance).sum())
        pid_off += int((~is_stance & ~is_swing).sum())
        prev = gains
        if terminated:
            break
    metrics = info["episode_metrics"]
    t_gait = float(env.sim.t) if env.sim is not None else math.nan
    duration = decisions * env.n_sub * env.dt
    distance = float(metrics["distance_m"])
    speed = distance / duration if duration > 0 else math.nan
    commanded = float(cfg.trot_speed)
    fell, blowup = bool(metrics["fell"]), bool(metrics["blowup"])
    swept = np.divide(hi_seen - lo_seen, width, out=np.ones_like(width), where=width > 0)
    return {
        "name": schedule.name,
        "kind": schedule.kind,
        "stance_vertex": schedule.stance_vertex,
        "swing_vertex": schedule.swing_vertex,
        "terrain_level": int(info["terrain_level"]),
        "fell": fell,
        "fell_at_s": t_gait if fell else None,
        "blowup": blowup,
        "walked_forward": bool(not fell and not blowup and distance > 0),
        "decisions": decisions,
        "duration_s": duration,
        "distance_m": distance,
        "speed_m_s": speed,
        "commanded_speed_m_s": commanded,
        "speed_ratio": speed / commanded if commanded > 0 else math.nan,
        **{k: float(metrics[k]) for k in ("avg_mech_power_w", "avg_elec_power_w", "cot",
                                          "tracking_rmse_rad", "roll_pitch_var")},
        "fallbacks": int(metrics["fallbacks"]),
        "gain_violations": int(metrics["gain_violations"]),
        "start_gains": {lab: row for lab, row in zip(env.grouping.labels, start.tolist(),
                                                     strict=True)},
        "applied": {
            "off_schedule": off_schedule,
            "max_step_fraction": max_step,
            "min_swept_fraction": float(swept.min()),
            "projected_decisions": projected,
            "pid_rows_stance": pid_stance,
            "pid_rows_swing": pid_swing,
            "pid_rows_off": pid_off,
            "outside_certificate_decisions": outside_cert if certificate_reported else None,
        },
    }  # fmt: skip


#: ``policy(k, current) -> (action, expected applied gains)`` of decision ``k``.
Policy = Callable[[int, np.ndarray], tuple[np.ndarray, np.ndarray]]


def _policy(
    schedule: RunSchedule,
    lower: np.ndarray,
    upper: np.ndarray,
    start: np.ndarray,
    max_delta: float,
) -> Policy:
    """The actions of a schedule and the gains each should give (computed here from the
    delta rule and the box, not read from the env, so that the run checks the action map)."""
    zero = np.zeros(start.size, dtype=np.float32)
    if schedule.kind in ("nominal", "vertex"):
        return lambda k, current: (zero, start)
    # Towards the opposite corner: +1 on a gain at its lower bound, -1 at its upper one
    # (a zero-width gain is at both; its steps are 0 either way).
    towards = np.where(start == upper, -1.0, 1.0)
    step = max_delta * (upper - lower)
    sign = [1.0]

    def bang_bang(k: int, current: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if schedule.kind == "flip":
            sign[0] = 1.0 if k % 2 == 0 else -1.0
        elif np.array_equal(current, np.where(sign[0] * towards > 0, upper, lower)):
            sign[0] = -sign[0]  # sweep: turn back at the corner reached
        direction = sign[0] * towards
        return direction.ravel().astype(np.float32), np.clip(
            current + direction * step, lower, upper
        )

    return bang_bang


def summarise(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The verdict over the runs and each kind's worst, against the nominal run.

    >>> rows = [{"name": "nominal", "kind": "nominal", "walked_forward": True, "fell": False,
    ...          "blowup": False, "distance_m": 1.0, "avg_mech_power_w": 4.0,
    ...          "tracking_rmse_rad": 0.05},
    ...         {"name": "vertex s0/w0", "kind": "vertex", "walked_forward": False, "fell": True,
    ...          "blowup": False, "distance_m": 0.2, "avg_mech_power_w": 6.0,
    ...          "tracking_rmse_rad": 0.3}]
    >>> s = summarise(rows)
    >>> s["all_walk_forward"], s["failed"], s["verdict"]
    (False, ['vertex s0/w0'], '1 of 1 schedules do not walk forward without falling: vertex s0/w0')
    """
    nominal = next((r for r in rows if r["kind"] == "nominal"), None)
    tested = [r for r in rows if r["kind"] != "nominal"]
    failed = [r["name"] for r in tested if not r["walked_forward"]]
    if not failed:
        verdict = f"all {len(tested)} schedules walk forward without falling"
    else:
        verdict = (
            f"{len(failed)} of {len(tested)} schedules do not walk forward without falling: "
            + ", ".join(failed)
        )
    if nominal is not None and not nominal["walked_forward"]:
        verdict += " (and the nominal gains do not either)"
    kinds = {}
    for kind in FALSIFY_KINDS[1:]:
        mine = [r for r in tested if r["kind"] == kind]
        if not mine:
            continue
        worst = min(mine, key=lambda r: r["distance_m"])
        kinds[kind] = {
            "runs": len(mine),
            "falls": sum(bool(r["fell"]) for r in mine),
            "blowups": sum(bool(r["blowup"]) for r in mine),
            "walked_forward": sum(bool(r["walked_forward"]) for r in mine),
            "shortest": worst["name"],
            "distance_m": _range(mine, "distance_m"),
            "avg_mech_power_w": _range(mine, "avg_mech_power_w"),
            "tracking_rmse_rad": _range(mine, "tracking_rmse_rad"),
        }
    return {
        "verdict": verdict,
        "all_walk_forward": not failed,
        "failed": failed,
        "nominal": None if nominal is None else nominal["name"],
        "kinds": kinds,
    }


def _range(rows: Sequence[dict[str, Any]], key: str) -> dict[str, float]:
    v = np.array([r[key] for r in rows], dtype=float)
    return {"min": float(np.nanmin(v)), "mean": float(np.nanmean(v)), "max": float(np.nanmax(v))}
