"""The switched-system certificate of :mod:`toolkit.certify.lmi` and its solver-free check.

:class:`SwitchingCertificate` holds what :func:`toolkit.certify.lmi.certify_switching` found:
per plant a Lyapunov matrix ``P_p`` and factor ``rho_p``, the phase-switch bound ``C`` and the
decay rate. :func:`verify_certificate` re-derives every one of those numbers with numpy from
the certificate's own plants, boxes and law (the module docstring of :mod:`toolkit.certify.lmi`
states the argument); the solver only proposed the matrices, so a certificate is trusted only
after this check. Kept apart from the search so that the artefact and its check read on their own.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from toolkit.certify.sdp import cycle_bound, p_norms, vertex_closed_loops
from toolkit.errors import ToolkitInputError
from toolkit.pid import PIDConfig

__all__ = ["VERIFY_TOL", "SwitchingCertificate", "verify_certificate"]

#: Relative tolerance of :func:`verify_certificate` on each re-computed factor.
VERIFY_TOL = 1e-9


@dataclass(frozen=True)
class SwitchingCertificate:
    """A verified switched-system certificate of one joint group.

    Attributes
    ----------
    group : str
    boxes : mapping
        ``phase -> (lower, upper)`` of ``(Kp, Ki, Kd)``; ``lower[1] > 0`` is the Ki floor.
    plants : mapping
        ``phase -> ((label, inertia, damping, stiffness), ...)``: the plants covered.
    config : PIDConfig
        The discrete law of the closed loops.
    lyapunov : mapping
        ``phase -> ndarray (M, n, n)``: ``P_p`` per plant, original (unscaled) state.
    phase_rho : mapping
        ``phase -> ndarray (M,)``: ``rho_p = max_v ||A_v||_{P_p}``, per sample.
    cycle_factor : float
        ``C`` of the :mod:`toolkit.certify.lmi` docstring (squared-norm growth bound per gait
        cycle; 0 for one phase).
    rho : float
        The proven decay per sample, below 1: ``gamma`` with two phases, ``max rho_p`` with one.
    switching : mapping
        The model certified: gains, decision and phase samples, plants, Ki floor.
    solver : str
    solve_seconds : float
    residuals : mapping
        ``phase -> ndarray (M, 8)``: minimum eigenvalue of each vertex LMI in the basis where
        ``P_p = I`` (``>= 0`` holds).
    """

    group: str
    boxes: Mapping[str, tuple[tuple[float, ...], tuple[float, ...]]]
    plants: Mapping[str, tuple[tuple[str, float, float, float], ...]]
    config: PIDConfig
    lyapunov: Mapping[str, np.ndarray]
    phase_rho: Mapping[str, np.ndarray]
    cycle_factor: float
    rho: float
    switching: Mapping[str, Any]
    solver: str
    solve_seconds: float
    residuals: Mapping[str, np.ndarray] = field(default_factory=dict)

    @property
    def phases(self) -> tuple[str, ...]:
        """Phase names in switching order."""
        return tuple(self.boxes)


def verify_certificate(
    cert: SwitchingCertificate,
    matrices: Mapping[str, np.ndarray] | None = None,
    *,
    tol: float = VERIFY_TOL,
) -> None:
    """Re-check every inequality of a certificate with numpy, trusting no solver.

    Recomputes ``rho_p = max_v ||A_v||_{P_p}`` (spectral norm after a Cholesky factor of the
    Jacobi-equilibrated ``P_p``), every ``kappa_ij`` (generalised eigenvalues), ``C`` and the
    decay rate, and requires each stored value to match its recomputation within ``tol``
    (relative) and the decay rate to lie below 1.

    Parameters
    ----------
    cert : SwitchingCertificate
    matrices : mapping, optional
        ``phase -> (M, 8, n, n)`` vertex closed loops; default: rebuilt from the certificate's
        plants, boxes and law (:func:`vertex_closed_loops`).
    tol : float
        Relative tolerance (:data:`VERIFY_TOL`).

    Raises
    ------
    ToolkitInputError
        The first inequality that fails, named.

    Examples
    --------
    >>> from toolkit.certify.lmi import certify_switching
    >>> from toolkit.plants import JointPlant, PlantFamily
    >>> fam = PlantFamily("KFE", (JointPlant("KFE", "j", "swing", 0.002, 0.12, 2e-3, 0.0,
    ...                                      0.001),), dt=0.001)
    >>> cert = certify_switching(fam, {"swing": ((3.0, 1.0, 0.3), (3.2, 1.2, 0.32))})
    >>> verify_certificate(cert) is None
    True
    """
    name = f"certificate of {cert.group}"
    if not (0.0 < cert.rho < 1.0):
        raise ToolkitInputError(f"{name}: decay rate {cert.rho!r} is not in (0, 1)")
    if matrices is None:
        matrices = {
            ph: vertex_closed_loops(cert.plants[ph], *cert.boxes[ph], cert.config)
            for ph in cert.phases
        }
    for ph in cert.phases:
        if float(cert.boxes[ph][0][1]) <= 0.0:
            raise ToolkitInputError(f"{name}: {ph} box has no positive Ki floor")
    rho, _, chol = p_norms(cert.lyapunov, matrices, name)
    for ph in cert.phases:
        stored = np.asarray(cert.phase_rho[ph], dtype=float)
        if stored.shape != rho[ph].shape or np.any(rho[ph] > stored * (1 + tol)):
            raise ToolkitInputError(
                f"{name}: {ph} vertex inequality ||A_v||_P <= rho fails "
                f"(recomputed {rho[ph].max():.12g} against stored {stored.max():.12g})"
            )
        if np.any(stored >= 1.0):
            raise ToolkitInputError(f"{name}: a {ph} contraction factor is not below 1")
    samples = {ph: int(cert.switching["phase_samples"][ph]) for ph in cert.phases}
    c, gamma = cycle_bound(cert.phases, rho, chol, samples)
    if len(cert.phases) == 2 and not (c <= cert.cycle_factor * (1 + tol) and c < 1.0):
        raise ToolkitInputError(
            f"{name}: phase-switching bound fails (recomputed C {c:.12g}, stored "
            f"{cert.cycle_factor:.12g})"
        )
    if abs(gamma - cert.rho) > tol * gamma or gamma >= 1.0:
        raise ToolkitInputError(
            f"{name}: decay rate {cert.rho!r} is not the one its matrices prove ({gamma!r})"
        )
