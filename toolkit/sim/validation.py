"""Sim-versus-model validation: does the linear discrete analysis predict the PyBullet loop?

For each joint group one joint of one leg (``FL`` by default) is tested with the base welded to
the world (:class:`toolkit.sim.SimWorld` ``fixed_base=True``, 0.5 m up, the gait's nominal
pose), the leg in the air and the leg's other joints **locked** (PyBullet velocity motors with
target 0 and a 100 N m budget: implicit constraints, the locked joints move < 1e-5 rad). The
tested joint then *is* the analysis' ``swing_locked`` plant ``1 / (J s^2 + b s + k)`` of
:func:`toolkit.plants.linearize` (``J = M_ii + N^2 J_r``, ``k = dg_i/dq_i``, ``b`` the actuator's
viscous friction, given to PyBullet as ``jointDamping``); the coupling to the other joints is
the MIMO check's business (:mod:`toolkit.mimo`), not this one's. The joint's constant gravity
torque ``g_i(q0)`` is added outside the PID, so ``q0`` is an exact equilibrium and the PID
(:class:`toolkit.pid.DiscretePID`: 1 kHz, one sample of delay, 200 Hz derivative filter) sees
the deviation dynamics the analysis linearises.

Three checks per group:

(a) **Step response** of ``step_size`` rad under each of ``step_gains``: overshoot and 10-90%
    rise time, sim against the linear closed loop ``Kp (z - a) N_p / chi(z)`` of the law's
    reference path (:func:`toolkit.pid_ss.reference_step`) and the plant.
(b) **Kp limit** at fixed ``limit_kd``: the analysis predicts ``Kp * 10^(GM/20)``, ``GM`` the
    gain margin (margin engine, :func:`toolkit.margins.margins`) of the loop seen by ``Kp``
    alone, ``L_p = N_p (z - a) / (z^d (z - a) D_p + Kd c (z - 1) N_p)``; the exact Schur-Cohn
    bisection on the closed-loop polynomial is reported beside it. The simulator's limit is
    found by bisection on the gain with the oscillation test below.
(c) **Kd limit** (the 1 kHz chatter boundary) at fixed ``limit_kp``, the same way with
    ``L_d = c (z - 1) N_p / (z^d (z - a) D_p + Kp (z - a) N_p)``.

(d) **Kd limit with the leg's other joints free** (holding only their gravity torques), where
    the tested joint sees ``1 / [M^-1]_ii``: this exposes how PyBullet's rotor model couples
    joints beyond the diagonal armature (:mod:`toolkit.sim.world`): with ``"gear"`` rotors by
    the physical ``N J_r`` (the free knee within 1% of the armature model), with ``"links"`` by
    ``N^2 J_r`` (the free knee 22% lighter, its chatter about 19% lower in Kd). It passes when
    the simulator matches the prediction made with PyBullet's own mass matrix and integrator;
    the error against the analysis (Pinocchio with armature) is reported, not failed.

*Oscillates* (objective definition): after a 1e-4 rad reference step (far from the torque
limit, so the loop stays linear while it grows), the RMS of the second difference of the
joint angle over the late window ``[T - W, T]`` is at least that over the early window
``[W, 2W]`` (``W = 0.1 s``, ``T = 0.4 s``), i.e. the dominant oscillation's envelope does not
decay, growth rate ``sigma >= 0``; or the torque saturates. The second difference suppresses
the slow step transient by ``(w dt)^2`` (1e-5 at 3 rad/s) against the near-critical mode
(hundreds of Hz), so the test switches exactly where a closed-loop pole pair crosses the unit
circle, which is what the analysis' limit is. The bisection stops at 0.5% relative width.

The simulator's integrator
--------------------------
PyBullet integrates by semi-implicit Euler (:mod:`toolkit.sim.world`), not by the ZOH the
analysis assumes for the continuous robot: half a sample less lag, so the simulator's limits
lie well *above* the analysis' (measured: Kd +28%, Kp +50-60%). This is a property of the
simulator, not an error of the analysis: with ``substeps=8`` PyBullet approaches the ZOH plant
and the measured limits approach the analysis'. Every check is therefore run at each of
``substeps`` (1, as the environment runs, and 8), and reported against two predictions:

* ``predicted``: the analysis, ZOH plant (what certifies gains for the robot);
* ``predicted_sim_integrator``: the same margin engine and PID polynomials on the exact
  discretisation of PyBullet's integrator at that substep count.

Pass criteria and tolerances (justified, not tuned):

* limits: ``|measured / predicted_sim_integrator - 1| <= 3%`` (0.5% bisection width, the
  1e-3 inertia agreement of the rotor model, and the window test's finite-time bias, which
  shifts the switching gain by ``~ln(2)/(0.2 s |d sigma/d g|)``, about 1%); and the analysis
  must be conservative: ``predicted <= measured`` at ``substeps=1`` (the certified set, built
  on the analysis, then excludes the simulator's chatter) and, at ``substeps=8``, within the
  residual integrator bias ``|predicted_sim_integrator / predicted - 1|`` plus 3% of it;
* step responses: rise time within 0.5 ms (sampling is 1 ms; interpolated crossings) plus 3%,
  overshoot within 1 percentage point, against the integrator-matched model; against the ZOH
  analysis the same plus the half-sample lag, reported (not failed) at ``substeps=1``.

Examples
--------
>>> from toolkit.robots import load_robot
>>> plant = validation_plants(load_robot("solo12"))["KFE"]
>>> plant.joint, plant.operating_point, round(plant.inertia, 6)
('FL_KFE', 'swing_locked', 0.000907)
>>> round(predicted_limit(plant, (3.0, 0.0, 0.3), "kd")["limit_from_gm"], 2)
0.7
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
import pinocchio as pin

from toolkit._pybullet import p
from toolkit.errors import ToolkitInputError
from toolkit.gait import TrotGait
from toolkit.pid import DiscretePID, PIDConfig, PIDGains, validate_gains
from toolkit.plants import JointPlant
from toolkit.robots import Robot
from toolkit.sim.validation_model import (
    oscillates,
    plant_polynomials,
    predicted_limit,
    predicted_step,
    step_metrics,
    validation_plants,
)
from toolkit.sim.world import SimWorld

__all__ = [
    "LegRig",
    "ValidationConfig",
    "oscillates",
    "plant_polynomials",
    "predicted_limit",
    "predicted_step",
    "step_metrics",
    "validate",
    "validation_plants",
]

#: Torque budget of the velocity motors that lock the leg's other joints, N m.
LOCK_FORCE = 100.0


@dataclass(frozen=True)
class ValidationConfig:
    """What :func:`validate` checks and with which tolerances (module docstring).

    Examples
    --------
    >>> ValidationConfig().substeps
    (1, 8)
    """

    leg: str = "FL"
    step_gains: tuple[tuple[float, float, float], ...] = ((3.0, 0.0, 0.3), (3.0, 0.0, 0.03))
    step_size: float = 0.05
    step_seconds: float = 0.3
    limit_kp: float = 3.0
    limit_kd: float = 0.3
    substeps: tuple[int, ...] = (1, 8)
    perturbation: float = 1e-4
    window_s: float = 0.1
    horizon_s: float = 0.4
    bisection_rel_width: float = 0.005
    limit_tolerance: float = 0.03
    rise_tolerance_s: float = 5e-4
    rise_tolerance_rel: float = 0.03
    overshoot_tolerance_pct: float = 1.0
    base_height: float = 0.5
    groups: tuple[str, ...] | None = None
    free_leg: bool = True
    rotor_inertia: str = "gear"

    def __post_init__(self) -> None:
        for gains in (*self.step_gains, (self.limit_kp, 0.0, self.limit_kd)):
            validate_gains(np.asarray(gains, dtype=float), "validation gains")
            if gains[1] != 0:
                raise ToolkitInputError(f"validation gains must have ki = 0, got {gains}")
        if not self.substeps or any(int(n) != n or not 1 <= n <= 64 for n in self.substeps):
            raise ToolkitInputError(f"substeps must be integers in [1, 64], got {self.substeps}")
        if not (0 < 2 * self.window_s < self.horizon_s):
            raise ToolkitInputError("need 0 < 2 window_s < horizon_s")

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready copy."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass
class LegRig:
    """A fixed-base PyBullet world with one joint under the PID and its leg's others locked.

    Parameters
    ----------
    robot : Robot
    joint : str
        The tested joint.
    substeps : int
        PyBullet substeps per control period.
    base_height : float
        Height of the welded base, m (the leg hangs free).
    lock_others : bool
        Lock the other joints (default); ``False`` leaves them free, holding only their
        constant gravity torques, so the tested joint sees ``1 / [M^-1]_ii``.
    rotor_inertia : str
        PyBullet's rotor model (:class:`toolkit.sim.SimWorld`), ``"gear"`` by default.

    Examples
    --------
    >>> from toolkit.robots import load_robot
    >>> with LegRig(load_robot("solo12"), "FL_KFE") as rig:
    ...     y, _ = rig.run((3.0, 0.0, 0.3), 0.05, 300)
    >>> round(float(y[-1]), 3)
    0.047
    """

    robot: Robot
    joint: str
    substeps: int = 1
    base_height: float = 0.5
    lock_others: bool = True
    rotor_inertia: str = "gear"
    world: SimWorld = field(init=False)

    def __post_init__(self) -> None:
        robot = self.robot
        self.index = robot.joint_names.index(self.joint)
        self.q0 = TrotGait(robot).nominal_configuration.copy()
        self.q0[2] = self.base_height
        self.world = SimWorld(robot, fixed_base=True, substeps=self.substeps,
                              rotor_inertia=self.rotor_inertia)  # fmt: skip
        c, body = self.world.client, self.world.body
        self.jid = self.world.joint_ids[self.index]
        others = [x for i, x in enumerate(self.world.joint_ids) if i != self.index]
        self._others = others
        c.setJointMotorControlArray(
            body, others, p.VELOCITY_CONTROL, targetVelocities=[0.0] * len(others),
            forces=[LOCK_FORCE if self.lock_others else 0.0] * len(others),
        )  # fmt: skip
        act = robot.actuator_of(self.index)
        c.changeDynamics(body, self.jid, jointDamping=act.viscous_friction)
        model = robot.fixed_base_model()
        q_joints = np.array([self.q0[robot.q_index(i)] for i in range(len(robot.joint_names))])
        v = model.joints[model.getJointId(self.joint)].idx_v
        gravity = pin.computeGeneralizedGravity(model, model.createData(), q_joints)
        self.gravity_torque = float(gravity[v])
        # PyBullet's joint order = robot.joint_names order for the fixed-base model's v.
        self._other_gravity = [float(gravity[i]) for i in range(len(gravity)) if i != v]
        m_pin = pin.crba(model, model.createData(), q_joints)
        m_pin = np.triu(m_pin) + np.triu(m_pin, 1).T
        m_sim = self.world.joint_mass_matrix(q_joints)
        #: Inertia the tested joint sees: ``M_ii`` locked, ``1 / [M^-1]_ii`` free; from
        #: Pinocchio with armature (the analysis' model) and from PyBullet's own mass matrix.
        self.inertia_model = float(
            m_pin[v, v] if self.lock_others else 1 / np.linalg.inv(m_pin)[v, v]
        )
        self.inertia_sim = float(
            m_sim[v, v] if self.lock_others else 1 / np.linalg.inv(m_sim)[v, v]
        )
        self.limit = float(act.torque_limit)
        self.y0 = float(q_joints[self.index])

    def run(
        self, gains: tuple[float, float, float], step: float, n: int
    ) -> tuple[np.ndarray, bool]:
        """Reset to ``q0`` at rest, step the reference by ``step`` rad, run ``n`` periods.

        Returns the joint's deviation from ``q0`` at every sample and whether the PID torque
        saturated.
        """
        w = self.world
        w.reset(self.q0)
        pid = DiscretePID(PIDGains(*gains), 1, self.limit, PIDConfig(dt=w.dt))
        pid.reset(np.array([self.y0]))
        ref = np.array([self.y0 + step])
        ys = np.empty(int(n))
        saturated = False
        set_torque, get_state = w.client.setJointMotorControl2, w.client.getJointState
        for k in range(int(n)):
            y = get_state(w.body, self.jid)[0]
            ys[k] = y - self.y0
            if not math.isfinite(y):
                ys[k:] = np.nan
                return ys, True
            tau = float(pid.step(ref, np.array([y]))[0])
            saturated = saturated or bool(pid.saturated[0])
            set_torque(w.body, self.jid, p.TORQUE_CONTROL, force=tau + self.gravity_torque)
            if not self.lock_others:
                w.client.setJointMotorControlArray(
                    w.body, self._others, p.TORQUE_CONTROL, forces=self._other_gravity
                )
            w.step()
        return ys, saturated

    def measured_limit(
        self, gains: tuple[float, float, float], which: str, guess: float, cfg: ValidationConfig
    ) -> dict[str, float]:
        """Bisect the gain ``which`` until the loop oscillates (module docstring).

        The bracket starts at ``guess`` -/+ 10% and is widened until the simulation confirms
        it (its lower end does not oscillate, its upper end does), so the guess only saves
        runs; it cannot bias the result beyond the bisection width.
        """
        n = round(cfg.horizon_s / self.world.dt)
        i = {"kp": 0, "kd": 2}[which]
        base = float(gains[i])
        cache: dict[float, tuple[bool, float]] = {}

        def osc(g: float) -> tuple[bool, float]:
            if g not in cache:
                gg = list(gains)
                gg[i] = g
                y, sat = self.run(cast(tuple[float, float, float], tuple(gg)), cfg.perturbation, n)
                cache[g] = oscillates(y, self.world.dt, cfg.window_s, sat)
            return cache[g]

        if osc(base)[0]:
            raise ToolkitInputError(f"the simulated loop already oscillates at {which} = {base}")
        lo = max(base, 0.9 * guess)
        while osc(lo)[0]:
            lo = max(base, 0.7 * lo)
        hi = max(1.1 * guess, 1.01 * lo)
        while not osc(hi)[0]:
            lo, hi = hi, 1.3 * hi
        while hi / lo - 1 > cfg.bisection_rel_width:
            mid = math.sqrt(lo * hi)
            lo, hi = (mid, hi) if not osc(mid)[0] else (lo, mid)
        return {"measured": math.sqrt(lo * hi), "stable_at": lo, "oscillates_at": hi,
                "sigma_at_stable": osc(lo)[1], "sigma_at_oscillating": osc(hi)[1],
                "simulations": len(cache)}  # fmt: skip

    def close(self) -> None:
        """Release the PyBullet world."""
        self.world.close()

    def __enter__(self) -> LegRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _rel(measured: float, predicted: float) -> float:
    return measured / predicted - 1.0 if predicted else math.nan


def validate(robot: Robot, config: ValidationConfig | None = None) -> dict[str, Any]:
    """Run every check of the module docstring; a JSON-ready dict per group, and ``passed``.

    See :mod:`toolkit.commands.validate` for the command that writes it with provenance.
    """
    cfg = config or ValidationConfig()
    plants = validation_plants(robot, cfg.leg)
    groups = cfg.groups or tuple(plants)
    out: dict[str, Any] = {}
    limit_gains = (cfg.limit_kp, 0.0, cfg.limit_kd)
    for group in groups:
        if group not in plants:
            raise ToolkitInputError(f"unknown group {group!r}; groups: {', '.join(plants)}")
        plant = plants[group]
        res: dict[str, Any] = {"joint": plant.joint, "plant": plant.to_record(), "runs": []}
        analysis = {w: predicted_limit(plant, limit_gains, w) for w in ("kp", "kd")}
        res["predicted"] = analysis
        for sub in cfg.substeps:
            with LegRig(robot, plant.joint, sub, cfg.base_height,
                        rotor_inertia=cfg.rotor_inertia) as rig:  # fmt: skip
                run: dict[str, Any] = {"substeps": sub, "steps": [], "limits": {}}
                n = round(cfg.step_seconds / rig.world.dt)
                for gains in cfg.step_gains:
                    run["steps"].append(_step_check(rig, plant, gains, n, sub, cfg))
                for which in ("kp", "kd"):
                    pred = analysis[which]["limit_schur_cohn"]
                    pred_int = predicted_limit(
                        plant, limit_gains, which, integrator="euler", substeps=sub
                    )["limit_schur_cohn"]
                    meas = rig.measured_limit(limit_gains, which, pred_int, cfg)
                    m = meas["measured"]
                    bias = abs(pred_int / pred - 1.0)
                    ok_int = abs(_rel(m, pred_int)) <= cfg.limit_tolerance
                    if sub == 1:
                        ok_analysis = pred <= m
                        rule = "predicted <= measured (analysis conservative)"
                    else:
                        tol = bias + cfg.limit_tolerance
                        ok_analysis = abs(_rel(m, pred)) <= tol
                        rule = f"|measured/predicted - 1| <= {tol:.4f} (integrator bias + tol)"
                    run["limits"][which] = {
                        "fixed": {"kp": cfg.limit_kp, "kd": cfg.limit_kd},
                        "predicted": pred,
                        "predicted_gm_db": analysis[which]["gm_db"],
                        "predicted_sim_integrator": pred_int,
                        **meas,
                        "rel_error": _rel(m, pred),
                        "rel_error_sim_integrator": _rel(m, pred_int),
                        "tolerance_sim_integrator": cfg.limit_tolerance,
                        "integrator_bias": bias,
                        "analysis_rule": rule,
                        "passed": bool(ok_int and ok_analysis),
                    }
                if cfg.free_leg:
                    run["free_leg"] = {"kd": _free_leg_check(robot, plant, sub, cfg)}
                res["runs"].append(run)
        res["passed"] = all(
            c["passed"]
            for r in res["runs"]
            for c in (*r["steps"], *r["limits"].values(), *r.get("free_leg", {}).values())
        )
        out[group] = res
    return {"groups": out, "passed": all(g["passed"] for g in out.values())}


def _free_leg_check(robot: Robot, plant: JointPlant, sub: int, cfg: ValidationConfig):
    """Kd (chatter) limit with the leg's other joints free: the rotor model's off-diagonal."""
    gains = (cfg.limit_kp, 0.0, cfg.limit_kd)
    with LegRig(robot, plant.joint, sub, cfg.base_height, lock_others=False,
                rotor_inertia=cfg.rotor_inertia) as rig:  # fmt: skip
        model = dataclasses.replace(plant, operating_point="fixed_base_free",
                                    inertia=rig.inertia_model)  # fmt: skip
        sim = dataclasses.replace(model, inertia=rig.inertia_sim)
        pred = predicted_limit(model, gains, "kd")
        pred_model_int = predicted_limit(model, gains, "kd", integrator="euler", substeps=sub)
        pred_sim = predicted_limit(sim, gains, "kd", integrator="euler", substeps=sub)
        meas = rig.measured_limit(gains, "kd", pred_sim["limit_schur_cohn"], cfg)
    m, p_sim = meas["measured"], pred_sim["limit_schur_cohn"]
    return {
        "fixed": {"kp": cfg.limit_kp, "kd": cfg.limit_kd},
        "inertia_model": model.inertia,
        "inertia_sim": sim.inertia,
        "predicted": pred["limit_schur_cohn"],
        "predicted_gm_db": pred["gm_db"],
        "predicted_model_sim_integrator": pred_model_int["limit_schur_cohn"],
        "predicted_sim_integrator": p_sim,
        **meas,
        "rel_error": _rel(m, pred["limit_schur_cohn"]),
        "rel_error_model_sim_integrator": _rel(m, pred_model_int["limit_schur_cohn"]),
        "rel_error_sim_integrator": _rel(m, p_sim),
        "tolerance_sim_integrator": cfg.limit_tolerance,
        "analysis_conservative": bool(pred["limit_schur_cohn"] <= m),
        "analysis_rule": "reported only: PyBullet's free-leg inertia differs from the armature "
        "model by the rotor model's couplings (toolkit.sim.world)",
        "passed": bool(abs(_rel(m, p_sim)) <= cfg.limit_tolerance),
    }


def _step_check(rig: LegRig, plant: JointPlant, gains, n: int, sub: int, cfg: ValidationConfig):
    y_sim, sat = rig.run(gains, cfg.step_size, n)
    dt = rig.world.dt
    y_zoh = predicted_step(plant, gains, cfg.step_size, n)
    y_int = predicted_step(plant, gains, cfg.step_size, n, integrator="euler", substeps=sub)
    final = float(predicted_step(plant, gains, cfg.step_size, 20000)[-1])
    m_sim = step_metrics(y_sim, dt, final)
    m_zoh = step_metrics(y_zoh, dt, final)
    m_int = step_metrics(y_int, dt, final)

    def close(a: dict[str, float], b: dict[str, float]) -> bool:
        rise_tol = cfg.rise_tolerance_s + cfg.rise_tolerance_rel * b["rise_time_s"]
        return (
            abs(a["rise_time_s"] - b["rise_time_s"]) <= rise_tol
            and abs(a["overshoot_pct"] - b["overshoot_pct"]) <= cfg.overshoot_tolerance_pct
        )

    return {
        "gains": list(gains),
        "step_rad": cfg.step_size,
        "saturated": sat,
        "measured": m_sim,
        "predicted": m_zoh,
        "predicted_sim_integrator": m_int,
        "rel_error_rise_time": _rel(m_sim["rise_time_s"], m_zoh["rise_time_s"]),
        "abs_error_overshoot_pct": m_sim["overshoot_pct"] - m_zoh["overshoot_pct"],
        "max_abs_deviation_rad": float(np.max(np.abs(y_sim - y_zoh))),
        "max_abs_deviation_sim_integrator_rad": float(np.max(np.abs(y_sim - y_int))),
        "within_tolerance_of_analysis": close(m_sim, m_zoh),
        "tolerance": {
            "rise_time_s": cfg.rise_tolerance_s,
            "rise_time_rel": cfg.rise_tolerance_rel,
            "overshoot_pct": cfg.overshoot_tolerance_pct,
        },
        "passed": bool(not sat and close(m_sim, m_int) and (sub == 1 or close(m_sim, m_zoh))),
    }
