"""``||A||_P``, the numpy re-check behind every certificate, computed once (toolkit.certify.sdp)."""

from __future__ import annotations

import numpy as np
from numpy.testing import assert_allclose
from scipy.linalg import eigh

from toolkit.certify.sdp import cutting_plane_lyapunov, lyapunov_bound, p_norms


def _reference_norm(p: np.ndarray, a: np.ndarray) -> float:
    """``||A||_P = sqrt(max eig(A' P A, P))``: the definition, by a generalised eigenproblem."""
    return float(np.sqrt(eigh(a.T @ p @ a, p, eigvals_only=True).max()))


def test_lyapunov_bound_is_the_p_norm_on_badly_scaled_matrices() -> None:
    rng = np.random.default_rng(7)
    n = 6
    scale = np.diag(10.0 ** rng.uniform(-3, 3, n))  # the conditioning of real joint states
    m = rng.normal(size=(n, n))
    p = scale @ (m @ m.T + n * np.eye(n)) @ scale
    mats = 0.3 * rng.normal(size=(5, n, n))
    want = max(_reference_norm(p, a) for a in mats)
    assert_allclose(lyapunov_bound(p, mats), want, rtol=1e-8)
    # the per-phase re-check of the switching certificates gives the same numbers
    _, norms, _ = p_norms({"s": p[None]}, {"s": mats[None]}, "x")
    assert_allclose(norms["s"][0], [_reference_norm(p, a) for a in mats], rtol=1e-8)


def test_lyapunov_bound_is_inf_for_a_matrix_that_is_not_positive_definite() -> None:
    mats = np.array([0.5 * np.eye(2)])
    assert lyapunov_bound(np.diag([1.0, -1.0]), mats) == float("inf")
    assert lyapunov_bound(np.array([[1.0, 2.0], [2.0, 1.0]]), mats) == float("inf")


def test_cutting_plane_certifies_only_what_its_bound_holds_at_every_vertex() -> None:
    a = np.array([[[0.5, 0.4], [0.0, 0.5]], [[0.5, 0.0], [0.4, 0.5]], [[0.6, 0.0], [0.0, 0.6]]])
    rounds: list[tuple[int, float]] = []
    p, bound, used = cutting_plane_lyapunov(
        a, 0.95, add=1, on_round=lambda k, b: rounds.append((k, b))
    )
    assert p is not None and used <= 3
    assert_allclose(bound, lyapunov_bound(p, a))
    assert bound < 1 and rounds[-1] == (used, bound)
    # a vertex with spectral radius above 1 has no common Lyapunov matrix
    p, _, _ = cutting_plane_lyapunov(np.concatenate([a, [1.05 * np.eye(2)]]), 0.95, add=1)
    assert p is None
