"""The reflected rotor inertia in PyBullet: geared rotor links or link-inertia increments.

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

:class:`toolkit.sim.SimWorld` picks the method (``rotor_inertia=``) and calls
:func:`add_rotor_gears` or :func:`add_rotor_inertia` on the robot it loaded.

Examples
--------
>>> ROTOR_METHODS, ROTOR_SUFFIX
(('gear', 'links'), '_ROTOR_JOINT')
"""

from __future__ import annotations

__all__ = [
    "ROTOR_METHODS",
    "ROTOR_SUFFIX",
    "add_rotor_gears",
    "add_rotor_inertia",
    "rotor_urdf",
]

import hashlib
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from toolkit._io import atomic_write_text
from toolkit._pybullet import p
from toolkit.errors import ToolkitInputError
from toolkit.robots import Robot

#: Rotor-inertia methods of :class:`~toolkit.sim.SimWorld` (``rotor_inertia=``), the default first.
ROTOR_METHODS = ("gear", "links")

#: Name of the rotor joint added for joint ``J`` by :func:`rotor_urdf`: ``J + ROTOR_SUFFIX``.
ROTOR_SUFFIX = "_ROTOR_JOINT"

_ROTOR_MASS = 1e-4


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


def add_rotor_gears(
    client: Any,
    body: int,
    robot: Robot,
    joint_ids: Sequence[int],
    rotor_ids: Sequence[int],
    gear: np.ndarray,
) -> None:
    """Free the rotor joints and gear each to its joint: ``q_rotor = N q`` (``"gear"``).

    Parameters
    ----------
    client : pybullet_utils.bullet_client.BulletClient
    body : int
        The robot loaded from :func:`rotor_urdf`.
    robot : Robot
    joint_ids, rotor_ids : sequence of int
        PyBullet index of each actuated joint and of its rotor joint, in ``joint_names``
        order.
    gear : ndarray
        Gear ratio ``N`` of each joint.
    """
    c = client
    rotors = list(rotor_ids)
    c.setJointMotorControlArray(body, rotors, p.VELOCITY_CONTROL, forces=[0.0] * 12)
    vmax = robot.velocity_limits()
    for k, (rotor, jid) in enumerate(zip(rotors, joint_ids, strict=True)):
        # Bullet clamps joint speeds to 100 rad/s by default: a rotor turns N times faster.
        c.changeDynamics(body, rotor, maxJointVelocity=float(20 * gear[k] * vmax[k]))
        c.changeDynamics(body, jid, maxJointVelocity=float(20 * vmax[k]))
        cid = c.createConstraint(
            body, rotor, body, jid, p.JOINT_GEAR, [0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0], [0.0, 0.0, 0.0],
        )  # fmt: skip
        # Bullet's gear row: qdot_rotor + ratio * qdot_joint = 0.
        c.changeConstraint(cid, gearRatio=-float(gear[k]), maxForce=1000.0, erp=0.2)


def add_rotor_inertia(
    client: Any, body: int, robot: Robot, joint_ids: Sequence[int]
) -> dict[str, float]:
    """Add ``N^2 J_r`` per actuated joint to link inertias (``"links"``, module docstring).

    Parameters
    ----------
    client : pybullet_utils.bullet_client.BulletClient
    body : int
        The robot, loaded from its own URDF.
    robot : Robot
    joint_ids : sequence of int
        PyBullet index of each actuated joint, in ``joint_names`` order.

    Returns
    -------
    dict of str to float
        The increment per joint (about the chosen principal axis, before the
        ``1 / (u . e)^2`` scaling), kg m^2.
    """
    c = client
    ids = list(joint_ids)
    n = len(ids)
    axes, principal, scale = [], [], []
    for jid in ids:
        # PyBullet's link frame is the link's (principal) inertial frame; the joint axis
        # is given in it.
        u = np.asarray(c.getJointInfo(body, jid)[13], dtype=float)
        u /= np.linalg.norm(u)
        k = int(np.argmax(np.abs(u)))
        rot = np.array(c.getMatrixFromQuaternion(c.getLinkState(body, jid)[1]))
        rot = rot.reshape(3, 3)
        axes.append(rot @ u)
        principal.append((k, rot[:, k]))
        scale.append(1.0 / u[k] ** 2)
    # D[i, l]: what a unit increment on joint l's child link adds to M_ii.
    d = np.zeros((n, n))
    for i in range(n):
        for l_ in range(n):
            if _is_ancestor_or_self(c, body, ids[i], ids[l_]):
                d[i, l_] = float(axes[i] @ principal[l_][1]) ** 2 * scale[l_]
    target = np.array([robot.actuator_of(i).reflected_inertia for i in range(n)])
    inc = np.clip(np.linalg.solve(d, target), 0.0, None)
    for l_, jid in enumerate(ids):
        diag = list(c.getDynamicsInfo(body, jid)[2])
        diag[principal[l_][0]] += inc[l_] * scale[l_]
        c.changeDynamics(body, jid, localInertiaDiagonal=diag)
    return {name: float(v) for name, v in zip(robot.joint_names, inc, strict=True)}


def _is_ancestor_or_self(client: Any, body: int, joint: int, link: int) -> bool:
    """Whether PyBullet joint ``joint`` moves link ``link``."""
    while link >= 0:
        if link == joint:
            return True
        link = client.getJointInfo(body, link)[16]
    return False
