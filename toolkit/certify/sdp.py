"""The semidefinite programs behind :mod:`toolkit.certify.lmi`, through cvxpy.

For fixed per-phase factors ``rho`` the conditions are LMIs in the Lyapunov matrices:
``rho^2 P - A_v' P A_v >= 0`` at every vertex ``v`` (equivalent, for ``P > 0``, to the Schur
form ``[[rho^2 P, A_v' P], [P A_v, P]] >= 0``, at half the cone size; ``A' P A`` is matrix
convex in ``A``, so the vertices cover the box either way), ``P_i >= I`` for the first phase
and ``P_i <= P_j <= a P_i`` between the two phases (for more than 4 x 4 plants through two
shared matrices, ``P_i <= Q <= P_j`` and ``P_j <= Q2 <= a P_i``, which imply it).
``A_v' P A_v`` enters as ``kron(A_v', A_v') vec(P)`` with the Kronecker factor a cvxpy
parameter, so each program is compiled once per shape (DPP) and re-solved for every box,
factor and decay rate. The solver's
answer is a proposal only: :func:`toolkit.certify.lmi.verify_certificate` re-checks it with
:func:`p_norms` and :func:`cycle_bound`, numpy only.
"""

from __future__ import annotations

import functools
import itertools
import warnings
from collections.abc import Callable, Mapping, Sequence

import cvxpy as cp
import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import eigh

from toolkit.certify.switching import joint_closed_loops
from toolkit.errors import ToolkitInputError
from toolkit.pid import PIDConfig

__all__ = [
    "LYAPUNOV_BOUND_TOL",
    "LyapunovProgram",
    "box_vertices",
    "common_lyapunov",
    "cutting_plane_lyapunov",
    "cycle_bound",
    "cycle_terms",
    "lyapunov_bound",
    "p_norms",
    "search_lyapunov",
    "vertex_closed_loops",
]

#: ``||A_v||_P`` below ``1 - LYAPUNOV_BOUND_TOL`` certifies: the numpy re-check of a common
#: Lyapunov matrix (:func:`lyapunov_bound`, :func:`cutting_plane_lyapunov`).
LYAPUNOV_BOUND_TOL = 1e-9

#: Phase contraction factors tried, as fractions of the distance from 1 to the vertex radius.
_RHO_FRACTIONS = (0.5, 0.2, 0.8)


def box_vertices(lower: ArrayLike, upper: ArrayLike) -> np.ndarray:
    """The 8 corners ``(Kp, Ki, Kd)`` of a box, in lexicographic order.

    >>> box_vertices((1, 2, 3), (4, 5, 6))[[0, -1]].tolist()
    [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]
    """
    lo, hi = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    return np.array(list(itertools.product(*zip(lo, hi, strict=True))))


def vertex_closed_loops(
    plants: Sequence[tuple[str, float, float, float]],
    lower: ArrayLike,
    upper: ArrayLike,
    config: PIDConfig,
) -> np.ndarray:
    """Closed loops at every box vertex for every plant: ``(M, 8, n, n)``.

    >>> a = vertex_closed_loops([("j", 0.002, 2e-3, 0.12)], (3, 1, 0.3), (4, 2, 0.4),
    ...                         PIDConfig(dt=0.001))
    >>> a.shape
    (1, 8, 6, 6)
    """
    v = box_vertices(lower, upper)
    out = [joint_closed_loops(j, b, k, v, config, integral=True) for _, j, b, k in plants]
    return np.array(out)


class LyapunovProgram:
    """One SDP of a given shape: phases, plants per phase, state size, vertex count.

    Parameters
    ----------
    counts : tuple of (str, int)
        ``(phase, plants)`` in switching order (one or two phases).
    n : int
        State size.
    vertices : int
        Vertices per box.

    Examples
    --------
    >>> prog = LyapunovProgram((("swing", 1),), 2, 2)
    >>> a = np.array([[[[0.5, 0.1], [0.0, 0.4]], [[0.4, 0.0], [0.1, 0.5]]]])
    >>> p = prog.solve({"swing": a}, {"swing": 0.7}, 0.7, {"swing": 10}, "CLARABEL")
    >>> bool(np.linalg.eigvalsh(p["swing"][0]).min() > 0.99)
    True
    """

    def __init__(self, counts: tuple[tuple[str, int], ...], n: int, vertices: int) -> None:
        self.phases = [ph for ph, _ in counts]
        eye = np.eye(n)
        self.r2 = {ph: cp.Parameter(nonneg=True) for ph in self.phases}
        self.a = cp.Parameter(nonneg=True)
        self.kron: dict[str, list[list[cp.Parameter]]] = {}
        self.p: dict[str, list[cp.Variable]] = {}
        cons = []
        for ph, m in counts:
            self.p[ph] = [cp.Variable((n, n), symmetric=True) for _ in range(m)]
            self.kron[ph] = [
                [cp.Parameter((n * n, n * n)) for _ in range(vertices)] for _ in range(m)
            ]
            for var, ks in zip(self.p[ph], self.kron[ph], strict=True):
                for k in ks:
                    apa = cp.reshape(k @ cp.vec(var, order="F"), (n, n), order="F")
                    gap = self.r2[ph] * var - apa
                    cons.append(0.5 * (gap + gap.T) >> 0)
        first = self.p[self.phases[0]]
        cons += [v >> eye for v in first]
        if len(self.phases) == 2:
            second = self.p[self.phases[1]]
            if len(first) * len(second) <= 16:
                for pi, pj in itertools.product(first, second):
                    cons += [pj - pi >> 0, self.a * pi - pj >> 0]
            else:  # P_i <= Q <= P_j and P_j <= Q2 <= a P_i: linear in the plant count
                q, q2 = (cp.Variable((n, n), symmetric=True) for _ in range(2))
                cons += [q - pi >> 0 for pi in first] + [pj - q >> 0 for pj in second]
                cons += [q2 - pj >> 0 for pj in second] + [self.a * pi - q2 >> 0 for pi in first]
        total = sum(cp.trace(v) for vs in self.p.values() for v in vs)
        self.problem = cp.Problem(cp.Minimize(total), cons)

    def solve(
        self,
        mats: Mapping[str, np.ndarray],
        rho: Mapping[str, float],
        gamma: float,
        samples: Mapping[str, int],
        solver: str,
    ) -> dict[str, np.ndarray] | None:
        """Lyapunov matrices ``phase -> (M, n, n)`` for the vertex loops ``mats``, or ``None``.

        ``rho`` are the phase factors, ``gamma`` the decay per sample over a gait cycle of
        ``samples`` (two phases; ignored for one), which fixes the coupling factor ``a``.
        """
        for ph in self.phases:
            self.r2[ph].value = float(rho[ph]) ** 2
            for ks, verts in zip(self.kron[ph], mats[ph], strict=True):
                for k, av in zip(ks, verts, strict=True):
                    k.value = np.kron(av.T, av.T)
        if len(self.phases) == 2:
            log_a = 2 * sum(samples[ph] * (np.log(gamma) - np.log(rho[ph])) for ph in self.phases)
            if log_a < 0:
                return None  # P_i <= P_j <= a P_i needs a >= 1
            self.a.value = float(np.exp(log_a))
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # "inaccurate": the answer is re-checked anyway
                self.problem.solve(solver=solver)
        except cp.error.SolverError:
            return None
        if self.problem.status not in ("optimal", "optimal_inaccurate"):
            return None
        out = {}
        for ph in self.phases:
            p = np.array([v.value for v in self.p[ph]])
            if not np.all(np.isfinite(p)):
                return None
            out[ph] = 0.5 * (p + p.transpose(0, 2, 1))
        return out


def common_lyapunov(mats: np.ndarray, rho: float, solver: str = "CLARABEL") -> np.ndarray | None:
    """``P >= I`` of least trace with ``rho^2 P - A_v' P A_v >= 0`` for every ``A_v``, or None.

    A proposal only: check it with :func:`lyapunov_bound`.

    >>> a = np.array([[[0.5, 0.4], [0.0, 0.5]], [[0.5, 0.0], [0.4, 0.5]]])
    >>> p = common_lyapunov(a, 0.95)
    >>> bool(lyapunov_bound(p, a) < 0.95 + 1e-6)
    True
    """
    n = mats.shape[-1]
    p = cp.Variable((n, n), symmetric=True)
    cons = [p >> np.eye(n)]
    for av in mats:
        gap = rho**2 * p - av.T @ p @ av
        cons.append(0.5 * (gap + gap.T) >> 0)
    prob = cp.Problem(cp.Minimize(cp.trace(p)), cons)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "inaccurate" answers are re-checked anyway
            prob.solve(solver=solver)
    except cp.error.SolverError:
        return None
    if prob.status not in ("optimal", "optimal_inaccurate") or p.value is None:
        return None
    out = 0.5 * (p.value + p.value.T)
    return out if np.all(np.isfinite(out)) else None


def cutting_plane_lyapunov(
    mats: np.ndarray,
    rho: float,
    solver: str = "CLARABEL",
    *,
    add: int = 8,
    rounds: int = 25,
    on_round: Callable[[int, float], None] | None = None,
) -> tuple[np.ndarray | None, float | None, int]:
    """:func:`common_lyapunov` on a growing subset of ``mats``: the ``add`` vertices of largest
    ``||A_v||_P`` join the subset until ``P`` holds at every vertex (:func:`lyapunov_bound`).

    ``mats`` should be conditioned (scaled as :func:`contact_certificate` does): a small subset's
    SDP is otherwise easily beyond the solver. Returns ``(P, bound, vertices used)``; ``P`` is
    None where the subset's SDP fails or
    ``rounds`` pass without a ``P`` that holds everywhere (``bound`` is then the last one's).
    ``on_round(vertices used, bound)`` is called after each round's SDP (progress of a long
    search: one round of a 36-state loop takes minutes).

    >>> a = np.array([[[0.5, 0.4], [0.0, 0.5]], [[0.5, 0.0], [0.4, 0.5]], [[0.6, 0.0], [0.0, 0.6]]])
    >>> p, bound, used = cutting_plane_lyapunov(a, 0.95, add=1)
    >>> bool(bound < 1), used <= 3
    (True, True)
    """
    radius = np.abs(np.linalg.eigvals(mats)).max(axis=-1)
    active = list(np.argsort(-radius)[:add])
    bound = None
    for _ in range(int(rounds)):
        p = common_lyapunov(mats[active], rho, solver)
        if p is None:
            return None, bound, len(active)
        norms = _vertex_p_norms(p, mats)
        bound = float(norms.max())
        if on_round is not None:
            on_round(len(active), bound)
        if bound < 1.0 - LYAPUNOV_BOUND_TOL:
            return p, bound, len(active)
        worst = [int(i) for i in np.argsort(-norms) if i not in active]
        active += [i for i in worst[:add] if norms[i] >= 1.0 - LYAPUNOV_BOUND_TOL] or worst[:1]
    return None, bound, len(active)


def lyapunov_bound(p: np.ndarray, mats: np.ndarray) -> float:
    """``max_v ||A_v||_P`` for one ``P`` over a stack ``mats`` (numpy, :func:`_p_transform`);
    inf if ``P`` is not positive definite.

    >>> lyapunov_bound(np.eye(2), np.array([np.diag([0.5, 0.2])]))
    0.5
    """
    return float(_vertex_p_norms(p, mats).max())


def _vertex_p_norms(p: np.ndarray, mats: np.ndarray) -> np.ndarray:
    """Every ``||A_v||_P`` of one ``P`` (symmetrised), shape ``mats.shape[:-2]``; all inf if
    ``P`` is not positive definite."""
    sym = 0.5 * (p + p.T)
    try:
        if np.any(np.diagonal(sym) <= 0):
            raise np.linalg.LinAlgError  # a positive definite P has a positive diagonal
        b = _p_transform(sym[None], np.asarray(mats, dtype=float)[None])[0]
    except np.linalg.LinAlgError:
        return np.full(np.shape(mats)[:-2], np.inf)
    return np.linalg.norm(b, 2, axis=(-2, -1))


def _p_transform(p: np.ndarray, a: np.ndarray) -> np.ndarray:
    """``B = L' A~ L^-T`` with ``||A||_P = ||B||_2``: ``p`` is ``(k, n, n)``, ``a``
    ``(k, m, n, n)`` (``m`` matrices per ``P``).

    The one computation of ``||A||_P``. A Jacobi equilibration first (``D = diag(P)^-1/2``,
    ``P~ = D P D = L L'``, ``A~ = D^-1 A D``; the norm is invariant) keeps the Cholesky factor
    of a badly scaled ``P`` accurate. Raises ``numpy.linalg.LinAlgError`` where a ``P`` is not
    positive definite.
    """
    d = 1.0 / np.sqrt(np.abs(np.diagonal(p, axis1=1, axis2=2)))
    low = np.linalg.cholesky(p * d[:, :, None] * d[:, None, :])
    ad = a * d[:, None, None, :] / d[:, None, :, None]
    lt = np.swapaxes(low, 1, 2)[:, None]
    return np.swapaxes(np.linalg.solve(low[:, None], np.swapaxes(lt @ ad, 2, 3)), 2, 3)


@functools.lru_cache(maxsize=8)
def _program(counts: tuple[tuple[str, int], ...], n: int, vertices: int) -> LyapunovProgram:
    return LyapunovProgram(counts, n, vertices)


def search_lyapunov(
    mats: Mapping[str, np.ndarray],
    samples: Mapping[str, int],
    *,
    solver: str = "CLARABEL",
    steps: int = 4,
) -> dict[str, np.ndarray] | None:
    """Lyapunov matrices of the fastest decay found, by bisection on the decay rate.

    One phase: bisection on ``rho`` itself. Two phases: a grid of phase factors (each a
    fraction of the way from 1 to the phase's largest vertex spectral radius) at every decay
    rate, the grid point that worked last tried first; the first rate tried is just below 1
    (``NoCertificate`` there ends the search), then ``steps`` halvings towards the lower
    bound ``(r_st^N r_sw^M)^(1/(N+M))`` that no quadratic certificate can beat.

    Parameters
    ----------
    mats : mapping
        ``phase -> (M, V, n, n)`` vertex closed loops (scaled for conditioning).
    samples : mapping
        ``phase -> samples`` per phase.
    solver : str
    steps : int

    Returns
    -------
    dict or None
        ``phase -> (M, n, n)`` in the coordinates of ``mats``; ``None`` when no vertex loop is
        Schur stable enough or the solver finds nothing.

    Examples
    --------
    >>> a = np.array([[[[0.5, 0.1], [0.0, 0.4]], [[0.4, 0.0], [0.1, 0.5]]]])
    >>> p = search_lyapunov({"swing": a}, {"swing": 10}, steps=2)
    >>> p["swing"].shape
    (1, 2, 2)
    """
    phases = list(mats)
    radius = {ph: float(np.abs(np.linalg.eigvals(mats[ph])).max()) for ph in phases}
    if max(radius.values()) >= 1.0:
        return None
    m0 = mats[phases[0]]
    prog = _program(tuple((ph, mats[ph].shape[0]) for ph in phases), m0.shape[-1], m0.shape[1])
    combos = list(itertools.product(_RHO_FRACTIONS, repeat=len(phases)))

    def attempt(gamma: float, tries: int) -> dict[str, np.ndarray] | None:
        if len(phases) == 1:
            return prog.solve(mats, {phases[0]: gamma}, gamma, samples, solver)
        for fr in combos[:tries]:
            rho = {ph: 1.0 - f * (1.0 - radius[ph]) for ph, f in zip(phases, fr, strict=True)}
            sol = prog.solve(mats, rho, gamma, samples, solver)
            if sol is not None:
                combos.remove(fr)
                combos.insert(0, fr)
                return sol
        return None

    total = sum(samples[ph] for ph in phases)
    lo = float(np.exp(sum(samples[ph] * np.log(radius[ph]) for ph in phases) / total))
    if len(phases) == 1:
        lo = radius[phases[0]]
    hi = 1.0 - 1e-3 * (1.0 - lo)  # the weakest decay worth proving
    best = attempt(hi, len(combos))
    if best is None:
        return None
    for _ in range(int(steps)):
        mid = 0.5 * (lo + hi)
        sol = attempt(mid, 3)  # a failed rate tries only the likeliest factors
        if sol is None:
            lo = mid
        else:
            hi, best = mid, sol
    return best


def p_norms(
    lyapunov: Mapping[str, np.ndarray], matrices: Mapping[str, np.ndarray], name: str
) -> tuple[dict, dict, dict]:
    """Per phase: ``max_v ||A_v||_P`` per plant, every ``||A_v||_P``, and ``(P, B)``.

    Numpy only (no solver, :func:`_p_transform`): ``||A||_P = ||L' A L^-T||_2`` with
    ``P = L L'`` (Cholesky) after a Jacobi equilibration of ``P``. A malformed or indefinite
    ``P`` is a ToolkitInputError naming ``name``.

    >>> rho, _, _ = p_norms({"s": np.eye(2)[None]}, {"s": np.diag([0.5, 0.2])[None, None]}, "x")
    >>> rho["s"].tolist()
    [0.5]
    """
    rho, norms, chol = {}, {}, {}
    for ph, mats in matrices.items():
        p = np.asarray(lyapunov[ph], dtype=float)
        a = np.asarray(mats, dtype=float)
        if p.ndim != 3 or p.shape[0] != a.shape[0] or p.shape[1:] != a.shape[2:]:
            raise ToolkitInputError(f"{name}: {ph} Lyapunov matrices have shape {p.shape}")
        if not (np.all(np.isfinite(p)) and np.allclose(p, p.transpose(0, 2, 1), rtol=1e-12)):
            raise ToolkitInputError(f"{name}: {ph} Lyapunov matrices are not finite symmetric")
        try:
            b = _p_transform(p, a)
        except np.linalg.LinAlgError:
            msg = f"{name}: a {ph} Lyapunov matrix is not positive definite"
            raise ToolkitInputError(msg) from None
        norms[ph] = np.linalg.norm(b, 2, axis=(2, 3))
        rho[ph] = norms[ph].max(axis=1)
        chol[ph] = (p, b)
    return rho, norms, chol


def cycle_bound(
    phases: Sequence[str], rho: Mapping, chol: Mapping, samples: Mapping[str, int]
) -> tuple[float, float]:
    """``C`` and the decay per sample (two phases), or ``(0, max rho)`` (one).

    ``rho`` and ``chol`` as from :func:`p_norms`; ``kappa`` are generalised eigenvalues.

    >>> half = np.full((1, 1, 1, 1), 0.5)
    >>> rho, _, ch = p_norms({"a": np.eye(1)[None], "b": 2 * np.eye(1)[None]},
    ...                      {"a": half, "b": half}, "x")
    >>> c, gamma = cycle_bound(["a", "b"], rho, ch, {"a": 1, "b": 1})  # (0.25 * 2) (0.25 / 2)
    >>> round(c, 12), round(gamma, 12)
    (0.0625, 0.5)
    """
    if len(phases) == 1:
        return 0.0, float(rho[phases[0]].max())
    w_ij, w_ji = cycle_terms(phases, rho, chol, samples)
    c = float(np.max(w_ij.max(axis=0) * w_ji.max(axis=1)))
    return c, float(c ** (1.0 / (2 * sum(samples.values()))))


def cycle_terms(
    phases: Sequence[str], rho: Mapping, chol: Mapping, samples: Mapping[str, int]
) -> tuple[np.ndarray, np.ndarray]:
    """The factors of :func:`cycle_bound` for two phases ``(i, j)``: ``w_ij[a, b]``, a phase
    ``i`` on plant ``a`` then the switch to plant ``b`` of ``j``, and ``w_ji[b, a]`` back.

    >>> half = np.full((1, 1, 1, 1), 0.5)
    >>> rho, _, ch = p_norms({"a": np.eye(1)[None], "b": 2 * np.eye(1)[None]},
    ...                      {"a": half, "b": half}, "x")
    >>> [w.round(12).tolist() for w in cycle_terms(["a", "b"], rho, ch, {"a": 1, "b": 1})]
    [[[0.5]], [[0.125]]]
    """
    (i_ph, j_ph) = phases
    pi, pj = chol[i_ph][0], chol[j_ph][0]
    k_ij = np.array([[eigh(b, a, eigvals_only=True)[-1] for b in pj] for a in pi])
    k_ji = np.array([[eigh(b, a, eigvals_only=True)[-1] for b in pi] for a in pj])
    w_ij = rho[i_ph][:, None] ** (2 * samples[i_ph]) * k_ij  # stance i, then swing j
    w_ji = rho[j_ph][:, None] ** (2 * samples[j_ph]) * k_ji  # swing j, then stance i'
    return w_ij, w_ji
