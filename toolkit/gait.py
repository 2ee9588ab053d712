"""Trot gait reference: foot trajectories turned into joint references by Pinocchio IK.

The gait is a diagonal-pair trot (for Solo12 FL+HR, then FR+HL; the pairs, period, speed and
step height are the robot's ``[gait]`` table in ``robots.toml``) in the base frame. A stance
foot slides backwards at the walking speed; a swing foot returns on a cycloid that lifts it by
the step height. Joint references come from per-leg damped Newton inverse kinematics on the
robot's own Pinocchio model, tabulated once over a period at the control rate, so that a
lookup costs an interpolation. The same reference feeds the linearised plants (gait-cycle
operating points) and the PyBullet simulation.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pinocchio as pin

from toolkit.errors import ToolkitInputError
from toolkit.robots import Robot

__all__ = ["TrotConfig", "TrotGait", "solve_leg_ik"]


@dataclass(frozen=True)
class TrotConfig:
    """Parameters of the trot (defaults: Solo12's, the gait that trotted in the energy
    prototype; :meth:`for_robot` gives a robot's own from ``robots.toml``).

    Parameters
    ----------
    period : float
        Gait period in s (one swing of each diagonal pair).
    duty : float
        Fraction of the period a foot is on the ground, in (0, 1).
    speed : float
        Forward speed in m/s.
    step_height : float
        Swing-foot lift in m.
    body_height : float or None
        Base height above the feet in m; ``None`` keeps the standing configuration's.
    pairs : tuple of tuple of str or None
        The two diagonal pairs, by leg name; the first pair swings first. ``None``: the
        robot's ``trot_pairs`` (filled in by :class:`TrotGait`).

    Examples
    --------
    >>> TrotConfig().stride_length
    0.05625
    >>> from toolkit.robots import load_robot
    >>> TrotConfig.for_robot(load_robot("go1")).period
    0.52
    """

    period: float = 0.45
    duty: float = 0.5
    speed: float = 0.25
    step_height: float = 0.045
    body_height: float | None = None
    pairs: tuple[tuple[str, ...], ...] | None = None

    def __post_init__(self) -> None:
        checks = {
            "period": self.period > 0,
            "duty": 0 < self.duty < 1,
            "speed": self.speed >= 0,
            "step_height": self.step_height >= 0,
        }
        for name, ok in checks.items():
            value = getattr(self, name)
            if not (math.isfinite(value) and ok):
                raise ToolkitInputError(f"trot {name} out of range: {value}")
        if self.body_height is not None and not (0 < self.body_height < 2):
            raise ToolkitInputError(f"trot body_height out of range: {self.body_height}")

    @classmethod
    def for_robot(cls, robot: Robot) -> TrotConfig:
        """The robot's own trot: its ``robots.toml`` ``[gait]`` table."""
        g = robot.gait
        return cls(
            period=g.period, duty=g.duty, speed=g.speed, step_height=g.step_height,
            pairs=g.trot_pairs,
        )  # fmt: skip

    @property
    def stride_length(self) -> float:
        """Distance a stance foot slides in the base frame per stance phase, m."""
        return self.speed * self.duty * self.period


def solve_leg_ik(
    robot: Robot,
    q: np.ndarray,
    targets: dict[str, np.ndarray],
    *,
    iterations: int = 50,
    tolerance: float = 1e-9,
    damping: float = 1e-8,
) -> np.ndarray:
    """Joint configuration placing each foot at a target position in the world frame.

    Parameters
    ----------
    robot : Robot
        The robot; only the legs named in ``targets`` move.
    q : ndarray, shape (nq,)
        Start configuration (base pose included, kept fixed).
    targets : dict
        Leg name -> desired foot position (3,) in the world frame.
    iterations, tolerance, damping : optional
        Damped Newton settings.

    Returns
    -------
    ndarray, shape (nq,)

    Raises
    ------
    ToolkitInputError
        When a target is out of reach (residual above 1 mm).

    Examples
    --------
    >>> from toolkit.robots import load_robot
    >>> robot = load_robot("solo12")
    >>> q = robot.q_standing.copy()
    >>> pin.framesForwardKinematics(robot.model, data := robot.data(), q)
    >>> foot = data.oMf[robot.model.getFrameId(robot.foot_frames[0])].translation.copy()
    >>> q2 = solve_leg_ik(robot, q, {"FL": foot + [0.01, 0, 0.01]})
    >>> bool(np.abs(q2 - q).max() > 0)
    True
    """
    legs = _LegChains(robot)
    return legs.solve(robot.data(), q, targets, iterations, tolerance, damping)


class _LegChains:
    """Per leg: the foot frame and the leg joints' ``q`` and ``v`` indices, looked up once
    (a gait's IK table solves every leg at every sample, thousands of Newton iterations)."""

    def __init__(self, robot: Robot) -> None:
        self.model = model = robot.model
        n = len(robot.joint_names)
        self.chains: dict[str, tuple[int, list[int], list[int]]] = {}
        for leg_idx, leg in enumerate(robot.legs):
            joints = [j for j in range(n) if robot.leg_of(j) == leg]
            self.chains[leg] = (
                model.getFrameId(robot.foot_frames[leg_idx]),
                [robot.q_index(j) for j in joints],
                [robot.v_index(j) for j in joints],
            )

    def solve(
        self,
        data: pin.Data,
        q: np.ndarray,
        targets: dict[str, np.ndarray],
        iterations: int,
        tolerance: float,
        damping: float,
    ) -> np.ndarray:
        """:func:`solve_leg_ik` on ``data`` (every quantity read is recomputed from ``q``
        first, so a reused ``data`` gives the same floats as a fresh one)."""
        model = self.model
        q = np.array(q, dtype=float)
        for leg, target in targets.items():
            frame, qi, vi = self.chains[leg]
            ridge = damping * np.eye(len(vi))
            err = np.inf
            for _ in range(iterations):
                pin.framesForwardKinematics(model, data, q)
                err_vec = np.asarray(target) - data.oMf[frame].translation
                # What np.linalg.norm computes for a real vector, without its wrapper.
                err = math.sqrt(err_vec.dot(err_vec))
                if err < tolerance:
                    break
                jac = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL_WORLD_ALIGNED)
                jac = jac[:3, vi]
                step = np.linalg.solve(jac.T @ jac + ridge, jac.T @ err_vec)
                q[qi] += step
            if err > 1e-3:
                raise ToolkitInputError(
                    f"foot target for leg {leg} out of reach (residual {err:.4f} m)"
                )
        return q


class TrotGait:
    """A tabulated trot reference for one robot.

    Parameters
    ----------
    robot : Robot
        The robot whose standing configuration and feet define the nominal stance.
    config : TrotConfig or None
        Gait parameters; default the robot's (:meth:`TrotConfig.for_robot`). Pairs left
        ``None`` are the robot's.
    samples_per_period : int or None
        Resolution of the IK table; default one sample per control period.

    Examples
    --------
    >>> from toolkit.robots import load_robot
    >>> gait = TrotGait(load_robot("solo12"))
    >>> gait.contacts(0.0).tolist()
    [False, True, True, False]
    >>> gait.joint_reference(0.1).shape
    (12,)
    """

    def __init__(
        self, robot: Robot, config: TrotConfig | None = None, samples_per_period: int | None = None
    ) -> None:
        self.robot = robot
        config = config or TrotConfig.for_robot(robot)
        if config.pairs is None:
            config = dataclasses.replace(config, pairs=robot.gait.trot_pairs)
        self.config = config
        self.pairs: tuple[tuple[str, ...], ...] = config.pairs or ()
        for pair in self.pairs:
            for leg in pair:
                if leg not in robot.legs:
                    raise ToolkitInputError(
                        f"trot pair names unknown leg {leg!r}; legs: {robot.legs}"
                    )
        n = samples_per_period or max(8, round(self.config.period / robot.control_period))
        self.samples_per_period = int(n)
        self._pair_of = {leg: i for i, pair in enumerate(self.pairs) for leg in pair}

    @cached_property
    def nominal_configuration(self) -> np.ndarray:
        """Standing configuration with the base at the origin, level, at the body height."""
        q = np.array(self.robot.q_standing, dtype=float)
        q[:2] = 0.0
        q[3:7] = [0, 0, 0, 1]
        if self.config.body_height is not None:
            q[2] = self.config.body_height
        return q

    @cached_property
    def nominal_feet(self) -> np.ndarray:
        """Foot positions (legs, 3) under the standing configuration, world = base-aligned."""
        model, data = self.robot.model, self.robot.data()
        q = np.array(self.robot.q_standing, dtype=float)
        q[:2], q[3:7] = 0.0, [0, 0, 0, 1]
        pin.framesForwardKinematics(model, data, q)
        feet = np.array([data.oMf[model.getFrameId(f)].translation for f in self.robot.foot_frames])
        feet[:, 2] = feet[:, 2].min()  # all feet on the same ground plane
        return feet

    def phase(self, t: float) -> float:
        """Gait phase in [0, 1) at time ``t``."""
        return (t / self.config.period) % 1.0

    def contacts(self, t: float) -> np.ndarray:
        """Boolean contact state per leg at time ``t``."""
        return np.array([self._leg_phase(leg, t)[0] for leg in self.robot.legs])

    def _leg_phase(self, leg: str, t: float) -> tuple[bool, float]:
        """(in stance, progress in [0, 1) through the current stance or swing)."""
        cfg = self.config
        swing_frac = 1.0 - cfg.duty
        offset = self._pair_of.get(leg, 0) * 0.5
        p = (self.phase(t) - offset) % 1.0
        if p < swing_frac:
            return False, p / swing_frac
        return True, (p - swing_frac) / cfg.duty

    def foot_targets(self, t: float) -> np.ndarray:
        """Foot positions (legs, 3) in the base-aligned frame at time ``t``."""
        cfg = self.config
        half = 0.5 * cfg.stride_length
        feet = self.nominal_feet.copy()
        for i, leg in enumerate(self.robot.legs):
            stance, s = self._leg_phase(leg, t)
            if stance:
                feet[i, 0] += half - 2 * half * s
            else:
                # Cycloid: zero velocity at lift-off and touch-down.
                c = s - math.sin(2 * math.pi * s) / (2 * math.pi)
                feet[i, 0] += -half + 2 * half * c
                feet[i, 2] += cfg.step_height * 0.5 * (1 - math.cos(2 * math.pi * s))
        return feet

    @cached_property
    def _table(self) -> np.ndarray:
        n = self.samples_per_period
        q = self.nominal_configuration.copy()
        joint_q = [self.robot.q_index(j) for j in range(len(self.robot.joint_names))]
        table = np.empty((n + 1, len(joint_q)))
        # solve_leg_ik's defaults, on one pin.Data and the legs' indices looked up once.
        legs, data = _LegChains(self.robot), self.robot.data()
        for k in range(n):
            t = k * self.config.period / n
            feet = self.foot_targets(t)
            q = legs.solve(data, q, dict(zip(self.robot.legs, feet, strict=True)), 50, 1e-9, 1e-8)
            table[k] = q[joint_q]
        table[n] = table[0]
        return table

    def configuration(self, t: float) -> np.ndarray:
        """Full configuration (nq,) at time ``t``: nominal base pose, legs from the table."""
        q = self.nominal_configuration.copy()
        q[self._joint_q] = self.joint_reference(t)
        return q

    @cached_property
    def _joint_q(self) -> list[int]:
        """The actuated joints' indices in ``q`` (looked up once: the feedforward tables read
        a configuration at every sample)."""
        return [self.robot.q_index(j) for j in range(len(self.robot.joint_names))]

    def joint_reference(self, t: float) -> np.ndarray:
        """Actuated-joint reference (12,) at time ``t``, linear interpolation of the table."""
        x = self.phase(t) * self.samples_per_period
        k = int(x)
        f = x - k
        return (1 - f) * self._table[k] + f * self._table[k + 1]

    def joint_reference_rate(self, t: float) -> np.ndarray:
        """Time derivative of the joint reference (12,) by a central difference of the table.

        ``(ref(t + h) - ref(t - h)) / 2h`` with ``h`` the table spacing equals the linear
        interpolation of the nodes' central differences, so those are tabulated once.
        """
        x = self.phase(t) * self.samples_per_period
        k = int(x)
        f = x - k
        return (1 - f) * self._rate_table[k] + f * self._rate_table[k + 1]

    def joint_references(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`joint_reference` and :meth:`joint_reference_rate` at many times at once.

        The same arithmetic element by element (so the same floats), vectorised: a block of
        control steps looks its references up once instead of twice per step.

        Parameters
        ----------
        times : ndarray, shape (m,)
            Times, s (non-negative).

        Returns
        -------
        reference, rate : ndarray, shape (m, 12)

        Examples
        --------
        >>> from toolkit.robots import load_robot
        >>> gait = TrotGait(load_robot("solo12"))
        >>> ref, rate = gait.joint_references(np.array([0.0, 0.1234]))
        >>> bool((ref[1] == gait.joint_reference(0.1234)).all()), rate.shape
        (True, (2, 12))
        """
        x = (np.asarray(times, dtype=float) / self.config.period) % 1.0 * self.samples_per_period
        k = x.astype(np.intp)  # int() of each: x >= 0
        f = (x - k)[:, None]
        g = 1 - f
        table, rates = self._table, self._rate_table
        return g * table[k] + f * table[k + 1], g * rates[k] + f * rates[k + 1]

    @cached_property
    def _rate_table(self) -> np.ndarray:
        n = self.samples_per_period
        h = self.config.period / n
        nodes = self._table[:n]  # periodic: node n is node 0
        rate = (np.roll(nodes, -1, axis=0) - np.roll(nodes, 1, axis=0)) / (2 * h)
        return np.vstack([rate, rate[:1]])
