"""Whole-body stance model: the standing robot's twelve joint loops as one MIMO closed loop.

The default stance plants (:func:`toolkit.plants.linearize`, ``"dead_load"``) are SISO: each
joint ``1 / (J s^2 + b s + k)`` with every other joint *free* (``J = 1 / [M_c^-1]_ii``) and
the stiffness of that joint moved *alone* (``k = d tau_i / d q_i``, the contact forces held).
On the standing robot neither is what happens: the four feet close the chain (18 coordinates,
12 contact constraints: 6 degrees of freedom), every other joint runs its own PID, and a
group's four joints are loaded together. This module (``stance_model = "contact_mimo"``)
keeps all of it, linear:

* the floating-base dynamics under rigid point contacts, ``vdot = M_c^-1 (S^T tau - K dq -
  B v)``, with ``M_c^-1`` the contact-constrained inverse inertia
  (:func:`toolkit.plants.constrained_inverse_inertia`, rank ``nv - 3 n_contacts``), ``K`` the
  full ``nv x nv`` dead-load stiffness matrix (:func:`dead_load_stiffness_matrix`: the
  columns of the derivative of ``g - J_c^T lambda``, ``lambda`` held, for every coordinate,
  base included), ``B`` the joints' viscous friction and ``S`` the joint selection;
* reduced to the range of ``M_c^-1`` (the motions the contacts allow; the others have no
  dynamics, :func:`reduced_dynamics`), sampled by ZOH at the control period;
* closed by the same discrete PID law on every joint (:func:`toolkit.pid_ss.pid_closed_loop`,
  derivative filter and one-sample delay), the tested group at the tested gain and the other
  joints at nominal: stable when every closed-loop eigenvalue lies inside the unit circle.

Examples
--------
>>> from toolkit.robots import load_robot
>>> on = contact_stance_predictions(load_robot("solo12"), "HAA", 0.0)
>>> round(on["kp_low"], 3), round(on["kd_high"], 2)
(0.389, 2.39)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.linalg import expm

from toolkit.errors import ToolkitInputError
from toolkit.gait import TrotGait
from toolkit.pid import HAND_TUNED_GAINS, PIDConfig
from toolkit.pid_ss import pid_closed_loop
from toolkit.plants import constrained_inverse_inertia, static_joint_torque
from toolkit.robots import Robot

__all__ = [
    "STANCE_MODELS",
    "ContactStanceModel",
    "contact_stance_model",
    "contact_stance_predictions",
    "dead_load_stiffness_matrix",
    "reduced_dynamics",
    "spectral_radius",
]

#: Stance models :func:`toolkit.sim.stance_validation.stance_predictions` can predict with.
STANCE_MODELS = ("dead_load", "contact_mimo")

#: Onset name -> (gain index in (kp, ki, kd), direction), as in the stance validation.
_ONSETS = {"kp_low": (0, "down"), "kp_high": (0, "up"), "kd_high": (2, "up")}


@dataclass(frozen=True)
class ContactStanceModel:
    """The standing robot's joint-space plant, sampled: ``x+ = ad x + bd tau``, ``q = cy x``.

    ``x`` holds the reduced coordinates and their rates (:func:`reduced_dynamics`); ``tau``
    and ``q`` are the robot's joints in :attr:`toolkit.robots.Robot.joint_names` order.
    """

    ad: np.ndarray
    bd: np.ndarray
    cy: np.ndarray
    dt: float

    @classmethod
    def from_continuous(
        cls,
        a: np.ndarray,
        b: np.ndarray,
        c: np.ndarray,
        dt: float,
        integrator: str = "zoh",
        substeps: int = 1,
    ) -> ContactStanceModel:
        """Sample ``xdot = a x + b tau``, ``q = c x`` at ``dt``, the torque held over a period.

        ``integrator="zoh"``: the exact sampling (the analysis). ``"euler"``: PyBullet's
        semi-implicit Euler over ``substeps`` per period, for ``x = [xi, xi']`` (the form of
        :func:`reduced_dynamics`): per sub-step ``h``, ``xi'+ = xi' + h (a_2 x + b_2 tau)``,
        ``xi+ = xi + h xi'+`` (as :func:`toolkit.sim.validation_model.plant_polynomials`).

        >>> m = ContactStanceModel.from_continuous(np.array([[0.0, 1.0], [0.0, 0.0]]),
        ...                                        np.array([[0.0], [1.0]]),
        ...                                        np.array([[1.0, 0.0]]), 0.1)
        >>> np.round(m.bd[:, 0], 4).tolist()   # a double integrator: (dt^2 / 2, dt)
        [0.005, 0.1]
        >>> e = ContactStanceModel.from_continuous(np.array([[0.0, 1.0], [0.0, 0.0]]),
        ...                                        np.array([[0.0], [1.0]]),
        ...                                        np.array([[1.0, 0.0]]), 0.1, "euler")
        >>> np.round(e.bd[:, 0], 4).tolist()   # semi-implicit Euler: (dt^2, dt)
        [0.01, 0.1]
        """
        a, b, c = (np.asarray(x, dtype=float) for x in (a, b, c))
        nx, nu = a.shape[0], b.shape[1]
        if integrator == "zoh":
            # ZOH of (a, b) at once: the exponential of the augmented [[a, b], [0, 0]].
            big = expm(np.block([[a, b], [np.zeros((nu, nx + nu))]]) * dt)
            return cls(big[:nx, :nx], big[:nx, nx:], c, float(dt))
        if integrator != "euler":
            raise ToolkitInputError(f"integrator must be 'zoh' or 'euler', got {integrator!r}")
        if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
            raise ToolkitInputError(f"substeps must be an integer >= 1, got {substeps!r}")
        n, h = nx // 2, dt / substeps
        # One sub-step: the rate first (from the old state), then the position from the new rate.
        rate_a = np.hstack([np.zeros((n, n)), np.eye(n)]) + h * a[n:]
        step_a = np.vstack([np.hstack([np.eye(n), np.zeros((n, n))]) + h * rate_a, rate_a])
        step_b = np.vstack([h * h * b[n:], h * b[n:]])
        ad, bd = np.eye(nx), np.zeros((nx, nu))
        for _ in range(substeps):
            ad, bd = step_a @ ad, step_a @ bd + step_b
        return cls(ad, bd, c, float(dt))

    def unstable(self, gains: np.ndarray, config: PIDConfig | None = None) -> bool:
        """Whether the loop under ``gains`` (n, 3), ``ki = 0``, has an eigenvalue on or out of
        the unit circle.

        >>> m = ContactStanceModel(np.array([[1.0, 1e-3], [0.0, 1.0]]),
        ...                        np.array([[5e-7], [1e-3]]), np.array([[1.0, 0.0]]), 1e-3)
        >>> m.unstable(np.array([[3.0, 0.0, 0.3]])), m.unstable(np.array([[3.0, 0.0, 1e3]]))
        (False, True)
        """
        return spectral_radius(self, gains, config) >= 1.0 - 1e-12


def contact_stance_predictions(
    robot: Robot,
    group: str,
    payload: float,
    nominal: tuple[float, float, float] = HAND_TUNED_GAINS,
    *,
    integrator: str = "zoh",
    substeps: int = 1,
) -> dict[str, float]:
    """Onsets ``kp_low``, ``kp_high``, ``kd_high`` of ``group`` on the standing robot.

    ``integrator="euler"`` samples the plant as PyBullet integrates it at ``substeps``
    (:meth:`ContactStanceModel.from_continuous`) instead of ZOH.

    The group's joints all take the tested gain, every other joint keeps ``nominal``
    (as the stance rig of :mod:`toolkit.sim.stance_validation` tests them); the onset is
    bisected to ``1e-6`` on :meth:`ContactStanceModel.unstable`.

    Examples
    --------
    >>> from toolkit.robots import load_robot
    >>> round(contact_stance_predictions(load_robot("solo12"), "KFE", 0.0)["kd_high"], 2)
    3.42
    """
    from toolkit.sim.stance_validation import bisect_onset  # the validation's own bracket rule

    if group not in robot.groups:
        raise ToolkitInputError(f"unknown group {group!r}; groups: {', '.join(robot.groups)}")
    loaded = robot.with_payload(float(payload)) if payload else robot
    model = contact_stance_model(loaded, integrator=integrator, substeps=substeps)
    config = PIDConfig(dt=model.dt)
    idx = list(robot.groups[group])
    out: dict[str, float] = {}
    for name, (i, direction) in _ONSETS.items():

        def unstable(g: float, i: int = i) -> bool:
            gains = np.tile(np.asarray(nominal, dtype=float), (len(robot.joint_names), 1))
            gains[idx, i] = g
            return model.unstable(gains, config)

        out[name] = bisect_onset(unstable, nominal[i], direction, rel_width=1e-6)
    return out


def contact_stance_model(
    robot: Robot,
    q: np.ndarray | None = None,
    contacts: np.ndarray | None = None,
    *,
    integrator: str = "zoh",
    substeps: int = 1,
) -> ContactStanceModel:
    """The sampled plant of :class:`ContactStanceModel` at ``q`` (default: the trot's stance).

    ``contacts`` defaults to all feet down; ``robot`` carries the payload
    (:meth:`toolkit.robots.Robot.with_payload`); ``integrator`` and ``substeps`` as in
    :meth:`ContactStanceModel.from_continuous`.

    Examples
    --------
    >>> from toolkit.robots import load_robot
    >>> m = contact_stance_model(load_robot("solo12"))
    >>> m.ad.shape, m.cy.shape   # 6 free coordinates with four point contacts
    ((12, 12), (12, 12))
    """
    q = TrotGait(robot).nominal_configuration if q is None else np.asarray(q, dtype=float)
    n_legs = len(robot.legs)
    contacts = np.ones(n_legs, dtype=bool) if contacts is None else np.asarray(contacts, bool)
    nv = robot.model.nv
    minv_c = constrained_inverse_inertia(robot, q, contacts)
    stiffness = dead_load_stiffness_matrix(robot, q, contacts)
    vj = np.array([robot.v_index(j) for j in range(len(robot.joint_names))])
    selection = np.zeros((vj.size, nv))
    selection[np.arange(vj.size), vj] = 1.0
    damping = np.zeros((nv, nv))
    damping[vj, vj] = [robot.actuator_of(j).viscous_friction for j in range(vj.size)]
    a, b, c = reduced_dynamics(minv_c, stiffness, damping, selection)
    return ContactStanceModel.from_continuous(a, b, c, robot.control_period, integrator, substeps)


def reduced_dynamics(
    minv_c: np.ndarray,
    stiffness: np.ndarray,
    damping: np.ndarray,
    selection: np.ndarray,
    rtol: float = 1e-9,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``vdot = W (S^T tau - K dq - B v)`` on the range of ``W`` (``W = M_c^-1``, symmetric).

    A motion in the null space of ``W`` has no acceleration (a contact holds it), so the
    model keeps ``dq = U xi`` with ``U`` an orthonormal basis of ``W``'s range
    (eigenvalues above ``rtol`` times the largest): ``xi'' = L U^T (S^T tau - K U xi -
    B U xi')``, ``L = U^T W U``. Returns the continuous ``(a, b, c)`` of ``x = [xi, xi']``,
    input ``tau``, output ``q = S U xi``.

    Examples
    --------
    Two bodies ``m1 = 1``, ``m2 = 3`` on springs ``k1 = 2``, ``k2 = 6``, rigidly joined
    (``q1 = q2``): one body of mass 4 on a spring 8, ``omega^2 = 2``.

    >>> m = np.diag([1.0, 3.0]); jc = np.array([[1.0, -1.0]])
    >>> mi = np.linalg.inv(m)
    >>> w = mi - mi @ jc.T @ np.linalg.inv(jc @ mi @ jc.T) @ jc @ mi
    >>> a, b, c = reduced_dynamics(w, np.diag([2.0, 6.0]), np.zeros((2, 2)), np.eye(2))
    >>> np.round(np.linalg.eigvals(a).imag ** 2, 6).max()
    np.float64(2.0)
    """
    w = 0.5 * (np.asarray(minv_c, float) + np.asarray(minv_c, float).T)
    k, bv, s = (np.asarray(x, dtype=float) for x in (stiffness, damping, selection))
    nv = w.shape[0]
    if w.shape != (nv, nv) or k.shape != (nv, nv) or bv.shape != (nv, nv) or s.shape[1] != nv:
        raise ToolkitInputError(
            f"need W, K, B ({nv}, {nv}) and S (n, {nv}), got {k.shape}, {bv.shape}, {s.shape}"
        )
    lam, vec = np.linalg.eigh(w)
    keep = lam > rtol * max(float(lam.max()), 0.0)
    if not np.any(keep):
        raise ToolkitInputError("the constrained inverse inertia has no free motion")
    u = vec[:, keep]
    lu = np.diag(lam[keep])  # = U^T W U on the eigenbasis
    n = u.shape[1]
    a = np.block([[np.zeros((n, n)), np.eye(n)], [-lu @ u.T @ k @ u, -lu @ u.T @ bv @ u]])
    b = np.vstack([np.zeros((n, s.shape[0])), lu @ u.T @ s.T])
    c = np.hstack([s @ u, np.zeros((s.shape[0], n))])
    return a, b, c


def dead_load_stiffness_matrix(robot: Robot, q: np.ndarray, contacts: np.ndarray) -> np.ndarray:
    """``K = d(g - J_c^T lambda) / dq`` (nv, nv), ``lambda`` held at the static forces.

    Central differences (step ``1e-6``) over every tangent coordinate, base included; the
    diagonal of its joint block is the ``"dead_load"`` stiffness of :mod:`toolkit.plants`.

    Examples
    --------
    >>> from toolkit.robots import load_robot
    >>> from toolkit.plants import linearize, LinearizationConfig
    >>> r = load_robot("solo12"); q = TrotGait(r).nominal_configuration
    >>> k = dead_load_stiffness_matrix(r, q, np.ones(4, dtype=bool))
    >>> fam = linearize(r, LinearizationConfig(gait_samples=0, payload_fractions=()))
    >>> kfe = [p for p in fam["KFE"] if p.operating_point == "stance"][0]
    >>> bool(np.isclose(k[r.v_index(2), r.v_index(2)], kfe.stiffness))
    True
    """
    _, forces = static_joint_torque(robot, q, contacts)
    nv, h = robot.model.nv, 1e-6
    k = np.empty((nv, nv))
    for i in range(nv):
        dq = np.zeros(nv)
        dq[i] = h
        tau_p, _ = static_joint_torque(robot, pin.integrate(robot.model, q, dq), contacts, forces)
        tau_m, _ = static_joint_torque(robot, pin.integrate(robot.model, q, -dq), contacts, forces)
        k[:, i] = (tau_p - tau_m) / (2 * h)
    return k


def spectral_radius(
    model: ContactStanceModel, gains: np.ndarray, config: PIDConfig | None = None
) -> float:
    """Largest closed-loop eigenvalue modulus of ``model`` under per-joint ``gains`` (n, 3).

    ``ki`` must be 0 (the validation's loops have none: an integral state would add an
    eigenvalue at exactly 1).

    Examples
    --------
    A unit double integrator at 1 kHz under Kp 3, Kd 0.3: stable.

    >>> m = ContactStanceModel(np.array([[1.0, 1e-3], [0.0, 1.0]]),
    ...                        np.array([[5e-7], [1e-3]]), np.array([[1.0, 0.0]]), 1e-3)
    >>> bool(spectral_radius(m, np.array([[3.0, 0.0, 0.3]])) < 1)
    True
    """
    g = np.asarray(gains, dtype=float)
    if g.shape != (model.cy.shape[0], 3):
        raise ToolkitInputError(f"gains must have shape ({model.cy.shape[0]}, 3), got {g.shape}")
    if np.any(g[:, 1] != 0):
        raise ToolkitInputError("the contact stance model needs ki = 0")
    config = config or PIDConfig(dt=model.dt)
    a, _ = pid_closed_loop(model.ad, model.bd, g, config, cy=model.cy, integral=False)
    return float(np.abs(np.linalg.eigvals(a)).max())
