"""What the linear discrete analysis predicts for the validation rig (no PyBullet here).

The plant of the tested joint under PyBullet's integrator (:func:`plant_polynomials`), the
closed-loop step of the law's reference path (:func:`predicted_step`), the Kp and Kd stability
limits from the gain margin and from the exact closed-loop polynomial
(:func:`predicted_limit`), and the step metrics and oscillation test that both the analysis and
the simulated rig (:mod:`toolkit.sim.validation`) are measured with.
"""

from __future__ import annotations

import math

import numpy as np

from toolkit._poly import polyadd
from toolkit.errors import ToolkitInputError
from toolkit.margins import TransferFunctionLoops, is_stable, margins
from toolkit.pid import PIDConfig, pid_polynomials
from toolkit.pid_ss import reference_step
from toolkit.plants import JointPlant, LinearizationConfig, linearize, zoh_joint_plant
from toolkit.robots import Robot

__all__ = [
    "oscillates",
    "plant_polynomials",
    "predicted_limit",
    "predicted_step",
    "step_metrics",
    "validation_plants",
]


def validation_plants(robot: Robot, leg: str = "FL") -> dict[str, JointPlant]:
    """The analysis' ``swing_locked`` plant of ``leg``'s joint of every group.

    Examples
    --------
    >>> from toolkit.robots import load_robot
    >>> sorted(validation_plants(load_robot("solo12")))
    ['HAA', 'HFE', 'KFE']
    """
    if leg not in robot.legs:
        raise ToolkitInputError(f"unknown leg {leg!r}; legs: {', '.join(robot.legs)}")
    families = linearize(robot, LinearizationConfig(gait_samples=0, payload_fractions=()))
    out = {}
    for group in robot.group_names:
        joint = next(robot.joint_names[i] for i in robot.groups[group] if robot.leg_of(i) == leg)
        out[group] = next(
            pl
            for pl in families[group]
            if pl.joint == joint and pl.operating_point == "swing_locked"
        )
    return out


def plant_polynomials(
    plant: JointPlant, integrator: str = "zoh", substeps: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """Torque-to-sampled-angle polynomials ``(num (3,), den (3,))`` in ``z`` of one plant.

    ``integrator="zoh"`` is the analysis (:func:`toolkit.plants.zoh_joint_plant`);
    ``"euler"`` is PyBullet's semi-implicit Euler over ``substeps`` substeps per control
    period with the torque held: per substep ``h``, ``v+ = v + h (u - b v - k q) / J``,
    ``q+ = q + h v+``.

    Examples
    --------
    >>> pl = JointPlant("g", "j", "op", 1.0, 0.0, 0.0, 0.0, 0.1)
    >>> [c.round(4).tolist() for c in plant_polynomials(pl, "euler")]
    [[0.0, 0.01, 0.0], [1.0, -2.0, 1.0]]
    """
    j, b, k, dt = plant.inertia, plant.damping, plant.stiffness, plant.dt
    if integrator == "zoh":
        return zoh_joint_plant(j, b, k, dt)
    if integrator != "euler":
        raise ToolkitInputError(f"integrator must be 'zoh' or 'euler', got {integrator!r}")
    h = dt / int(substeps)
    a_s = np.array([[1 - h * h * k / j, h * (1 - h * b / j)], [-h * k / j, 1 - h * b / j]])
    b_s = np.array([h * h / j, h / j])
    a, bb = np.eye(2), np.zeros(2)
    for _ in range(int(substeps)):
        a, bb = a_s @ a, a_s @ bb + b_s
    # q-row transfer function of (a, bb, [1, 0]): num = [0, c1, c0], den = char(a)
    den = np.array([1.0, -np.trace(a), np.linalg.det(a)])
    num = np.array([0.0, bb[0], a[0, 1] * bb[1] - a[1, 1] * bb[0]])
    return num, den


def _loop_parts(plant: JointPlant, integrator: str, substeps: int, config: PIDConfig):
    """``(z^d (z - a) D_p, (z - a) N_p, c (z - 1) N_p)``: the closed-loop polynomial's parts.

    With ``ki = 0`` the law is linear in ``(Kp, Kd)`` over the fixed denominator
    ``z^d (z - a)`` (:func:`toolkit.pid.pid_polynomials`, integrator cancelled), so
    ``chi = base + Kp p_part + Kd d_part``.
    """
    num, den = plant_polynomials(plant, integrator, substeps)
    # Rows: unit Kp, unit Kd; the denominator is the same for both.
    c_num, c_den = pid_polynomials(np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]), config)
    p_num, d_num, c_den = (np.trim_zeros(x, "f") for x in (c_num[0], c_num[1], c_den[0]))
    return np.polymul(c_den, den), np.polymul(p_num, num), np.polymul(d_num, num)


def predicted_limit(
    plant: JointPlant,
    gains: tuple[float, float, float],
    which: str,
    *,
    integrator: str = "zoh",
    substeps: int = 1,
    config: PIDConfig | None = None,
) -> dict[str, float]:
    """Largest ``kp`` (``which="kp"``, ``kd`` fixed) or ``kd`` keeping the loop stable.

    Returns ``gm_db`` (gain margin of the loop seen by that gain alone, margin engine),
    ``limit_from_gm = gain * 10^(gm_db / 20)`` and ``limit_schur_cohn`` (bisection, exact
    Schur-Cohn test of the closed-loop polynomial, 1e-9 relative).

    Examples
    --------
    >>> pl = validation_plants(__import__("toolkit").load_robot("solo12"))["KFE"]
    >>> r = predicted_limit(pl, (3.0, 0.0, 0.3), "kp")
    >>> bool(abs(r["limit_from_gm"] / r["limit_schur_cohn"] - 1) < 1e-6)
    True
    """
    config = config or PIDConfig(dt=plant.dt)
    kp, ki, kd = (float(g) for g in gains)
    if ki != 0:
        raise ToolkitInputError("predicted_limit needs ki = 0")
    base, p_part, d_part = _loop_parts(plant, integrator, substeps, config)
    if which == "kp":
        gain, num, den = kp, p_part, polyadd(base, kd * d_part)
    elif which == "kd":
        gain, num, den = kd, d_part, polyadd(base, kp * p_part)
    else:
        raise ToolkitInputError(f"which must be 'kp' or 'kd', got {which!r}")
    if gain <= 0:
        raise ToolkitInputError(f"the {which} raised must start > 0, got {gain}")
    m = margins(TransferFunctionLoops(gain * num, den, config.dt))
    gm = float(m.gain_margin_db)

    def stable(g: float) -> bool:
        return bool(is_stable(polyadd(den, g * num), config.dt))

    if not stable(gain):
        raise ToolkitInputError(f"the loop is unstable at {which} = {gain}")
    lo, hi = gain, 2.0 * gain
    while stable(hi):
        lo, hi = hi, 2.0 * hi
        if hi > 1e6 * gain:
            return {"gm_db": gm, "limit_from_gm": math.inf, "limit_schur_cohn": math.inf}
    while hi / lo - 1 > 1e-10:
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    limit_gm = gain * 10 ** (gm / 20) if math.isfinite(gm) and gm > 0 else math.nan
    return {"gm_db": gm, "limit_from_gm": limit_gm, "limit_schur_cohn": math.sqrt(lo * hi)}


def predicted_step(
    plant: JointPlant,
    gains: tuple[float, float, float],
    step: float,
    n: int,
    *,
    integrator: str = "zoh",
    substeps: int = 1,
    config: PIDConfig | None = None,
) -> np.ndarray:
    """Linear closed-loop response of the sampled angle to a reference step, ``n`` samples.

    Examples
    --------
    >>> pl = JointPlant("g", "j", "op", 1e-3, 0.0, 0.1, 0.0, 1e-3)   # J, k, b
    >>> y = predicted_step(pl, (3.0, 0.0, 0.3), 0.05, 3000)
    >>> round(float(y[-1]), 4), float(y[1])   # type 1: no offset; the delay holds y[1] at 0
    (0.05, 0.0)
    """
    config = config or PIDConfig(dt=plant.dt)
    num, den = plant_polynomials(plant, integrator, substeps)
    # The law's reference path (toolkit.pid_ss), as for the certificate's torque check.
    angle, _ = reference_step(np.asarray(gains, dtype=float), num, den, config, n, float(step))
    return angle[0, 0]


def step_metrics(y: np.ndarray, dt: float, final: float | None = None) -> dict[str, float]:
    """Overshoot (% of the final value) and 10-90% rise time (s, interpolated) of a step.

    Examples
    --------
    >>> m = step_metrics(np.array([0.0, 0.5, 1.0, 1.2, 1.0, 1.0]), 1.0, final=1.0)
    >>> round(m["overshoot_pct"], 6), round(m["rise_time_s"], 6)
    (20.0, 1.6)
    """
    y = np.asarray(y, dtype=float)
    yf = float(np.mean(y[-max(1, len(y) // 10) :])) if final is None else float(final)

    def crossing(level: float) -> float:
        k = int(np.argmax(y >= level * yf)) if yf > 0 else 0
        if k == 0:
            return 0.0
        y0, y1 = y[k - 1], y[k]
        return float((k - 1 + (level * yf - y0) / (y1 - y0)) * dt)

    return {
        "overshoot_pct": max(0.0, (float(y.max()) - yf) / abs(yf) * 100.0),
        "rise_time_s": crossing(0.9) - crossing(0.1),
        "final": yf,
    }


def oscillates(
    y: np.ndarray, dt: float, window_s: float, saturated: bool = False
) -> tuple[bool, float]:
    """The objective oscillation test of the module docstring: ``(oscillates, sigma)``.

    ``sigma`` (1/s) is the growth rate of the RMS of the second difference between the early
    window ``[W, 2W]`` and the late window ``[T - W, T]``.

    Examples
    --------
    >>> t = np.arange(400) * 1e-3
    >>> oscillates(np.exp(-5 * t) * np.sin(900 * t), 1e-3, 0.1)[0]
    False
    >>> oscillates(np.exp(+1 * t) * np.sin(900 * t), 1e-3, 0.1)[0]
    True
    """
    y = np.asarray(y, dtype=float)
    w = round(window_s / dt)
    d2 = np.diff(y, 2)
    early = float(np.sqrt(np.mean(d2[w : 2 * w] ** 2)))
    late = float(np.sqrt(np.mean(d2[-w:] ** 2)))
    if not math.isfinite(late) or early == 0:
        return True, math.inf
    sigma = math.log(max(late, 1e-300) / early) / ((len(d2) - w - w) * dt) if late else -math.inf
    return bool(saturated or sigma >= 0.0), sigma
