"""Switched-system certificate of a joint group's gain boxes: LMIs solved through cvxpy.

What it proves. Per plant ``p`` of each gait phase (``stance`` plants with the stance box,
``swing`` plants with the swing box) a matrix ``P_p > 0`` and a factor ``rho_p < 1`` with
``||A(K)||_{P_p} <= rho_p`` for *every* gain ``K`` in the box, where ``A(K)`` is the closed loop
of :func:`~toolkit.certify.switching.joint_closed_loops` (state ``[q, qdot, y_prev, v, I,
w_1..w_d]``, the same physical state in every mode, so that a switch keeps it). ``A`` is affine
in ``K`` for a fixed plant and an induced norm is convex, so the bound at the 8 box vertices
bounds the box: the gains may jump anywhere in the box at every sample (arbitrary switching,
hence also every per-decision rate bound). The vertex condition is the Schur-complement LMI
``[[rho^2 P, A_v' P], [P A_v, P]] >= 0``, linear in ``P`` for fixed ``rho``.

The gait. A joint alternates a stance phase (at least ``N`` samples) and a swing phase (at
least ``M``). ``A^N`` is not affine in ``K``, so the dwell is not checked on ``A^N``; instead
each phase contracts its own norm at every sample, ``||x_{k+N}||_{P_i} <= rho_i^N
||x_k||_{P_i}``, and a switch ``i -> j`` costs at most ``kappa_ij = lambda_max(P_j, P_i)`` in
the squared norm (``x' P_j x <= kappa_ij x' P_i x``). Any plant sequence ``i1 j1 i2 j2 ...``
then multiplies the squared norm by ``prod rho_i^{2N} kappa_ij rho_j^{2M} kappa_ji'`` and every
factor is below ``C = max_j (max_i rho_i^{2N} kappa_ij) (max_i' rho_j^{2M} kappa_ji')``: with
``C < 1`` every trajectory decays at least as ``gamma = C^(1 / (2 (N + M)))`` per sample (up
to a bounded transient within a cycle), for any gains in the boxes at every sample, any phase
durations of at least ``N`` and ``M`` samples (longer phases only shrink the bound; the rate
per sample is then at most ``max(gamma, rho_p)``), and any certified plant in each phase (the
plant may change at each phase switch, not within a phase). Every number is vertex-checkable with
numpy eigenvalues (:func:`verify_certificate`, in :mod:`toolkit.certify.lmi_certificate` with
:class:`SwitchingCertificate`, re-exported here); the solver only proposes the ``P``.

The SDP (:mod:`toolkit.certify.sdp`) couples the phases: stance ``P_i >= I``, swing
``P_i <= P_j <= a P_i`` for all pairs, ``a`` set by the target decay; the state is scaled by a
common Lyapunov matrix of the centre loops first, for conditioning.

The integral: ``Ki = 0`` freezes ``I``, an eigenvalue of exactly 1, so no decay can be proven
there. The box must have a positive Ki floor (a ToolkitInputError otherwise): the certificate
keeps the full state and covers ``Ki >= floor`` only. Not covered: torque saturation (the loop
is linear), contact timing other than phases of at least the stated durations, plants between
or beyond the certified ones, and plant changes within a phase.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from toolkit.certify.lmi_certificate import VERIFY_TOL, SwitchingCertificate, verify_certificate
from toolkit.certify.sdp import (
    box_vertices,
    cycle_bound,
    cycle_terms,
    p_norms,
    search_lyapunov,
    vertex_closed_loops,
)
from toolkit.certify.switching import common_norm
from toolkit.errors import ToolkitInputError
from toolkit.gait import TrotConfig
from toolkit.pid import PIDConfig
from toolkit.plants import PlantFamily

__all__ = [
    "VERIFY_TOL",
    "NoCertificateError",
    "SwitchingCertificate",
    "box_vertices",
    "certify_switching",
    "largest_certified_box",
    "trot_phase_samples",
    "verify_certificate",
    "vertex_closed_loops",
]

#: Rounds of plants added to the SDP before ``plants="all"`` gives up on a box.
_MAX_CUTS = 8


class NoCertificateError(ToolkitInputError):
    """No quadratic certificate was found for the boxes (they may still be stable).

    >>> raise NoCertificateError("no certificate for HFE")
    Traceback (most recent call last):
    ...
    toolkit.certify.lmi.NoCertificateError: no certificate for HFE
    """


def trot_phase_samples(trot: TrotConfig | None = None, dt: float = 0.001) -> dict[str, int]:
    """Whole samples in the stance and swing phases of a trot at control period ``dt``.

    ``trot`` defaults to :class:`~toolkit.gait.TrotConfig`'s defaults (Solo12's trot); a
    robot's own is ``TrotConfig.for_robot(robot)``.

    >>> trot_phase_samples()
    {'stance': 225, 'swing': 225}
    """
    t = trot or TrotConfig()
    dur = {"stance": t.duty * t.period, "swing": (1.0 - t.duty) * t.period}
    return {ph: int(np.floor(d / dt + 1e-9)) for ph, d in dur.items()}


def certify_switching(
    family: PlantFamily,
    boxes: Mapping[str, tuple[Sequence[float], Sequence[float]]],
    *,
    config: PIDConfig | None = None,
    phase_samples: Mapping[str, int] | None = None,
    decision_samples: int = 20,
    plants: str = "all",
    solver: str = "CLARABEL",
    bisection_steps: int = 6,
) -> SwitchingCertificate:
    """Find and verify a switched-system certificate for a group's phase boxes.

    Parameters
    ----------
    family : PlantFamily
        The group's plants; each phase of ``boxes`` takes ``family.phase(name)``.
    boxes : mapping
        ``"stance"`` and/or ``"swing"`` to ``(lower, upper)``, with ``lower[1] > 0`` (Ki floor).
        Pass the same box twice for an unscheduled set. Two phases certify the gait switching.
    config : PIDConfig, optional
        The discrete law (default: ``PIDConfig(dt=family.dt)``).
    phase_samples : mapping, optional
        Minimum samples per phase (default: :func:`trot_phase_samples` of the default
        :class:`~toolkit.gait.TrotConfig`, Solo12's trot: 225 at 1 kHz; for another robot pass
        its own, as :func:`~toolkit.certify.proof.switching_gain_set` does from its families).
    decision_samples : int
        Samples per agent decision (recorded: arbitrary switching covers every period).
    plants : {"all", "extreme"}
        ``"all"`` (default): every plant of the phase. The SDP starts from the extreme
        plants (least and greatest inertia and stiffness); each plant whose vertex bound or
        phase-switch factor breaks the proof joins it, up to :data:`_MAX_CUTS` rounds.
        ``"extreme"``: the extreme plants only (quick checks). The certificate covers the
        plants it lists, no others.
    solver : str
        A cvxpy SDP solver (``"CLARABEL"`` or ``"SCS"``).
    bisection_steps : int
        Halvings of the decay-rate interval after the first feasible point.

    Returns
    -------
    SwitchingCertificate
        Already verified by :func:`verify_certificate`.

    Raises
    ------
    NoCertificateError
        No certificate found (solver failure included).
    ToolkitInputError
        Bad boxes (a Ki floor of 0), an unknown phase or option.

    Examples
    --------
    >>> from toolkit.plants import JointPlant
    >>> fam = PlantFamily("KFE", (JointPlant("KFE", "j", "swing", 0.002, 0.12, 2e-3, 0.0,
    ...                                      0.001),), dt=0.001)
    >>> cert = certify_switching(fam, {"swing": ((3.0, 1.0, 0.3), (3.2, 1.2, 0.32))})
    >>> bool(cert.rho < 1), cert.switching["gains"]
    (True, 'arbitrary in the box at every sample')
    """
    cfg = config or PIDConfig(dt=family.dt)
    problem = _setup(family, boxes, cfg, phase_samples, plants)
    start = time.perf_counter()
    if problem["stable"]:
        r, r_inv = problem["scale"]
        # Active set: the SDP sees the extreme plants first; every listed plant is then
        # checked, and the ones that break the bound join the SDP (cutting planes), so a
        # certificate of "all" plants costs a few small SDPs, not one with 116 matrices.
        active = {ph: list(ix) for ph, ix in problem["ext"].items()}
        for _ in range(_MAX_CUTS + 1):
            scaled = {ph: r @ problem["all"][ph][ix] @ r_inv for ph, ix in active.items()}
            found = search_lyapunov(scaled, problem["samples"], solver=solver,
                                    steps=bisection_steps)  # fmt: skip
            if found is None:
                break
            lyap = _cover(problem, found)
            try:
                cert = _certificate(problem, lyap, cfg, decision_samples, solver, start)
            except NoCertificateError:
                if not _add_violators(problem, lyap, active):
                    break
                continue
            verify_certificate(cert)
            return cert
    raise NoCertificateError(
        f"no switching certificate for {family.group} boxes "
        + ", ".join(f"{ph} {_fmt(*b)}" for ph, b in problem["boxes"].items())
    )


def largest_certified_box(
    family: PlantFamily,
    boxes: Mapping[str, tuple[Sequence[float], Sequence[float]]],
    nominal: Mapping[str, Sequence[float]],
    *,
    ki_floor: float = 0.2,
    steps: int = 6,
    tried: list[tuple[float, float | None]] | None = None,
    **options: Any,
) -> tuple[float, SwitchingCertificate | None]:
    """The largest scale ``s`` in ``[0, 1]`` of the boxes about an anchor that certifies.

    Each phase's box first gets the Ki floor ``ki_floor * upper Ki``; its anchor is the
    nominal gains clipped into that floored box; the scaled box spans
    ``anchor + s (lower - anchor)`` to ``anchor + s (upper - anchor)``, the same ``s`` for
    every phase. Bisection on ``s`` (``steps`` halvings) after trying ``s = 1``.

    Parameters
    ----------
    family, boxes : as for :func:`certify_switching`
    nominal : mapping
        ``phase -> (Kp, Ki, Kd)``.
    ki_floor : float
        Fraction of each box's upper Ki that becomes its lower Ki, in ``(0, 1)``.
    steps : int
    tried : list, optional
        Appended with ``(scale, decay rate or None)`` for every scale tried, in order: the
        trade-off between box size and proven decay that the search saw.
    **options
        Passed to :func:`certify_switching`.

    Returns
    -------
    (float, SwitchingCertificate or None)
        The scale and its certificate; ``(0.0, None)`` when even ``s = 0`` (the anchor alone)
        fails.

    Examples
    --------
    >>> from toolkit.plants import JointPlant
    >>> fam = PlantFamily("KFE", (JointPlant("KFE", "j", "swing", 0.002, 0.12, 2e-3, 0.0,
    ...                                      0.001),), dt=0.001)
    >>> s, cert = largest_certified_box(fam, {"swing": ((3, 0, 0.3), (3.2, 2, 0.32))},
    ...                                 {"swing": (3.1, 1, 0.31)}, steps=1)
    >>> s
    1.0
    """
    if not (0.0 < ki_floor < 1.0):
        raise ToolkitInputError(f"ki_floor must lie in (0, 1), got {ki_floor}")
    floored, anchor = {}, {}
    for ph, box in boxes.items():
        lo, hi = np.array(box[0], dtype=float), np.array(box[1], dtype=float)
        lo[1] = max(lo[1], ki_floor * hi[1])
        if lo[1] <= 0.0:
            raise ToolkitInputError(f"{ph} box has upper Ki 0: no positive Ki floor exists")
        floored[ph] = (lo, hi)
        anchor[ph] = np.clip(np.asarray(nominal[ph], dtype=float), lo, hi)

    def attempt(s: float) -> SwitchingCertificate | None:
        scaled = {
            ph: (anchor[ph] + s * (lo - anchor[ph]), anchor[ph] + s * (hi - anchor[ph]))
            for ph, (lo, hi) in floored.items()
        }
        try:
            cert = certify_switching(family, scaled, **options)
        except NoCertificateError:
            cert = None
        if tried is not None:
            tried.append((float(s), None if cert is None else float(cert.rho)))
        return cert

    best = attempt(1.0)
    if best is not None:
        return 1.0, best
    lo_s, hi_s, best = 0.0, 1.0, attempt(0.0)
    if best is None:
        return 0.0, None
    for _ in range(int(steps)):
        mid = 0.5 * (lo_s + hi_s)
        cert = attempt(mid)
        if cert is None:
            hi_s = mid
        else:
            lo_s, best = mid, cert
    return lo_s, best


# ---------------------------------------------------------------------------- internals
def _fmt(lo: ArrayLike, hi: ArrayLike) -> str:
    pairs = zip(np.ravel(lo), np.ravel(hi), strict=True)
    return "[" + ", ".join(f"{a:.4g}..{b:.4g}" for a, b in pairs) + "]"


def _setup(
    family: PlantFamily,
    boxes: Mapping[str, Any],
    cfg: PIDConfig,
    phase_samples: Mapping[str, int] | None,
    plants: str,
) -> dict[str, Any]:
    """Validated boxes, chosen plants, vertex loops and their common scaling."""
    if not boxes or set(boxes) - {"stance", "swing"}:
        raise ToolkitInputError(f"boxes must be keyed by 'stance'/'swing', got {list(boxes)}")
    if plants not in ("extreme", "all"):
        raise ToolkitInputError(f"plants must be 'extreme' or 'all', got {plants!r}")
    order = [ph for ph in ("stance", "swing") if ph in boxes]
    samples = dict(phase_samples or trot_phase_samples(dt=cfg.dt))
    out: dict[str, Any] = {"group": family.group, "plants": {}, "mats": {}}
    out.update(boxes={}, all={}, ext={}, keep={})
    for ph in order:
        lo, hi = (np.asarray(x, dtype=float) for x in boxes[ph])
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(np.isfinite([lo, hi])):
            raise ToolkitInputError(f"{ph} box must be two finite (Kp, Ki, Kd) triples")
        if np.any(lo > hi) or np.any(lo < 0):
            raise ToolkitInputError(f"{ph} box must have 0 <= lower <= upper, got {_fmt(lo, hi)}")
        if lo[1] <= 0:
            raise ToolkitInputError(
                f"{ph} box of {family.group} needs a positive Ki floor (Ki = 0 holds the "
                "integral: eigenvalue 1, no decay to prove)"
            )
        if ph not in samples or int(samples[ph]) < 1:
            raise ToolkitInputError(f"phase_samples lacks a positive count for {ph}")
        sub = family.phase(ph)
        if len(sub) == 0:
            raise ToolkitInputError(f"{family.group} has no {ph} plants")
        ext = sorted({int(f(a)) for f in (np.argmin, np.argmax)
                      for a in (sub.inertia, sub.stiffness)})  # fmt: skip
        rows = tuple(
            (sub.labels[i], float(sub.inertia[i]), float(sub.damping[i]), float(sub.stiffness[i]))
            for i in range(len(sub))
        )
        out["boxes"][ph] = (tuple(map(float, lo)), tuple(map(float, hi)))
        keep = ext if plants == "extreme" else list(range(len(sub)))
        out["all"][ph] = vertex_closed_loops(rows, lo, hi, cfg)
        out["ext"][ph], out["keep"][ph] = ext, keep
        out["plants"][ph], out["mats"][ph] = tuple(rows[i] for i in keep), out["all"][ph][keep]
    out["samples"] = {ph: int(samples[ph]) for ph in order}
    out["stable"] = all(np.abs(np.linalg.eigvals(m)).max() < 1.0 for m in out["mats"].values())
    if out["stable"]:
        centre = [out["all"][ph][i].mean(axis=1) for ph, i in out["ext"].items()]  # affine
        low = np.linalg.cholesky(common_norm(np.concatenate(centre)))
        out["scale"] = (low.T, np.linalg.inv(low.T))  # x~ = R x, A~ = R A R^-1
    return out


def _cover(problem: dict[str, Any], found: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Solved matrices back in the physical state; each plant takes the one that suits it best."""
    r = problem["scale"][0]
    back = {ph: r.T @ p @ r for ph, p in found.items()}
    # One scale for all: relative scales across plants and phases carry the coupling.
    top = max(float(np.abs(p).max()) for p in back.values())
    lyap = {}
    for ph, p in back.items():
        p = p / top
        mats, k = problem["mats"][ph], p.shape[0]
        tried = p_norms({ph: np.repeat(p[:, None], mats.shape[0], 1).reshape(-1, *p.shape[1:])},
                        {ph: np.tile(mats, (k, 1, 1, 1))}, problem["group"])[0][ph]  # fmt: skip
        lyap[ph] = p[np.argmin(tried.reshape(k, -1), axis=0)]
    return lyap


def _add_violators(
    problem: dict[str, Any], lyap: dict[str, np.ndarray], active: dict[str, list[int]]
) -> bool:
    """Add to ``active`` the plants that break the proof under ``lyap``; False if none is new.

    Per phase the plant of largest vertex factor ``rho_p`` and, for two phases, the stance
    and swing plants of the largest cycle term of :func:`~toolkit.certify.sdp.cycle_bound`.
    """
    rho, _, chol = p_norms(lyap, problem["mats"], f"certificate of {problem['group']}")
    worst = {ph: {int(np.argmax(r))} for ph, r in rho.items()}
    if len(rho) == 2:
        st, sw = cycle_terms(list(rho), rho, chol, problem["samples"])
        j = int(np.argmax(st.max(axis=0) * sw.max(axis=1)))
        worst["stance"] |= {int(np.argmax(st[:, j])), int(np.argmax(sw[j]))}
        worst["swing"].add(j)
    grew = False
    for ph, rows in worst.items():
        new = {problem["keep"][ph][i] for i in rows} - set(active[ph])
        if new:
            active[ph] = sorted(set(active[ph]) | new)
            grew = True
    return grew


def _certificate(
    problem: dict[str, Any],
    lyap: Any,
    cfg: PIDConfig,
    decision_samples: int,
    solver: str,
    start: float,
) -> SwitchingCertificate:
    name = f"certificate of {problem['group']}"
    rho, norms, chol = p_norms(lyap, problem["mats"], name)
    # The stored factors are the measured ones, nudged up by far less than VERIFY_TOL so that
    # a re-computation on another machine (rounding ~1e-13) still lies below them.
    phase_rho = {ph: r * (1 + 1e-12) for ph, r in rho.items()}
    phases = list(problem["mats"])
    c, gamma = cycle_bound(phases, phase_rho, chol, problem["samples"])
    if gamma >= 1.0 or max(float(r.max()) for r in phase_rho.values()) >= 1.0:
        raise NoCertificateError(
            f"solver's matrices for {problem['group']} do not verify (decay {gamma:.9g})"
        )
    residuals = {}
    for ph in phases:
        r2 = (phase_rho[ph] ** 2)[:, None]
        s = norms[ph] ** 2  # eigenvalues of [[r^2 I, B'], [B, I]]: ((r^2+1) - sqrt(...)) / 2
        residuals[ph] = 0.5 * ((r2 + 1) - np.sqrt((r2 - 1) ** 2 + 4 * s))
    floor = {ph: problem["boxes"][ph][0][1] for ph in phases}
    switching = {
        "gains": "arbitrary in the box at every sample",
        "decision_samples": int(decision_samples),
        "phase_samples": dict(problem["samples"]),
        "phase_durations": "at least phase_samples" if len(phases) == 2 else "single phase",
        "plants": "any listed plant per phase, may change at phase switches, not within",
        "ki_floor": floor,
    }
    return SwitchingCertificate(
        group=problem["group"],
        boxes=dict(problem["boxes"]),
        plants=dict(problem["plants"]),
        config=cfg,
        lyapunov=lyap,
        phase_rho=phase_rho,
        cycle_factor=c * (1 + 1e-12) if len(phases) == 2 else 0.0,
        rho=gamma,
        switching=switching,
        solver=solver,
        solve_seconds=round(time.perf_counter() - start, 3),
        residuals=residuals,
    )
