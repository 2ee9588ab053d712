"""Linearised joint plants: per joint group, a family over operating points.

Each joint is modelled about an operating point as ``J qdd + b qd + k q = tau``:

* ``J`` is the effective inertia seen by the joint when a torque is applied at it alone,
  ``1 / [M_c^-1]_ii``, where ``M_c^-1`` is the contact-constrained inverse inertia of the
  floating-base model (rotor inertia ``N^2 J_rotor`` on every actuated joint as armature).
  With feet in contact this is the constrained dynamics, not a guess. The ``swing_locked``
  point adds the other extreme for a leg in the air, ``M_ii + N^2 J_rotor`` (every other joint
  held rigidly by its own loop). The true value lies between the two.
* ``k`` is the gravity stiffness: the derivative of the static joint torque with respect to the
  joint angle. In the air that is ``dg_i / dq_i``; with feet in contact it is the derivative of
  ``g(q) - J_c(q)^T lambda`` with the equilibrium contact forces ``lambda`` held fixed.
* ``b`` is the actuator's viscous friction at the joint.

Operating points: ``swing`` (this leg in the air, the others on the ground), ``swing_locked``,
``stance`` (four feet down), samples along the trot (each joint in the contact state the gait
gives it), and base payload variants of the stance and gait points. Plants are discretised by
ZOH at the control period; the one-sample computation delay and the derivative filter live in
the PID law (:mod:`toolkit.pid`), which assembles the loop.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
from collections.abc import Iterator, Mapping
from dataclasses import dataclass

import control
import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike
from scipy.signal import cont2discrete

from toolkit.errors import ToolkitInputError
from toolkit.gait import TrotConfig, TrotGait
from toolkit.robots import Robot

__all__ = [
    "PHASES",
    "PLANT_RTOL",
    "JointPlant",
    "LinearizationConfig",
    "PlantFamilies",
    "PlantFamily",
    "constrained_inverse_inertia",
    "joint_plant_arrays",
    "linearize",
    "same_plant_parameters",
    "static_joint_torque",
    "zoh_joint_plant",
]

#: Gait phases of a joint: its foot on the ground (``in_contact``) or in the air.
PHASES = ("stance", "swing")

#: Relative tolerance to which plant parameters are compared with those a file records:
#: builds of Pinocchio and BLAS differ in the last bits (pin 4.1 moved a Go1 stiffness by
#: 4e-12 relative, across a digit of :meth:`PlantFamilies.hash`); a model change is far larger.
PLANT_RTOL = 1e-9


@dataclass(frozen=True)
class LinearizationConfig:
    """Which operating points the plant family covers.

    Parameters
    ----------
    gait_samples : int
        Number of configurations sampled evenly along one trot period.
    payload_fractions : tuple of float
        Extra base mass as a fraction of the body mass (0 is always included).
    include_locked_swing : bool
        Add the ``swing_locked`` inertia bound.
    stance_stiffness : {"dead_load", "gravity"}
        ``"dead_load"`` (default) includes the geometric stiffness of the body weight carried
        by a stance foot, ``d(-J_c^T lambda)/dq`` with ``lambda`` fixed: about ``-F l`` for a
        leg of length ``l`` carrying ``F``, an inverted-pendulum (destabilising) term and the
        conservative choice. ``"gravity"`` keeps only the robot's own ``dg_i / dq_i``.
    trot : TrotConfig or None
        The gait sampled; ``None`` (default): the robot's (:meth:`TrotConfig.for_robot`),
        filled in by :func:`linearize` in the config the families keep.

    Examples
    --------
    >>> LinearizationConfig().payload_fractions
    (0.25, 0.5)
    """

    gait_samples: int = 8
    payload_fractions: tuple[float, ...] = (0.25, 0.5)
    include_locked_swing: bool = True
    stance_stiffness: str = "dead_load"
    trot: TrotConfig | None = None

    def __post_init__(self) -> None:
        if self.stance_stiffness not in ("dead_load", "gravity"):
            raise ToolkitInputError(
                f"stance_stiffness must be 'dead_load' or 'gravity', got {self.stance_stiffness!r}"
            )
        if int(self.gait_samples) != self.gait_samples or self.gait_samples < 0:
            raise ToolkitInputError(
                f"gait_samples must be an integer >= 0, got {self.gait_samples}"
            )
        for f in self.payload_fractions:
            if not (0 < f <= 2):
                raise ToolkitInputError(f"payload fraction must lie in (0, 2], got {f}")


@dataclass(frozen=True)
class JointPlant:
    """One joint's linear model at one operating point: ``1 / (J s^2 + b s + k)``.

    Examples
    --------
    >>> p = JointPlant("KFE", "FL_KFE", "swing", inertia=9e-4, stiffness=0.05, damping=2e-3,
    ...                rotor_inertia=3.6e-4, dt=0.001)
    >>> p.continuous_tf().den[0][0].round(4).tolist()
    [0.0009, 0.002, 0.05]
    """

    group: str
    joint: str
    operating_point: str
    inertia: float
    stiffness: float
    damping: float
    rotor_inertia: float
    dt: float
    in_contact: bool = False
    payload: float = 0.0

    def continuous_tf(self) -> control.TransferFunction:
        """Torque to angle, continuous time."""
        return control.tf([1.0], [self.inertia, self.damping, self.stiffness])

    def discrete_tf(self) -> control.TransferFunction:
        """Torque to sampled angle under a zero-order hold at ``dt`` (no delay: see the PID)."""
        num, den = zoh_joint_plant(self.inertia, self.damping, self.stiffness, self.dt)
        return control.tf(np.trim_zeros(num, "f"), den, self.dt)

    def to_record(self) -> dict[str, object]:
        """A JSON-ready dict; ``inertia`` includes the reflected rotor inertia."""
        return {
            "group": self.group,
            "joint": self.joint,
            "operating_point": self.operating_point,
            "inertia": self.inertia,
            "stiffness": self.stiffness,
            "damping": self.damping,
            "rotor_inertia": self.rotor_inertia,
            "in_contact": self.in_contact,
            "payload": self.payload,
        }


@dataclass(frozen=True)
class PlantFamily:
    """The plants of one joint group over all operating points.

    Examples
    --------
    >>> fam = PlantFamily("KFE", (JointPlant("KFE", "j", "swing", 1e-3, 0.0, 1e-3, 3.6e-4,
    ...                                      0.001),), dt=0.001)
    >>> fam.inertia.tolist(), len(fam)
    ([0.001], 1)
    """

    group: str
    plants: tuple[JointPlant, ...]
    dt: float

    def __len__(self) -> int:
        return len(self.plants)

    def __iter__(self) -> Iterator[JointPlant]:
        return iter(self.plants)

    @property
    def inertia(self) -> np.ndarray:
        """Effective inertias (M,), rotor included."""
        return np.array([p.inertia for p in self.plants])

    @property
    def stiffness(self) -> np.ndarray:
        """Gravity stiffnesses (M,)."""
        return np.array([p.stiffness for p in self.plants])

    @property
    def damping(self) -> np.ndarray:
        """Viscous damping (M,)."""
        return np.array([p.damping for p in self.plants])

    @property
    def labels(self) -> tuple[str, ...]:
        """``joint@operating_point`` for each plant."""
        return tuple(f"{p.joint}@{p.operating_point}" for p in self.plants)

    def phase(self, name: str) -> PlantFamily:
        """The plants of one gait phase: ``"stance"`` (foot in contact) or ``"swing"``.

        A scheduled gain set certifies one box per phase against these sub-families.

        >>> fam = PlantFamily("KFE", (JointPlant("KFE", "j", "swing", 1e-3, 0.0, 1e-3, 3.6e-4,
        ...                                      0.001),), dt=0.001)
        >>> len(fam.phase("swing")), len(fam.phase("stance"))
        (1, 0)
        """
        if name not in PHASES:
            raise ToolkitInputError(f"phase must be one of {', '.join(PHASES)}, got {name!r}")
        stance = name == "stance"
        return PlantFamily(
            self.group, tuple(p for p in self.plants if p.in_contact == stance), self.dt
        )


class PlantFamilies(Mapping[str, PlantFamily]):
    """Plant families of a robot, keyed by joint group, with a content hash.

    Examples
    --------
    >>> from toolkit.robots import load_robot
    >>> fams = linearize(load_robot("solo12"), LinearizationConfig(gait_samples=2,
    ...                  payload_fractions=()))
    >>> list(fams)
    ['HAA', 'HFE', 'KFE']
    >>> len(fams.hash())
    64
    """

    def __init__(self, robot: str, families: dict[str, PlantFamily], config: LinearizationConfig):
        self.robot = robot
        self._families = dict(families)
        self.config = config

    def __getitem__(self, group: str) -> PlantFamily:
        try:
            return self._families[group]
        except KeyError:
            known = ", ".join(self._families)
            raise ToolkitInputError(f"unknown group {group!r}; groups: {known}") from None

    def __iter__(self) -> Iterator[str]:
        return iter(self._families)

    def __len__(self) -> int:
        return len(self._families)

    @property
    def trot(self) -> TrotConfig:
        """The trot the gait points were sampled from (:func:`linearize` records it).

        >>> from toolkit.robots import load_robot
        >>> fams = linearize(load_robot("go1"), LinearizationConfig(gait_samples=0,
        ...                  payload_fractions=()))
        >>> fams.trot.period, fams.trot.pairs
        (0.52, (('FL', 'RR'), ('FR', 'RL')))
        """
        return self.config.trot or TrotConfig()

    def to_records(self) -> list[dict[str, object]]:
        """Every plant of every group as a JSON-ready dict."""
        return [p.to_record() for fam in self._families.values() for p in fam]

    def hash(self) -> str:
        """SHA-256 of the plant parameters (rounded to 9 significant digits).

        A fingerprint: a value next to a rounding boundary may change it across builds of
        Pinocchio, so a file that records its plants is compared with
        :func:`same_plant_parameters` instead where the hash differs."""
        rows = [
            [p.group, p.joint, p.operating_point]
            + [f"{x:.9g}" for x in (p.inertia, p.stiffness, p.damping, p.dt)]
            for fam in self._families.values()
            for p in fam
        ]
        return hashlib.sha256(json.dumps([self.robot, rows]).encode()).hexdigest()


def same_plant_parameters(recorded: ArrayLike, current: ArrayLike) -> bool:
    """Whether plant parameters a file recorded are the robot's now, to :data:`PLANT_RTOL`
    (each value relative to itself; an absolute 1e-12 floor for those that are zero).

    Examples
    --------
    >>> same_plant_parameters([0.04834267857, -19.800761950073], [0.04834267857, -19.80076194999])
    True
    >>> same_plant_parameters([0.0483426785730], [0.0483427])
    False
    """
    a, b = np.asarray(recorded, dtype=float), np.asarray(current, dtype=float)
    return a.shape == b.shape and bool(np.allclose(a, b, rtol=PLANT_RTOL, atol=1e-12))


def linearize(robot: Robot, config: LinearizationConfig | None = None) -> PlantFamilies:
    """Build the plant family of every joint group of ``robot``.

    Parameters
    ----------
    robot : Robot
        From :func:`toolkit.robots.load_robot`.
    config : LinearizationConfig, optional
        Operating points to cover.

    Returns
    -------
    PlantFamilies
        Group name -> :class:`PlantFamily`.

    Examples
    --------
    >>> from toolkit.robots import load_robot
    >>> fams = linearize(load_robot("solo12"))
    >>> bool(fams["KFE"].inertia.min() > 3.6e-4)   # rotor inertia is always included
    True
    """
    config = config or LinearizationConfig()
    gait = TrotGait(robot, config.trot)
    # The families keep the trot actually sampled (the robot's when none was given).
    config = dataclasses.replace(config, trot=gait.config)
    trot = gait.config
    q_stand = gait.nominal_configuration
    n_legs = len(robot.legs)
    points: list[tuple[str, Robot, np.ndarray, np.ndarray, float]] = []
    for leg_index in range(n_legs):
        contacts = np.ones(n_legs, dtype=bool)
        contacts[leg_index] = False
        points.append((f"swing:{robot.legs[leg_index]}", robot, q_stand, contacts, 0.0))
    variants = [(0.0, robot)] + [(f, robot.with_payload(f)) for f in config.payload_fractions]
    for payload, variant in variants:
        tag = "" if payload == 0 else f"+{round(payload * 100)}%"
        points.append((f"stance{tag}", variant, q_stand, np.ones(n_legs, dtype=bool), payload))
        for k in range(config.gait_samples):
            t = k * trot.period / config.gait_samples
            points.append(
                (f"gait{k}{tag}", variant, gait.configuration(t), gait.contacts(t), payload)
            )

    plants: dict[str, list[JointPlant]] = {g: [] for g in robot.group_names}
    for name, variant, q, contacts, payload in points:
        inertia, stiffness = _joint_parameters(variant, q, contacts, config.stance_stiffness)
        # Mass matrix of the point once, for the locked-joint (swing_locked) inertia bound.
        m = pin.crba(robot.model, robot.data(), q)
        swing_leg = name.split(":")[1] if name.startswith("swing:") else None
        for j, joint in enumerate(robot.joint_names):
            leg = robot.leg_of(j)
            if swing_leg is not None and leg != swing_leg:
                continue  # the swing point describes the leg in the air only
            act = robot.actuator_of(j)
            group = robot.group_of(j)
            in_contact = bool(contacts[robot.legs.index(leg)])
            op = "swing" if swing_leg else name
            plants[group].append(
                JointPlant(
                    group,
                    joint,
                    op,
                    float(inertia[j]),
                    float(stiffness[j]),
                    act.viscous_friction,
                    act.reflected_inertia,
                    robot.control_period,
                    in_contact,
                    payload,
                )
            )
            if swing_leg and config.include_locked_swing:
                v = robot.v_index(j)
                plants[group].append(
                    JointPlant(
                        group,
                        joint,
                        "swing_locked",
                        float(m[v, v]) + act.reflected_inertia,
                        float(stiffness[j]),
                        act.viscous_friction,
                        act.reflected_inertia,
                        robot.control_period,
                        False,
                        payload,
                    )
                )
    families = {g: PlantFamily(g, tuple(ps), robot.control_period) for g, ps in plants.items()}
    return PlantFamilies(robot.name, families, config)


def constrained_inverse_inertia(robot: Robot, q: np.ndarray, contacts: np.ndarray) -> np.ndarray:
    """Inverse inertia (nv, nv) of the floating base under point contacts of the given feet.

    ``M_c^-1 = M^-1 - M^-1 J^T (J M^-1 J^T)^+ J M^-1`` with ``M`` including the rotor
    armature and ``J`` the stacked translational Jacobians of the feet in contact.

    Examples
    --------
    >>> from toolkit.robots import load_robot
    >>> r = load_robot("solo12")
    >>> minv = constrained_inverse_inertia(r, r.q_standing, np.zeros(4, dtype=bool))
    >>> minv.shape
    (18, 18)
    """
    model, data = robot.model, robot.data()
    m = pin.crba(model, data, q)
    m = 0.5 * (m + m.T) + np.diag(robot.armature())
    minv = np.linalg.inv(m)
    jc = _contact_jacobian(robot, data, q, contacts)
    if jc.shape[0] == 0:
        return minv
    a = jc @ minv
    return minv - a.T @ np.linalg.pinv(a @ jc.T, rcond=1e-10) @ a


def static_joint_torque(
    robot: Robot, q: np.ndarray, contacts: np.ndarray, forces: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Joint torques holding the robot still at ``q``, and the contact forces used.

    The contact forces are the minimum-norm solution of the base's static balance
    ``g_base(q) = J_c,base^T lambda``; pass ``forces`` to hold them fixed.

    Returns
    -------
    tau : ndarray, shape (nv,)
        ``g(q) - J_c^T lambda`` (zero on the base rows at equilibrium).
    forces : ndarray, shape (3 n_contacts,)

    Examples
    --------
    >>> from toolkit.robots import load_robot
    >>> r = load_robot("solo12")
    >>> tau, f = static_joint_torque(r, r.q_standing, np.ones(4, dtype=bool))
    >>> round(float(f[2::3].sum() / 9.81), 2)   # the feet carry the whole mass
    2.5
    """
    data = robot.data()
    g = pin.computeGeneralizedGravity(robot.model, data, q)
    jc = _contact_jacobian(robot, data, q, contacts)
    if jc.shape[0] == 0:
        return g, np.zeros(0)
    if forces is None:
        forces = np.linalg.lstsq(jc[:, :6].T, g[:6], rcond=None)[0]
    return g - jc.T @ forces, forces


def zoh_joint_plant(
    inertia: float, damping: float, stiffness: float, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """ZOH discretisation of ``1 / (J s^2 + b s + k)``: ``(num (3,), den (3,))`` in ``z``.

    Examples
    --------
    >>> num, den = zoh_joint_plant(1.0, 0.0, 0.0, 0.1)   # double integrator
    >>> np.round(num, 4).tolist(), np.round(den, 4).tolist()
    ([0.0, 0.005, 0.005], [1.0, -2.0, 1.0])
    """
    num, den, _ = cont2discrete(([1.0], [inertia, damping, stiffness]), dt, method="zoh")
    num = np.atleast_1d(np.squeeze(num))
    num = np.concatenate([np.zeros(3 - num.size), num])
    return num, np.asarray(den, dtype=float)


def joint_plant_arrays(family: PlantFamily) -> tuple[np.ndarray, np.ndarray]:
    """Stacked ZOH polynomials of a family: ``num (M, 3)``, ``den (M, 3)``.

    Examples
    --------
    >>> fam = PlantFamily("g", (JointPlant("g", "j", "op", 1.0, 0.0, 0.0, 0.0, 0.1),), 0.1)
    >>> joint_plant_arrays(fam)[1].tolist()
    [[1.0, -2.0, 1.0]]
    """
    return _joint_plant_arrays(family)


@functools.lru_cache(maxsize=64)
def _joint_plant_arrays(family: PlantFamily) -> tuple[np.ndarray, np.ndarray]:
    # Cached: the margin engine asks for the same family's polynomials on every call, and the
    # ZOH of ~100 plants costs far more than the margins of a few candidates.
    pairs = [zoh_joint_plant(p.inertia, p.damping, p.stiffness, family.dt) for p in family]
    num, den = np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])
    num.setflags(write=False)
    den.setflags(write=False)
    return num, den


def _contact_jacobian(
    robot: Robot, data: pin.Data, q: np.ndarray, contacts: np.ndarray
) -> np.ndarray:
    model = robot.model
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    rows = [
        pin.getFrameJacobian(model, data, model.getFrameId(frame), pin.LOCAL_WORLD_ALIGNED)[:3]
        for frame, down in zip(robot.foot_frames, contacts, strict=True)
        if down
    ]
    return np.vstack(rows) if rows else np.zeros((0, model.nv))


def _joint_parameters(
    robot: Robot, q: np.ndarray, contacts: np.ndarray, stance_stiffness: str
) -> tuple[np.ndarray, np.ndarray]:
    """Effective inertia and gravity stiffness of every actuated joint at one point."""
    minv = constrained_inverse_inertia(robot, q, contacts)
    _, forces = static_joint_torque(robot, q, contacts)
    if stance_stiffness == "gravity":
        forces = np.zeros_like(forces)
    n = len(robot.joint_names)
    inertia = np.empty(n)
    stiffness = np.empty(n)
    h = 1e-6
    for j in range(n):
        v = robot.v_index(j)
        inertia[j] = 1.0 / minv[v, v]
        dq = np.zeros(robot.model.nv)
        dq[v] = h
        tau_p, _ = static_joint_torque(robot, pin.integrate(robot.model, q, dq), contacts, forces)
        tau_m, _ = static_joint_torque(robot, pin.integrate(robot.model, q, -dq), contacts, forces)
        stiffness[j] = (tau_p[v] - tau_m[v]) / (2 * h)
    return inertia, stiffness
