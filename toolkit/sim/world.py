"""One PyBullet world holding one torque-controlled robot on a terrain.

:class:`SimWorld` owns a private PyBullet ``DIRECT`` client (so several worlds coexist in one
process), loads the robot's URDF in place with ``URDF_USE_INERTIA_FROM_FILE`` (so the link
inertias are the ones Pinocchio reads), maps the robot's ``joint_names`` to PyBullet joint
indices *by name*, switches the default velocity motors off and applies joint torques clipped
to :meth:`toolkit.robots.Robot.torque_limits`. ``fixed_base=True`` welds the base to the world
(``useFixedBase``), for tests of a leg in the air.

Integrator
----------
PyBullet integrates by semi-implicit (symplectic) Euler: ``v+ = v + dt a``, ``q+ = q + dt v+``.
Seen from a torque held over the step, that is *not* the zero-order-hold discretisation the
analysis uses (:func:`toolkit.plants.zoh_joint_plant`): ``q/tau = dt^2 z / (J (z - 1)^2)``
instead of ``dt^2 (z + 1) / (2 J (z - 1)^2)``, half a sample *less* phase lag, so a loop in
the simulator tolerates higher gains than the real, continuous robot (about +28% in Kd and
+50-60% in Kp at Solo12's stability limits, see :mod:`~toolkit.sim.validation`).
``substeps=n`` splits
every step into ``n`` PyBullet substeps with the torque held, which converges to the ZOH plant
(the residual lead is half a substep) at ``n`` times the cost.

Rotor inertia
-------------
PyBullet has no joint armature and the URDF carries none, yet the reflected rotor inertia
``N^2 J_r`` (3.645e-4 kg m^2 on Solo12) is as large as a lower leg's own inertia. Two methods
(``rotor_inertia=``):

``"gear"`` (default, also ``True``): **physical rotors**. The URDF is rewritten (once, to a
cached temporary file with absolute mesh paths) with one rotor link per actuated joint, of
inertia ``J_r`` about the joint axis (``J_r / 2`` across it, mass 1e-4 kg on the axis), hung
on the joint's *parent* link by a continuous joint coaxial with the actuated one, and tied to
it by a PyBullet ``JOINT_GEAR`` constraint ``q_rotor = N q`` (solved with the contacts; the
ratio holds to 1e-4). The joint-space inertia is then that of a real geared motor:
``N^2 J_r`` on the joint's diagonal, plus the physical couplings the armature model drops:
``N J_r`` between a joint and a parallel upstream joint (its rotor rides on the thigh), a few
``J_r`` on upstream diagonals. :meth:`SimWorld.joint_mass_matrix` returns it (the rotor dofs
eliminated); ``tests/sim/test_world.py`` checks it against Pinocchio with armature: diagonal
within 0.5%, HFE-KFE exactly ``N J_r``, other entries within ``J_r``. In the Kp 3 trot the
1 kHz knee chatter then sets in between Kd 0.7 and 0.8, where the analysis' plant family with
PyBullet's integrator puts it (0.77; ``"links"``: between 0.5 and 0.6, no rotors: below 0.5).
The rotor spin sense (``+N``) only flips
the sign of the ``N J_r`` coupling (2% of the free knee inertia). It costs speed: about
1.9k against 3.3k trot steps/s for ``"links"`` (2 loaded cores), which an RL setup may
prefer, accepting its free-leg error.

``"links"``: ``N^2 J_r`` added to link inertias with ``changeDynamics(localInertiaDiagonal=
...)``, chosen so that the mass-matrix **diagonal** equals Pinocchio's with armature (within
3e-4): each increment goes on the joint's child link along the principal axis of its inertial
frame closest to the joint axis (scaled by ``1 / (u . e)^2``), solving the unit-triangular
system ``D c = N^2 J_r`` of what each increment adds to ancestor joints with non-orthogonal
axes (for Solo12: ``N^2 J_r`` about ``y`` on the lower leg, seen by KFE and HFE, none on the
upper leg, ``N^2 J_r`` near ``x`` on the shoulder). A link inertia cannot act on one joint
alone, so the HFE-KFE off-diagonal gains ``+N^2 J_r`` (physically ``N J_r``): the knee seen
with the hip free, ``1 / [M^-1]_ii``, is 22% lighter than the armature model's, and its 1 kHz
chatter starts about 20% lower in Kd (:mod:`toolkit.sim.validation`, free-leg check). Exact with
the other joints held still.

Gyroscopic rotor torques are neglected by both the analysis and ``"links"``; ``"gear"`` has
them.

Positions and orientations are those of the URDF base *link* frame (the frame Pinocchio's
free-flyer uses), not PyBullet's base inertial frame; the two coincide for Solo12.

Examples
--------
>>> from toolkit.robots import load_robot
>>> with SimWorld(load_robot("solo12"), seed=0) as world:
...     world.reset(world.robot.q_standing)
...     q, qdot = world.joint_states()
>>> q.shape, bool(abs(q[1] - 0.8) < 1e-9)
((12,), True)
"""

from __future__ import annotations

__all__ = ["ROTOR_METHODS", "ROTOR_SUFFIX", "SimWorld", "rotor_urdf"]

import functools
import hashlib
import math
import operator
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np

from toolkit._io import atomic_write_text, silence_c_stdout
from toolkit._pybullet import bullet_client, p
from toolkit.errors import ToolkitInputError
from toolkit.robots import Robot
from toolkit.sim.terrain import Terrain, TerrainConfig, make_terrain

#: Coulomb friction coefficient of the ground and of every robot link.
FRICTION = 1.0

#: Rotor-inertia methods of :class:`SimWorld` (``rotor_inertia=``), the default first.
ROTOR_METHODS = ("gear", "links")

#: Name of the rotor joint added for joint ``J`` by :func:`rotor_urdf`: ``J + ROTOR_SUFFIX``.
ROTOR_SUFFIX = "_ROTOR_JOINT"

_ROTOR_MASS = 1e-4

_first, _second = operator.itemgetter(0), operator.itemgetter(1)


def rotor_urdf(robot: Robot) -> Path:
    """The robot's URDF with one geared rotor link per actuated joint (module docstring).

    Written once per URDF and actuator data to the temporary directory (atomically, so
    concurrent processes agree), with absolute mesh paths.

    Examples
    --------
    >>> from toolkit.robots import load_robot
    >>> text = rotor_urdf(load_robot("solo12")).read_text()
    >>> text.count(ROTOR_SUFFIX), "package://" in text
    (12, False)
    """
    source = Path(robot.urdf_path).read_text()
    rotors = [(n, robot.actuator_of(i).rotor_inertia) for i, n in enumerate(robot.joint_names)]
    key = hashlib.sha256(repr((source, str(robot.package_root), rotors)).encode()).hexdigest()
    path = Path(tempfile.gettempdir()) / f"sacpid-{robot.name}-rotors-{key[:16]}.urdf"
    if path.is_file():
        return path
    root = ET.fromstring(source)
    joints = {j.get("name"): j for j in root.findall("joint")}
    for name, inertia in rotors:
        joint = joints.get(name)
        if joint is None:
            raise ToolkitInputError(f"URDF of '{robot.name}' lacks joint {name!r}")
        axis_el = joint.find("axis")
        axis_text = axis_el.get("xyz", "1 0 0") if axis_el is not None else "1 0 0"
        u = np.array([float(x) for x in axis_text.split()])
        u /= np.linalg.norm(u)
        # A disc: J_r about its axis, J_r / 2 across it.
        ten = inertia * np.outer(u, u) + 0.5 * inertia * (np.eye(3) - np.outer(u, u))
        link = ET.SubElement(root, "link", name=f"{name}_ROTOR")
        inertial = ET.SubElement(link, "inertial")
        ET.SubElement(inertial, "origin", xyz="0 0 0", rpy="0 0 0")
        ET.SubElement(inertial, "mass", value=repr(_ROTOR_MASS))
        ET.SubElement(inertial, "inertia", **{  # type: ignore[arg-type]  # typeshed: attrib
            k: repr(float(ten[i, j]))
            for k, (i, j) in {"ixx": (0, 0), "ixy": (0, 1), "ixz": (0, 2), "iyy": (1, 1),
                              "iyz": (1, 2), "izz": (2, 2)}.items()
        })  # fmt: skip
        rj = ET.SubElement(root, "joint", name=f"{name}{ROTOR_SUFFIX}", type="continuous")
        # every URDF joint has a parent link
        ET.SubElement(rj, "parent", link=joint.find("parent").get("link"))  # type: ignore[union-attr,arg-type]
        ET.SubElement(rj, "child", link=f"{name}_ROTOR")
        ET.SubElement(rj, "axis", xyz=axis_text)
        origin = joint.find("origin")
        if origin is not None:
            ET.SubElement(rj, "origin", xyz=origin.get("xyz", "0 0 0"),
                          rpy=origin.get("rpy", "0 0 0"))  # fmt: skip
    text = ET.tostring(root, encoding="unicode").replace(
        "package://", str(robot.package_root).rstrip("/") + "/"
    )
    atomic_write_text(path, text)
    return path


class SimWorld:
    """A PyBullet world with one torque-controlled robot.

    Parameters
    ----------
    robot : Robot
        The robot to load (its URDF, joint names and torque limits).
    terrain : TerrainConfig or None
        Ground; ``None`` means flat (level 0).
    dt : float or None
        Physics time step, s; default ``robot.control_period`` (1 ms for Solo12).
    seed : int
        Seed of the terrain generator.
    clearance : float
        Gap left between the lowest robot point and the ground by :meth:`reset`, m.
    fixed_base : bool
        Weld the base to the world (PyBullet ``useFixedBase``); :meth:`reset` then places it
        at ``q[:7]`` as given (``on_ground`` is ignored).
    substeps : int
        PyBullet substeps per step (``numSubSteps``), torques held over them; 1 by default.
    rotor_inertia : {True, "gear", "links", False}
        Model the reflected rotor inertia ``N^2 J_r``: ``"gear"`` (default, ``True``) with
        geared rotor links, ``"links"`` with link-inertia increments, ``False`` not at all
        (see the module docstring).

    Attributes
    ----------
    client : pybullet_utils.bullet_client.BulletClient
        The private PyBullet client.
    body : int
        PyBullet id of the robot.
    joint_ids : tuple of int
        PyBullet joint index of each of ``robot.joint_names``, in that order.
    terrain : Terrain
        The ground that was built.
    rotor_method : str or None
        ``"gear"``, ``"links"`` or ``None``.
    rotor_ids : tuple of int
        PyBullet joint index of each joint's rotor (``"gear"`` only, else empty).
    rotor_increments : dict of str to float
        Rotor inertia added per actuated joint's child link (about the chosen principal axis,
        before the ``1 / (u . e)^2`` scaling), kg m^2; ``"links"`` only, else empty.
    """

    def __init__(
        self,
        robot: Robot,
        terrain: TerrainConfig | None = None,
        *,
        dt: float | None = None,
        seed: int = 0,
        clearance: float = 1e-3,
        fixed_base: bool = False,
        rotor_inertia: bool | str = True,
        substeps: int = 1,
    ) -> None:
        self.client: Any = None
        self.robot = robot
        self.dt = float(robot.control_period if dt is None else dt)
        if not (math.isfinite(self.dt) and 0 < self.dt <= 0.05):
            raise ToolkitInputError(f"time step dt must be in (0, 0.05] s, got {dt}")
        self.clearance = float(clearance)
        if isinstance(substeps, bool) or int(substeps) != substeps or not 1 <= substeps <= 64:
            raise ToolkitInputError(f"substeps must be an integer in [1, 64], got {substeps!r}")
        self.substeps = int(substeps)
        if rotor_inertia is True:
            method: str | None = "gear"
        elif rotor_inertia is False or rotor_inertia is None:
            method = None
        else:
            method = rotor_inertia
        if method not in (*ROTOR_METHODS, None):
            raise ToolkitInputError(
                f"rotor_inertia must be True, False, 'gear' or 'links', got {rotor_inertia!r}"
            )
        self.rotor_method: str | None = method
        with silence_c_stdout():  # PyBullet prints "argv[0]=" on connect
            self.client = bullet_client.BulletClient(connection_mode=p.DIRECT)
        c = self.client
        c.setGravity(0.0, 0.0, -9.81)
        c.setTimeStep(self.dt)
        c.setPhysicsEngineParameter(numSolverIterations=50)
        if self.substeps > 1:
            c.setPhysicsEngineParameter(numSubSteps=self.substeps)
        self.terrain: Terrain = make_terrain(c, terrain or TerrainConfig(), seed)
        c.setAdditionalSearchPath(str(robot.package_root))
        urdf = rotor_urdf(robot) if method == "gear" else robot.urdf_path
        self.body: int = c.loadURDF(
            str(urdf),
            [0.0, 0.0, 1.0],
            flags=p.URDF_USE_INERTIA_FROM_FILE,
            useFixedBase=bool(fixed_base),
        )
        self.fixed_base = bool(fixed_base)
        names = {
            c.getJointInfo(self.body, j)[1].decode(): j for j in range(c.getNumJoints(self.body))
        }
        missing = [n for n in robot.joint_names if n not in names]
        if missing:
            raise ToolkitInputError(f"URDF of '{robot.name}' lacks joint(s) {missing}")
        self.joint_ids: tuple[int, ...] = tuple(names[n] for n in robot.joint_names)
        self._ids = list(self.joint_ids)
        self.torque_limit = robot.torque_limits()
        # Default velocity motors would hold every joint: switch them off.
        c.setJointMotorControlArray(
            self.body, self._ids, p.VELOCITY_CONTROL, forces=[0.0] * len(self._ids)
        )
        for link in range(-1, c.getNumJoints(self.body)):
            c.changeDynamics(self.body, link, lateralFriction=FRICTION, linearDamping=0.0,
                             angularDamping=0.0, jointDamping=0.0)  # fmt: skip
        self.rotor_increments: dict[str, float] = {}
        self.rotor_ids: tuple[int, ...] = ()
        self._gear = np.array([robot.actuator_of(i).gear_ratio for i in range(len(self._ids))])
        if method == "links":
            self.rotor_increments = self._add_rotor_inertia()
        elif method == "gear":
            self._add_rotor_gears(names)
        # PyBullet's non-fixed joints in index order: the dofs of calculateMassMatrix.
        self._dofs = [
            j for j in range(c.getNumJoints(self.body))
            if c.getJointInfo(self.body, j)[2] != p.JOINT_FIXED
        ]  # fmt: skip
        dyn = c.getDynamicsInfo(self.body, -1)
        # Base inertial frame expressed in the URDF base link frame.
        self._inertial = (tuple(dyn[3]), tuple(dyn[4]))
        self._inertial_inv = c.invertTransform(*self._inertial)
        self._offset = self._inertial != ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
        # Bound per-client calls: skip BulletClient.__getattr__ in the hot loop.
        cid = c._client
        self._get_states = functools.partial(p.getJointStates, physicsClientId=cid)
        self._set_torques = functools.partial(p.setJointMotorControlArray, physicsClientId=cid)
        self._step_sim = functools.partial(p.stepSimulation, physicsClientId=cid)
        self._get_base = functools.partial(p.getBasePositionAndOrientation, physicsClientId=cid)
        self._get_vel = functools.partial(p.getBaseVelocity, physicsClientId=cid)
        self.time = 0.0
        self.steps = 0

    def _add_rotor_gears(self, names: dict[str, int]) -> None:
        """Free the rotor joints and gear each to its joint: ``q_rotor = N q``."""
        c = self.client
        self.rotor_ids = tuple(names[f"{n}{ROTOR_SUFFIX}"] for n in self.robot.joint_names)
        rotors = list(self.rotor_ids)
        c.setJointMotorControlArray(self.body, rotors, p.VELOCITY_CONTROL, forces=[0.0] * 12)
        vmax = self.robot.velocity_limits()
        for k, (rotor, jid) in enumerate(zip(rotors, self._ids, strict=True)):
            # Bullet clamps joint speeds to 100 rad/s by default: a rotor turns N times faster.
            c.changeDynamics(self.body, rotor, maxJointVelocity=float(20 * self._gear[k] * vmax[k]))
            c.changeDynamics(self.body, jid, maxJointVelocity=float(20 * vmax[k]))
            cid = c.createConstraint(
                self.body, rotor, self.body, jid, p.JOINT_GEAR, [0.0, 1.0, 0.0],
                [0.0, 0.0, 0.0], [0.0, 0.0, 0.0],
            )  # fmt: skip
            # Bullet's gear row: qdot_rotor + ratio * qdot_joint = 0.
            c.changeConstraint(cid, gearRatio=-float(self._gear[k]), maxForce=1000.0, erp=0.2)

    def joint_mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Joint-space mass matrix PyBullet uses at joint angles ``q`` (12,), rotors included.

        For ``"gear"`` the rotor dofs are eliminated, ``G^T M G`` with ``qdot_rotor = N qdot``;
        base dofs are left out (on a floating base this is the joint block).

        Examples
        --------
        >>> from toolkit.robots import load_robot
        >>> robot = load_robot("solo12")
        >>> with SimWorld(robot, fixed_base=True) as world:
        ...     m = world.joint_mass_matrix(robot.q_standing[7:])
        >>> m.shape, round(float(m[2, 2]), 5)   # knee: M_ii 5.43e-4 + N^2 J_r 3.645e-4
        ((12, 12), 0.00091)
        """
        q = np.asarray(q, dtype=float)
        if q.shape != (len(self._ids),) or not np.all(np.isfinite(q)):
            raise ToolkitInputError(
                f"joint_mass_matrix needs finite q of shape ({len(self._ids)},)"
            )
        col = {jid: (k, 1.0) for k, jid in enumerate(self._ids)}
        col.update({r: (k, float(self._gear[k])) for k, r in enumerate(self.rotor_ids)})
        full_q = [q[col[j][0]] * col[j][1] for j in self._dofs]
        m = np.array(self.client.calculateMassMatrix(self.body, full_q))
        base = m.shape[0] - len(self._dofs)
        g = np.zeros((m.shape[0], len(self._ids)))
        for row, j in enumerate(self._dofs):
            g[base + row, col[j][0]] = col[j][1]
        return g.T @ m @ g

    def _add_rotor_inertia(self) -> dict[str, float]:
        """Add ``N^2 J_r`` per actuated joint to link inertias (module docstring); returns the
        increment per joint."""
        c = self.client
        n = len(self._ids)
        link_of = {jid: i for i, jid in enumerate(self._ids)}
        axes, principal, scale = [], [], []
        for jid in self._ids:
            # PyBullet's link frame is the link's (principal) inertial frame; the joint axis
            # is given in it.
            u = np.asarray(c.getJointInfo(self.body, jid)[13], dtype=float)
            u /= np.linalg.norm(u)
            k = int(np.argmax(np.abs(u)))
            rot = np.array(c.getMatrixFromQuaternion(c.getLinkState(self.body, jid)[1]))
            rot = rot.reshape(3, 3)
            axes.append(rot @ u)
            principal.append((k, rot[:, k]))
            scale.append(1.0 / u[k] ** 2)
        # D[i, l]: what a unit increment on joint l's child link adds to M_ii.
        d = np.zeros((n, n))
        for i in range(n):
            for l_ in range(n):
                if self._is_ancestor_or_self(self._ids[i], self._ids[l_], link_of):
                    d[i, l_] = float(axes[i] @ principal[l_][1]) ** 2 * scale[l_]
        target = np.array([self.robot.actuator_of(i).reflected_inertia for i in range(n)])
        inc = np.clip(np.linalg.solve(d, target), 0.0, None)
        for l_, jid in enumerate(self._ids):
            diag = list(c.getDynamicsInfo(self.body, jid)[2])
            diag[principal[l_][0]] += inc[l_] * scale[l_]
            c.changeDynamics(self.body, jid, localInertiaDiagonal=diag)
        return {name: float(v) for name, v in zip(self.robot.joint_names, inc, strict=True)}

    def _is_ancestor_or_self(self, joint: int, link: int, link_of: dict[int, int]) -> bool:
        """Whether PyBullet joint ``joint`` moves link ``link``."""
        while link >= 0:
            if link == joint:
                return True
            link = self.client.getJointInfo(self.body, link)[16]
        return False

    # -- state -------------------------------------------------------------------------------
    def reset(self, q: np.ndarray, *, on_ground: bool = True) -> None:
        """Put the robot at configuration ``q`` (Pinocchio layout, nq) with zero velocities.

        Parameters
        ----------
        q : ndarray, shape (nq,)
            Base position, quaternion (x, y, z, w), then joint angles in ``joint_names`` order.
        on_ground : bool
            Shift the base vertically so that the lowest robot point is ``clearance`` above
            the terrain under it (the terrain is flat under the start).
        """
        q = np.asarray(q, dtype=float)
        if q.shape != (self.robot.model.nq,) or not np.all(np.isfinite(q)):
            raise ToolkitInputError(f"reset needs a finite q of shape ({self.robot.model.nq},)")
        on_ground = on_ground and not self.fixed_base
        c = self.client
        joints = [q[self.robot.q_index(j)] for j in range(len(self._ids))]
        for jid, angle in zip(self._ids, joints, strict=True):
            c.resetJointState(self.body, jid, float(angle), 0.0)
        for k, rotor in enumerate(self.rotor_ids):
            c.resetJointState(self.body, rotor, float(self._gear[k] * joints[k]), 0.0)
        self._set_base(q[:3], q[3:7])
        if on_ground:
            lowest = min(
                c.getAABB(self.body, link)[0][2] for link in range(-1, c.getNumJoints(self.body))
            )
            ground = self.terrain.height_at(float(q[0]), float(q[1]))
            pos = np.array(q[:3])
            pos[2] += ground + self.clearance - lowest
            self._set_base(pos, q[3:7])
        c.resetBaseVelocity(self.body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        self.time = 0.0
        self.steps = 0

    def _set_base(self, position: np.ndarray, quaternion: np.ndarray) -> None:
        pos, orn = self.client.multiplyTransforms(
            [float(x) for x in position], [float(x) for x in quaternion], *self._inertial
        )
        self.client.resetBasePositionAndOrientation(self.body, pos, orn)

    def joint_states(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint angles and velocities, each shape (12,), in ``robot.joint_names`` order."""
        states = self._get_states(self.body, self._ids)
        # map(itemgetter) runs in C: half the cost of generator expressions (1 kHz path).
        q = np.fromiter(map(_first, states), float, len(states))
        qdot = np.fromiter(map(_second, states), float, len(states))
        return q, qdot

    def base_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Base link position, quaternion (x, y, z, w), linear and angular velocity (world).

        The linear velocity is PyBullet's, of the base centre of mass.
        """
        return tuple(np.array(v) for v in self.base_state_tuples())  # type: ignore[return-value]

    def base_state_tuples(self) -> tuple[tuple[float, ...], ...]:
        """:meth:`base_state` as PyBullet's plain tuples (the 1 kHz path skips numpy)."""
        pos, orn = self._get_base(self.body)
        if self._offset:
            pos, orn = self.client.multiplyTransforms(pos, orn, *self._inertial_inv)
        lin, ang = self._get_vel(self.body)
        return pos, orn, lin, ang

    def base_rpy(self) -> np.ndarray:
        """Base roll, pitch, yaw, rad."""
        return np.array(self.client.getEulerFromQuaternion(self.base_state()[1]))

    # -- actuation ---------------------------------------------------------------------------
    def apply_torques(self, tau: np.ndarray, *, checked: bool = False) -> np.ndarray:
        """Command joint torques for the next :meth:`step`, clipped to the torque limits.

        Parameters
        ----------
        tau : ndarray, shape (12,)
            Joint torques, N m.
        checked : bool
            The caller guarantees a finite float array of shape (12,) already within the
            torque limits (a PID's clipped output): it is sent as it is, without the checks
            and the clip, which would leave it unchanged.

        Returns
        -------
        ndarray, shape (12,)
            The torques actually applied.

        Raises
        ------
        ToolkitInputError
            If ``tau`` has the wrong shape or is not finite.
        """
        if checked:
            self._set_torques(self.body, self._ids, p.TORQUE_CONTROL, forces=tau.tolist())
            return tau
        tau = np.asarray(tau, dtype=float)
        # 1 kHz hot path: array methods and minimum/maximum avoid np.all/np.clip overhead.
        if tau.shape != (len(self._ids),) or not np.isfinite(tau).all():
            raise ToolkitInputError(f"torques must be finite, shape ({len(self._ids)},)")
        tau = np.minimum(np.maximum(tau, -self.torque_limit), self.torque_limit)
        self._set_torques(self.body, self._ids, p.TORQUE_CONTROL, forces=tau.tolist())
        return tau

    def step(self) -> None:
        """Advance the physics by one time step ``dt``."""
        self._step_sim()
        self.time += self.dt
        self.steps += 1

    # -- lifetime ----------------------------------------------------------------------------
    def close(self) -> None:
        """Disconnect the PyBullet client (idempotent)."""
        client, self.client = self.client, None
        if client is not None:
            try:
                client.disconnect()
            except Exception:  # already gone at interpreter exit
                pass

    def __enter__(self) -> SimWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        self.close()
