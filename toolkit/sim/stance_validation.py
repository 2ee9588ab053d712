"""Stance validation: the dead-load stance model's instability onsets against PyBullet.

The analysis certifies gains on the stance plants of :func:`toolkit.plants.linearize` (feet on
the ground, base payloads): per joint ``1 / (J s^2 + b s + k)`` with ``J = 1 / [M_c^-1]_ii``
(contact-constrained) and ``k`` the ``"dead_load"`` stiffness (the weight carried by the feet
held fixed: an inverted-pendulum, destabilising term). A group's predicted onset is where the
discrete closed loop (ZOH plant, :class:`toolkit.pid.DiscretePID` law) of its worst stance
joint leaves the unit circle (exact Schur-Cohn test, :func:`toolkit.margins.is_stable`):

* ``kp_low``: the lowest Kp (Kd nominal) that holds the dead load, about ``Kp = -k``;
* ``kp_high``: the highest Kp (Kd nominal), the one-sample-delay limit;
* ``kd_high``: the highest Kd (Kp nominal), the 1 kHz chatter limit.

The simulator (:class:`StanceRig`): the base free, the robot standing on flat ground at the
trot's nominal stance pose (no gait), the base mass and inertia scaled by ``1 + payload`` (as
:meth:`toolkit.robots.Robot.with_payload`), all twelve joints under the PID at the nominal
gains plus the static stance torque (:func:`toolkit.plants.static_joint_torque`), so the pose
is an equilibrium. After ``settle_s`` the tested group's four joints switch to the tested gain
and the reference of its ``FL`` joint steps by ``perturbation`` rad; the bisection of
:meth:`toolkit.sim.validation.LegRig.measured_limit` (same bracket rule, same 0.5% width) then
finds the onset with:

* the oscillation test :func:`toolkit.sim.validation.oscillates` (second difference, early
  against late window) for ``kp_high`` and ``kd_high``, on each of the group's joints;
* the growth test :func:`grows` for ``kp_low``: the dead-load instability is a *real* pole
  crossing ``z = 1`` (the stance sinks or slides, no oscillation), which the second difference
  suppresses by design; the first difference over two late windows catches it once the fast
  modes have decayed (``growth_horizon_s``).

The bisection :func:`bisect_onset` and :func:`grows` live in :mod:`toolkit.sim.onset_search`
(imported from here as well).

``StanceConfig(stance_model="contact_mimo")`` predicts with the whole-body model of
:mod:`toolkit.stance_model` instead (rows then also keep ``predicted_dead_load``), and
:func:`toolkit.sim.stance_scoring.stance_rescore` scores a stored run's measurements against
a model without simulating.

Examples
--------
>>> from toolkit.robots import load_robot
>>> pred = stance_predictions(load_robot("solo12"), "KFE", 0.0)
>>> round(pred["kp_low"], 3), round(pred["kd_high"], 2)
(0.654, 5.89)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from toolkit._poly import polyadd
from toolkit.errors import ToolkitInputError
from toolkit.gait import TrotGait
from toolkit.margins import is_stable
from toolkit.pid import HAND_TUNED_GAINS, DiscretePID, PIDConfig, PIDGains
from toolkit.plants import JointPlant, LinearizationConfig, linearize, static_joint_torque
from toolkit.robots import Robot
from toolkit.sim.onset_search import bisect_onset, grows  # re-exported: the API
from toolkit.sim.stance_plot import stance_plot, stance_response  # re-exported: the API
from toolkit.sim.validation_model import _loop_parts, oscillates
from toolkit.sim.world import SimWorld
from toolkit.stance_model import STANCE_MODELS, contact_stance_predictions

__all__ = [
    "ONSETS",
    "StanceConfig",
    "StanceRig",
    "bisect_onset",
    "grows",
    "stance_plants",
    "stance_plot",
    "stance_predictions",
    "stance_response",
    "stance_validate",
]

#: Onset name -> (gain index in (kp, ki, kd), direction the gain moves from nominal).
ONSETS: dict[str, tuple[int, str]] = {"kp_low": (0, "down"), "kp_high": (0, "up"),
                                      "kd_high": (2, "up")}  # fmt: skip


@dataclass(frozen=True)
class StanceConfig:
    """What :func:`stance_validate` measures (module docstring).

    Examples
    --------
    >>> StanceConfig().payloads
    (0.0, 0.25, 0.5)
    >>> StanceConfig(payloads=(3.0,))
    Traceback (most recent call last):
    ...
    toolkit.errors.ToolkitInputError: stance payloads must lie in [0, 2], got (3.0,)
    """

    payloads: tuple[float, ...] = (0.0, 0.25, 0.5)
    groups: tuple[str, ...] | None = None
    onsets: tuple[str, ...] = ("kp_low", "kp_high", "kd_high")
    nominal: tuple[float, float, float] = HAND_TUNED_GAINS
    substeps: int = 1
    settle_s: float = 0.5
    perturbation: float = 1e-4
    window_s: float = 0.1
    horizon_s: float = 0.4
    growth_window_s: float = 0.3
    growth_horizon_s: float = 1.5
    bisection_rel_width: float = 0.005
    target_rel_error: float = 0.2
    stance_model: str = "dead_load"
    hold_settled: bool = False

    def __post_init__(self) -> None:
        if self.stance_model not in STANCE_MODELS:
            raise ToolkitInputError(
                f"stance_model must be one of {', '.join(STANCE_MODELS)}, got {self.stance_model!r}"
            )
        if not self.payloads or any(
            not (isinstance(f, int | float) and math.isfinite(f) and 0 <= f <= 2)
            for f in self.payloads
        ):
            raise ToolkitInputError(f"stance payloads must lie in [0, 2], got {self.payloads}")
        bad = [o for o in self.onsets if o not in ONSETS]
        if bad or not self.onsets:
            raise ToolkitInputError(f"unknown onset(s) {bad}; known: {', '.join(ONSETS)}")
        s = self.substeps
        if isinstance(s, bool) or not isinstance(s, int) or not 1 <= s <= 64:
            raise ToolkitInputError(f"substeps must be an integer in [1, 64], got {s!r}")
        if not (0 < 2 * self.window_s < self.horizon_s):
            raise ToolkitInputError("need 0 < 2 window_s < horizon_s")
        if not (0 < 2 * self.growth_window_s < self.growth_horizon_s):
            raise ToolkitInputError("need 0 < 2 growth_window_s < growth_horizon_s")
        if not (0 < self.bisection_rel_width < 1):
            raise ToolkitInputError("bisection_rel_width must lie in (0, 1)")

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready copy (``stance_model`` only where not the default, so the dead-load
        run's provenance keeps its format)."""
        out = {k: getattr(self, k) for k in self.__dataclass_fields__}
        for key, default in (("stance_model", "dead_load"), ("hold_settled", False)):
            if out[key] == default:
                del out[key]
        return out


def stance_plants(robot: Robot, group: str, payload: float) -> list[JointPlant]:
    """The analysis' four-feet ``stance`` plants of ``group`` at base ``payload``.

    Examples
    --------
    >>> from toolkit.robots import load_robot
    >>> [p.operating_point for p in stance_plants(load_robot("solo12"), "HFE", 0.25)][:1]
    ['stance+25%']
    """
    if group not in robot.groups:
        raise ToolkitInputError(f"unknown group {group!r}; groups: {', '.join(robot.groups)}")
    fractions = () if payload == 0 else (float(payload),)
    fams = linearize(robot, LinearizationConfig(gait_samples=0, payload_fractions=fractions))
    name = "stance" if payload == 0 else f"stance+{round(payload * 100)}%"
    return [p for p in fams[group] if p.operating_point == name]


def stance_predictions(
    robot: Robot,
    group: str,
    payload: float,
    nominal: tuple[float, float, float] = HAND_TUNED_GAINS,
    *,
    integrator: str = "zoh",
    substeps: int = 1,
    model: str = "dead_load",
) -> dict[str, float]:
    """Predicted onsets (module docstring) of ``group``'s worst stance joint at ``payload``.

    ``integrator="euler"`` predicts PyBullet's own integrator at ``substeps`` instead of ZOH.
    ``model="contact_mimo"``: the whole-body MIMO loop of :mod:`toolkit.stance_model`
    instead of the SISO dead-load plants.

    Examples
    --------
    >>> from toolkit.robots import load_robot
    >>> round(stance_predictions(load_robot("solo12"), "HFE", 0.5)["kp_low"], 3)
    1.529
    >>> round(stance_predictions(load_robot("solo12"), "HAA", 0.0, model="contact_mimo")
    ...       ["kp_low"], 3)
    0.389
    """
    if model not in STANCE_MODELS:
        raise ToolkitInputError(f"model must be one of {', '.join(STANCE_MODELS)}, got {model!r}")
    if model == "contact_mimo":
        return contact_stance_predictions(
            robot, group, payload, nominal, integrator=integrator, substeps=substeps
        )
    plants = stance_plants(robot, group, payload)
    out: dict[str, float] = {}
    for name, (i, direction) in ONSETS.items():
        values = [_plant_onset(p, nominal, i, direction, integrator, substeps) for p in plants]
        # The group's onset is its first joint to go: the highest lower bound, lowest upper.
        out[name] = max(values) if direction == "down" else min(values)
    return out


@dataclass
class StanceRig:
    """The robot standing in PyBullet, all joints under the PID, one group's gain under test.

    Examples
    --------
    >>> from toolkit.robots import load_robot
    >>> with StanceRig(load_robot("solo12"), 0.0, settle_s=0.05) as rig:
    ...     y, sat = rig.run("KFE", (3.0, 0.0, 0.3), 1e-4, 50)
    >>> y.shape, sat
    ((50, 4), False)
    """

    robot: Robot
    payload: float = 0.0
    substeps: int = 1
    nominal: tuple[float, float, float] = HAND_TUNED_GAINS
    settle_s: float = 0.5
    hold_settled: bool = False
    world: SimWorld = field(init=False)

    def __post_init__(self) -> None:
        robot = self.robot
        self.q0 = TrotGait(robot).nominal_configuration.copy()
        self.world = SimWorld(robot, substeps=self.substeps)
        c, body = self.world.client, self.world.body
        mass, _, inertia = c.getDynamicsInfo(body, -1)[:3]
        # The analysis' payload (Robot.with_payload): base mass and inertia x (1 + payload).
        scale = 1.0 + float(self.payload)
        c.changeDynamics(body, -1, mass=mass * scale,
                         localInertiaDiagonal=[x * scale for x in inertia])  # fmt: skip
        for i, jid in enumerate(self.world.joint_ids):
            c.changeDynamics(body, jid, jointDamping=robot.actuator_of(i).viscous_friction)
        loaded = robot.with_payload(float(self.payload)) if self.payload else robot
        contacts = np.ones(len(robot.legs), dtype=bool)
        tau, _ = static_joint_torque(loaded, self.q0, contacts)
        self.feedforward = np.array([tau[robot.v_index(j)] for j in range(len(robot.joint_names))])
        self.ref = np.array([self.q0[robot.q_index(j)] for j in range(len(robot.joint_names))])

    def run(
        self, group: str, gains: tuple[float, float, float], step: float, n: int
    ) -> tuple[np.ndarray, bool]:
        """Settle at the nominal gains, switch ``group`` to ``gains``, step its first joint.

        Returns the group's joint deviations from the pose, ``(n, 4)``, and whether a torque
        saturated (or the state blew up) after the switch.

        The robot does not settle at the pose: the feet's forces are not the minimum-norm
        ones the feedforward assumes, and the joints' PID holds the difference 0.014-0.03 rad
        off it (Solo12). ``hold_settled=False`` (the stored runs) switches the gains on that
        error, a torque step of ``(g - Kp_nominal) e`` that saturates the high-Kp runs (the
        ``kp_high`` onsets of ``stance_validation.json`` are such steps, not instabilities).
        ``hold_settled=True`` makes the switch bumpless: the reference becomes the settled
        pose and the PID's static torque there joins the feedforward, so the settled state
        is an equilibrium at every gain and only the ``step`` perturbs it; the deviations are
        then from the settled pose.
        """
        robot, w = self.robot, self.world
        idx = list(robot.groups[group])
        nj = len(robot.joint_names)
        kp, ki, kd = (np.full(nj, float(g)) for g in self.nominal)
        w.reset(self.q0)
        pid = DiscretePID(PIDGains(kp, ki, kd), nj, robot.torque_limits(), PIDConfig(dt=w.dt))
        pid.reset(w.joint_states()[0])
        for _ in range(round(self.settle_s / w.dt)):
            q, _ = w.joint_states()
            w.apply_torques(pid.step(self.ref, q) + self.feedforward)
            w.step()
        pose, feedforward = self.ref, self.feedforward
        if self.hold_settled:
            q_s, _ = w.joint_states()
            feedforward = feedforward + kp * (self.ref - q_s)  # the nominal PID's static part
            pose = q_s.copy()
        for arr, g in zip((kp, ki, kd), gains, strict=True):
            arr[idx] = float(g)
        pid.set_gains(PIDGains(kp, ki, kd))
        ref = pose.copy()
        ref[idx[0]] += step
        ys = np.empty((int(n), len(idx)))
        limit = robot.torque_limits()
        saturated = False
        for k in range(int(n)):
            q, _ = w.joint_states()
            ys[k] = q[idx] - pose[idx]
            if not np.all(np.isfinite(q)):
                ys[k:] = np.nan
                return ys, True
            tau = pid.step(ref, q) + feedforward
            saturated = saturated or bool(np.any(np.abs(tau) >= limit))
            w.apply_torques(tau)
            w.step()
        return ys, saturated

    def measured_onset(
        self, group: str, onset: str, guess: float, cfg: StanceConfig
    ) -> dict[str, float]:
        """Bisect ``onset`` (:data:`ONSETS`) of ``group`` in the simulator (module docstring)."""
        i, direction = ONSETS[onset]
        growth = onset == "kp_low"
        horizon = cfg.growth_horizon_s if growth else cfg.horizon_s
        n = round(horizon / self.world.dt)
        cache: dict[float, tuple[bool, float]] = {}

        def test(g: float) -> bool:
            if g not in cache:
                gains = list(self.nominal)
                gains[i] = g
                y, sat = self.run(group, (gains[0], gains[1], gains[2]), cfg.perturbation, n)
                if growth:
                    cache[g] = grows(y, self.world.dt, cfg.growth_window_s, sat)
                else:
                    res = [oscillates(y[:, j], self.world.dt, cfg.window_s, sat)
                           for j in range(y.shape[1])]  # fmt: skip
                    cache[g] = (any(r[0] for r in res), max(r[1] for r in res))
            return cache[g][0]

        start = self.nominal[i]
        value = bisect_onset(test, start, direction, guess, cfg.bisection_rel_width)
        return {"measured": value, "simulations": len(cache)}

    def close(self) -> None:
        """Release the PyBullet world."""
        self.world.close()

    def __enter__(self) -> StanceRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def stance_validate(robot: Robot, config: StanceConfig | None = None) -> dict[str, Any]:
    """Every onset of every group and payload, simulated against predicted (JSON-ready).

    ``within_target`` per onset: ``|measured / predicted - 1| <= target_rel_error``;
    ``sim_onset_found`` is false where the simulator stayed stable over the whole search
    (``measured`` 0 or inf, :func:`bisect_onset`) or was unstable throughout (nan).
    """
    cfg = config or StanceConfig()
    groups = cfg.groups or tuple(robot.group_names)
    for g in groups:
        if g not in robot.groups:
            raise ToolkitInputError(f"unknown group {g!r}; groups: {', '.join(robot.groups)}")
    rows = []
    for payload in cfg.payloads:
        with StanceRig(
            robot, payload, cfg.substeps, cfg.nominal, cfg.settle_s, cfg.hold_settled
        ) as rig:
            for group in groups:
                pred = stance_predictions(robot, group, payload, cfg.nominal)
                chosen = _chosen_predictions(robot, group, payload, cfg, pred, cfg.substeps)
                # The bisection starts from the dead-load model's guess whatever the model
                # scored, so the measurement does not depend on the model it is compared with.
                pred_int = stance_predictions(
                    robot, group, payload, cfg.nominal, integrator="euler", substeps=cfg.substeps
                )
                for onset in cfg.onsets:
                    meas = rig.measured_onset(group, onset, pred_int[onset], cfg)
                    row = {"group": group, "payload": payload, "onset": onset,
                           "substeps": cfg.substeps, "predicted": pred[onset],
                           "predicted_sim_integrator": pred_int[onset], **meas}  # fmt: skip
                    rows.append(_scored(row, chosen, pred, cfg))
    return {"rows": rows, "all_within_target": all(r["within_target"] for r in rows)}


def _chosen_predictions(
    robot: Robot,
    group: str,
    payload: float,
    cfg: StanceConfig,
    dead: dict[str, float],
    substeps: int = 1,
) -> dict[str, float]:
    """The onsets of ``cfg.stance_model`` (``dead`` itself for the default); other models
    also give theirs under PyBullet's integrator at ``substeps``, keys ``<onset>_sim``."""
    if cfg.stance_model == "dead_load":
        return dead
    out = stance_predictions(robot, group, payload, cfg.nominal, model=cfg.stance_model)
    sim = stance_predictions(robot, group, payload, cfg.nominal, integrator="euler",
                             substeps=substeps, model=cfg.stance_model)  # fmt: skip
    return {**out, **{f"{k}_sim": v for k, v in sim.items()}}


def _scored(
    row: dict[str, Any], chosen: dict[str, float], dead: dict[str, float], cfg: StanceConfig
) -> dict[str, Any]:
    """``row`` with ``predicted`` from ``chosen`` and its error; the dead-load columns kept."""
    onset, m = row["onset"], float(row["measured"])
    p_ = chosen[onset]
    finite = math.isfinite(m) and p_ and math.isfinite(p_)
    rel = m / p_ - 1 if finite else math.nan
    out = dict(row)
    if cfg.stance_model != "dead_load":
        p_sim = chosen[f"{onset}_sim"]
        out.update(
            stance_model=cfg.stance_model, predicted=p_, predicted_dead_load=dead[onset],
            predicted_sim_integrator_dead_load=row.get("predicted_sim_integrator"),
            predicted_sim_integrator=p_sim,
            rel_error_sim_integrator=m / p_sim - 1 if finite and math.isfinite(p_sim) else math.nan,
        )  # fmt: skip
    out.update(rel_error=rel, sim_onset_found=bool(0 < m < math.inf),
               within_target=bool(abs(rel) <= cfg.target_rel_error))  # fmt: skip
    return out


def _plant_onset(
    plant: JointPlant,
    nominal: tuple[float, float, float],
    i: int,
    direction: str,
    integrator: str,
    substeps: int,
) -> float:
    """Onset of gain ``i`` of one plant's discrete closed loop (Schur-Cohn, 1e-9 wide)."""
    base, p_part, d_part = _loop_parts(plant, integrator, substeps, PIDConfig(dt=plant.dt))

    def unstable(g: float) -> bool:
        gains = list(nominal)
        gains[i] = g
        chi = polyadd(polyadd(base, gains[0] * p_part), gains[2] * d_part)
        return not bool(is_stable(chi, plant.dt))

    return bisect_onset(unstable, nominal[i], direction)
