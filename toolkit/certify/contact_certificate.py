"""A gain set's stance boxes re-certified on the whole-body contact stance model.

The certificates of :mod:`toolkit.certify` are proven on the per-joint ``"dead_load"`` plants;
:mod:`toolkit.stance_model` (``contact_mimo``: the standing robot's 12 joint loops as one
discrete MIMO loop, rigid point contacts at the four feet) agrees better with PyBullet. This
module checks the stored stance boxes on that model, the plants and the stored sets unchanged:

* fixed gains: the closed-loop spectral radius at every vertex of the product of the groups'
  stance boxes (each joint at its group's gains: ``8^3 = 512`` for three groups) and at the
  box centres, per payload;
* switching: a common quadratic Lyapunov matrix ``P`` with ``||A_v||_P < 1`` at every vertex
  (the closed loop is affine in the gains, so the induced norm, convex, is largest at a
  vertex) proves stability for gains that move anywhere in the boxes at every sample. ``P`` is
  searched with cvxpy (:func:`common_lyapunov`, the Schur-free form ``rho^2 P - A_v' P A_v >=
  0``) and re-checked with numpy (:func:`lyapunov_bound`): the solver only proposes.

The loops are reduced first (:func:`motion_loops`), exactly: with the four feet held, six joint
torque directions move nothing (internal forces), so the integral and delayed-torque states in
those directions (eigenvalue 1 for the integral: an internal force winds up and stays) never
reach the motion; and the derivative filter's states off the measured subspace decay at the
filter pole whatever the gains. What is left (36 states for Solo12) decides the motion.

Examples
--------
>>> from toolkit.certify.gainset import GainSet
>>> gs = GainSet.provisional("solo12", ("HAA", "HFE", "KFE"), lower=(3, 0, 0.3),
...                          upper=(3, 0, 8.0))   # Kd far above the contact kd_high onset
>>> res = contact_certificate(gs, payloads=(0.0,), lmi_groups=())
>>> res.fixed_certified, res.fixed[0]["worst_radius"] > 1
(False, True)
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg as sl

from toolkit.certify.sdp import (
    LYAPUNOV_BOUND_TOL,
    common_lyapunov,
    cutting_plane_lyapunov,
    lyapunov_bound,
)
from toolkit.errors import ToolkitInputError
from toolkit.pid import PIDConfig
from toolkit.pid_ss import pid_closed_loop
from toolkit.robots import Robot, load_robot
from toolkit.stance_model import ContactStanceModel, contact_stance_model

__all__ = [
    "ASSUMPTIONS",
    "ContactCertificate",
    "LmiVerdict",
    "common_lyapunov",
    "contact_certificate",
    "cutting_plane_lyapunov",
    "lyapunov_bound",
    "motion_loops",
]

#: What the contact certificate assumes (written into its JSON).
ASSUMPTIONS = (
    "standing robot at the trot's nominal stance, all four feet in rigid point contact "
    "(toolkit.stance_model contact_mimo: ZOH at the control period, the discrete PID with "
    "derivative filter and one-sample delay on all 12 joints)",
    "the gain set's stance boxes only; the swing phase, touchdown and lift-off are not "
    "covered by this model",
    "each joint takes its group's gains; fixed gains: every vertex of the product of the "
    "groups' boxes and the box centres; switching: gains anywhere in the boxes at every sample",
    "the six integral states of internal (contact) forces are left out: they do not move the "
    "robot and sit at eigenvalue 1 (a constant internal force is held, not rejected); the "
    "contacts are assumed to hold it (no slip, no lift-off)",
    "a failed LMI means 'not certified on the contact model', not 'unstable'",
)

#: Decay factor the LMI is asked for: this fraction of the way from 1 to the vertex radius.
DECAY_FRACTION = 0.1


@dataclass(frozen=True)
class LmiVerdict:
    """One switching check: groups ``varying`` in their boxes, the others at their centres."""

    payload: float
    varying: tuple[str, ...]
    vertices: int
    max_vertex_radius: float
    rho: float | None
    bound: float | None
    certified: bool
    method: str
    seconds: float

    def as_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


@dataclass(frozen=True)
class ContactCertificate:
    """The result of :func:`contact_certificate`.

    ``fixed`` holds one row per payload (worst vertex radius, where, the centre's radius);
    ``radii`` the radius at every vertex (payload, vertex), in the order of ``vertices``
    (``(V, groups, 3)``), the box centres last;
    ``lmi`` the switching verdicts; ``affine_error`` the largest relative gap
    ``|A(mid) - (A(lo) + A(hi)) / 2|`` over the gains, the premise of the vertex argument.
    """

    robot: str
    groups: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    payloads: tuple[float, ...]
    vertices: np.ndarray
    radii: np.ndarray
    fixed: tuple[dict[str, Any], ...]
    lmi: tuple[LmiVerdict, ...]
    affine_error: float
    reduction: dict[str, Any]

    @property
    def fixed_certified(self) -> bool:
        """Whether every vertex loop at every payload is Schur stable."""
        return bool(np.all(self.radii < 1.0))

    def as_dict(self) -> dict[str, Any]:
        """Plain-JSON form (the radii per vertex included)."""
        return {
            "robot": self.robot,
            "groups": list(self.groups),
            "stance_boxes": {
                g: {"lower": self.lower[i].tolist(), "upper": self.upper[i].tolist()}
                for i, g in enumerate(self.groups)
            },
            "payloads": list(self.payloads),
            "assumptions": list(ASSUMPTIONS),
            "affine_error": self.affine_error,
            "reduction": self.reduction,
            "fixed_gains": {"certified": self.fixed_certified, "per_payload": list(self.fixed)},
            "switching": {
                "certified_all_at_once": any(
                    v.certified and len(v.varying) == len(self.groups) for v in self.lmi
                ),
                "verdicts": [v.as_dict() for v in self.lmi],
            },
            "vertices": self.vertices.tolist(),
            "vertex_radii": self.radii.tolist(),
        }


def contact_certificate(
    gain_set: Any,
    robot: Robot | None = None,
    *,
    payloads: Sequence[float] = (0.0, 0.25, 0.5),
    lmi_groups: Sequence[str] | None = None,
    all_groups: bool = True,
    all_groups_sdp: bool = False,
    solver: str = "CLARABEL",
    progress: Callable[[str], None] | None = None,
) -> ContactCertificate:
    """Check a gain set's stance boxes on the contact stance model, fixed and switching.

    Parameters
    ----------
    gain_set : GainSet
        Its stance boxes (:meth:`~toolkit.certify.gainset.GainSet.phase_lower`; the common
        boxes when it is not scheduled) are checked.
    robot : Robot, optional
        Defaults to ``load_robot(gain_set.robot)``.
    payloads : sequence of float
        Base payload fractions (:meth:`~toolkit.robots.Robot.with_payload`).
    lmi_groups : sequence of str, optional
        Groups whose switching LMI is solved one at a time (8 vertices, the other groups at
        their box centres); default all, ``()`` none.
    all_groups : bool
        Also check all groups switching at once (``8^G`` vertices) with the Lyapunov matrices
        found one group at a time and their mean, re-checked at every vertex (the full SDP
        over all vertices is not solved: too large for a 2-core machine).
    all_groups_sdp : bool
        Where those fail, search all groups at once by :func:`cutting_plane_lyapunov` (about
        10-25 min per payload for Solo12 on 2 cores).
    solver : str
        cvxpy solver (``"CLARABEL"`` or ``"SCS"``).
    progress : callable, optional
        Called with a one-line message as each check starts or ends (the fixed gains of a
        payload, each LMI, each cutting-plane round): a run takes minutes to an hour.

    Returns
    -------
    ContactCertificate

    Examples
    --------
    >>> from toolkit.certify.gainset import GainSet
    >>> gs = GainSet.provisional("solo12", ("HAA", "HFE", "KFE"), lower=(3, 0, 0.3),
    ...                          upper=(3, 0, 0.3))
    >>> r = contact_certificate(gs, payloads=(0.0,), lmi_groups=(), all_groups=False)
    >>> r.vertices.shape, round(r.fixed[0]["worst_radius"], 4) < 1
    ((1, 3, 3), True)
    """
    robot = robot or load_robot(gain_set.robot)
    groups = tuple(gain_set.groups)
    if set(groups) != set(robot.groups):
        raise ToolkitInputError(f"gain set groups {groups} are not {robot.name}'s {robot.groups}")
    lo, hi = np.asarray(gain_set.phase_lower("stance")), np.asarray(gain_set.phase_upper("stance"))
    if np.any(lo[:, 1] < 0) or np.any(hi < lo):
        raise ToolkitInputError("stance boxes must have lower <= upper and Ki >= 0")
    lmi_groups = groups if lmi_groups is None else tuple(lmi_groups)
    for g in lmi_groups:
        if g not in groups:
            raise ToolkitInputError(f"unknown group {g!r}; groups: {', '.join(groups)}")
    if solver not in ("CLARABEL", "SCS"):
        raise ToolkitInputError(f"solver must be CLARABEL or SCS, got {solver!r}")
    centre = 0.5 * (lo + hi)
    say = progress or (lambda message: None)
    verts = _product_vertices(lo, hi, range(len(groups)), centre)
    fixed, radii, verdicts, affine = [], [], [], 0.0
    reduction: dict[str, Any] = {}
    for payload in map(float, payloads):
        if not 0.0 <= payload <= 2.0:
            raise ToolkitInputError(f"payloads must be fractions in [0, 2], got {payload}")
        model = contact_stance_model(robot.with_payload(payload) if payload else robot)
        a_all, reduction = motion_loops(model, robot, groups, np.vstack([verts, centre[None]]))
        rad = np.abs(np.linalg.eigvals(a_all)).max(axis=-1)
        radii.append(rad)
        worst = int(np.argmax(rad[:-1]))
        fixed.append(
            {
                "payload": payload,
                "worst_radius": float(rad[worst]),
                "worst_vertex": {g: verts[worst][i].tolist() for i, g in enumerate(groups)},
                "centre_radius": float(rad[-1]),
                "all_below_1": bool(np.all(rad < 1)),
            }
        )
        say(f"payload {payload:.2f}: fixed gains, worst vertex radius {rad[worst]:.8f}")
        affine = max(affine, _affine_error(model, robot, groups, lo, hi))
        scale = _centre_scaling(a_all[-1])
        found = []
        for g in lmi_groups:
            k = groups.index(g)
            say(f"payload {payload:.2f}: switching LMI of {g} (8 vertices)")
            mats = motion_loops(model, robot, groups, _product_vertices(lo, hi, [k], centre))[0]
            verdict, p = _lmi(scale, mats, payload, (g,), solver)
            verdicts.append(verdict)
            if p is not None:
                found.append(p)
        if all_groups and len(groups) > 1:
            say(f"payload {payload:.2f}: all groups switching at once ({len(verts)} vertices)")
            verdict = _all_at_once(
                scale, a_all[:-1], found, payload, groups, all_groups_sdp, solver, say
            )
            verdicts.append(verdict)
    return ContactCertificate(
        robot=robot.name,
        groups=groups,
        lower=lo,
        upper=hi,
        payloads=tuple(map(float, payloads)),
        vertices=verts,
        radii=np.array(radii),
        fixed=tuple(fixed),
        lmi=tuple(verdicts),
        affine_error=affine,
        reduction=reduction,
    )


def motion_loops(
    model: ContactStanceModel, robot: Robot, groups: Sequence[str], gains: np.ndarray
) -> tuple[np.ndarray, dict[str, Any]]:
    """Closed loops of the contact model on its motion subspace, one per group-gain row.

    ``gains`` is ``(V, len(groups), 3)``; each joint takes its group's row. The full loop
    (:func:`toolkit.pid_ss.pid_closed_loop`, integral kept when any ``Ki > 0``) is restricted
    to the invariant subspace where the filter's past measurement and derivative lie in the
    measured subspace (the rest decays at 0 and the filter pole, gain-independent) and taken
    modulo the internal-force directions of the integral and delayed torques (no effect on the
    motion). Returns ``(V, m, m)`` and a record of what was dropped and its exactness.

    Examples
    --------
    >>> from toolkit.robots import load_robot
    >>> r = load_robot("solo12"); m = contact_stance_model(r)
    >>> a, info = motion_loops(m, r, ("HAA", "HFE", "KFE"), np.array([[[3, 1, 0.3]] * 3]))
    >>> a.shape, info["internal_force_directions"]
    ((1, 36, 36), 6)
    """
    g = np.asarray(gains, dtype=float)
    if g.ndim != 3 or g.shape[1:] != (len(groups), 3):
        raise ToolkitInputError(f"gains must have shape (V, {len(groups)}, 3), got {g.shape}")
    integral = bool(np.any(g[..., 1] > 0))
    joint = np.zeros((g.shape[0], len(robot.joint_names), 3))
    for i, name in enumerate(groups):
        joint[:, list(robot.groups[name])] = g[:, i, None, :]
    config = PIDConfig(dt=model.dt)
    a, _ = pid_closed_loop(model.ad, model.bd, joint, config, cy=model.cy, integral=integral)
    basis, info = _motion_basis(model, a.shape[-1], integral)
    # Exactness of the reduction on these loops: the subspaces must be invariant.
    info["invariance_residual"] = float(
        np.abs(a @ basis[0] - basis[0] @ (basis[0].T @ a @ basis[0])).max()
    )
    info["internal_force_residual"] = float(np.abs(basis[1].T @ a @ basis[2]).max())
    return basis[1].T @ a @ basis[1], info


def _product_vertices(lo: np.ndarray, hi: np.ndarray, vary: Any, centre: np.ndarray) -> np.ndarray:
    """Every combination of the box vertices of the groups ``vary``, the others at ``centre``."""
    vary = list(vary)
    per = [list(itertools.product(*zip(lo[k], hi[k], strict=True))) for k in vary]
    out = []
    for combo in itertools.product(*per):
        v = centre.copy()
        for k, corner in zip(vary, combo, strict=True):
            v[k] = corner
        out.append(v)
    # A degenerate box (lower == upper) repeats vertices: keep each once, in order.
    _, first = np.unique(np.round(np.array(out), 12), axis=0, return_index=True)
    return np.array(out)[np.sort(first)]


def _motion_basis(model: ContactStanceModel, size: int, integral: bool) -> tuple:
    """``(S, T, V)``: a basis of the invariant subspace, of the motion part, of the dropped
    internal-force part (in the full loop's coordinates), and the record of it."""
    nx, n = model.ad.shape[0], model.bd.shape[1]
    nc = (size - nx) // n
    _, sv, vt = np.linalg.svd(model.bd)
    null_tau = vt[sv <= 1e-9 * sv[0]].T  # torques that move nothing: internal forces
    uc, sc, _ = np.linalg.svd(model.cy)
    meas = uc[:, sc > 1e-9 * sc[0]]  # the measured subspace of the joint angles
    blocks = [np.eye(nx)] + [meas, meas] + [np.eye(n)] * (nc - 2)
    s = sl.block_diag(*blocks)
    start = s.shape[1] - (nc - 2) * n  # the integral and delayed-torque blocks follow
    drop = np.zeros((s.shape[1], (nc - 2) * null_tau.shape[1]))
    for k in range(nc - 2):
        rows = slice(start + k * n, start + (k + 1) * n)
        drop[rows, k * null_tau.shape[1] : (k + 1) * null_tau.shape[1]] = null_tau
    keep = sl.null_space(drop.T)
    info = {
        "full_states": size,
        "motion_states": keep.shape[1],
        "integral": integral,
        "internal_force_directions": null_tau.shape[1],
        "measured_directions": meas.shape[1],
    }
    return (s, s @ keep, s @ drop), info


def _affine_error(
    model: ContactStanceModel, robot: Robot, groups: tuple, lo: np.ndarray, hi: np.ndarray
) -> float:
    """Largest ``|A(mid) - (A(lo) + A(hi)) / 2| / |A|`` over each gain of each group."""
    centre = 0.5 * (lo + hi)
    worst = 0.0
    for k, j in itertools.product(range(len(groups)), range(3)):
        ends = np.array([centre, centre])
        ends[0, k, j], ends[1, k, j] = lo[k, j], hi[k, j]
        a = motion_loops(model, robot, groups, np.vstack([ends, centre[None]]))[0]
        gap = np.abs(a[2] - 0.5 * (a[0] + a[1])).max() / np.abs(a[2]).max()
        worst = max(worst, float(gap))
    return worst


def _centre_scaling(a_centre: np.ndarray) -> np.ndarray:
    """``L'`` with ``L L' = P_c``, the centre loop's Lyapunov matrix (``A' P A - P = -I``): in
    ``x' = L' x`` the centre loop contracts in the 2-norm, which conditions the SDP."""
    if np.abs(np.linalg.eigvals(a_centre)).max() >= 1.0:
        return np.eye(a_centre.shape[0])
    pc = sl.solve_discrete_lyapunov(a_centre.T, np.eye(a_centre.shape[0]))
    return np.linalg.cholesky(0.5 * (pc + pc.T)).T


def _lmi(
    scale: np.ndarray, mats: np.ndarray, payload: float, varying: tuple, solver: str
) -> tuple[LmiVerdict, np.ndarray | None]:
    """The verdict of one switching check and its ``P`` (scaled coordinates) or None."""
    t0 = time.perf_counter()
    scaled = scale @ mats @ np.linalg.inv(scale)
    radius = float(np.abs(np.linalg.eigvals(scaled)).max())
    if radius >= 1.0:
        return LmiVerdict(
            payload,
            varying,
            len(mats),
            radius,
            None,
            None,
            False,
            "a vertex loop is not Schur stable",
            time.perf_counter() - t0,
        ), None
    rho = 1.0 - DECAY_FRACTION * (1.0 - radius)
    p = common_lyapunov(scaled, rho, solver)
    bound = lyapunov_bound(p, scaled) if p is not None else None
    ok = bound is not None and bound < 1.0 - LYAPUNOV_BOUND_TOL
    method = f"sdp ({solver}), re-checked with numpy" if p is not None else "solver found no P"
    verdict = LmiVerdict(
        payload, varying, len(mats), radius, rho, bound, ok, method, time.perf_counter() - t0
    )
    return verdict, p if ok else None


def _all_at_once(
    scale: np.ndarray,
    mats: np.ndarray,
    found: list,
    payload: float,
    groups: tuple,
    sdp: bool,
    solver: str,
    say: Callable[[str], None],
) -> LmiVerdict:
    """All groups switching: the one-group ``P`` (and their mean) re-checked at every vertex."""
    t0 = time.perf_counter()
    scaled = scale @ mats @ np.linalg.inv(scale)
    radius = float(np.abs(np.linalg.eigvals(scaled)).max())
    cands = [*found, np.mean(found, axis=0)] if found else []
    bounds = [lyapunov_bound(p, scaled) for p in cands]
    best = min(bounds) if bounds else None
    ok = best is not None and radius < 1.0 and best < 1.0 - LYAPUNOV_BOUND_TOL
    method = (
        "one-group Lyapunov matrices and their mean, re-checked at every vertex "
        "(the full SDP over all vertices is not solved)"
        if cands
        else "no one-group Lyapunov matrix to re-check (the full SDP is not solved)"
    )
    rho = None
    if sdp and not ok and radius < 1.0:
        rho = 1.0 - DECAY_FRACTION * (1.0 - radius)
        p, best, used = cutting_plane_lyapunov(
            scaled,
            rho,
            solver,
            on_round=lambda n, b: say(f"  cutting planes: SDP on {n} vertices, bound {b:.8f}"),
        )
        ok = p is not None
        method = f"sdp on {used} of the vertices (cutting planes), re-checked at every vertex"
    return LmiVerdict(
        payload, groups, len(mats), radius, rho, best, ok, method, time.perf_counter() - t0
    )
