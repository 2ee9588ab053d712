"""Dwell-time certificate for switching between per-joint discrete PID closed loops.

With the gait each joint switches between a *stance* mode (stance plant and gains) and a
*swing* one, and the gains change every decision. Every (plant, gains) mode is a Schur-stable
discrete LTI loop, yet switching between stable modes can diverge; a minimum dwell fixes that:
if each mode contracts one common norm ``||x||_P = sqrt(x' P x)`` after ``N`` samples, every
switching sequence whose segments last at least ``N`` samples is exponentially stable. The
state of :func:`joint_closed_loops` is physical and the same in every mode, ``[q, qdot, y_prev,
v, I, w_1..w_d]`` (the law's state-space form, :mod:`toolkit.pid_ss`), so a switch keeps it, as
in :class:`~toolkit.pid.DiscretePID`: the switched system is exactly ``x_{k+1} = A_{sigma(k)}
x_k`` while no torque saturates (the model has no saturation or anti-windup clamp).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import expm, solve_discrete_lyapunov

from toolkit.errors import ToolkitInputError
from toolkit.pid import PIDConfig, validate_gains
from toolkit.pid_ss import pid_closed_loop

__all__ = ["common_norm", "dwell_certificate", "joint_closed_loops", "min_dwell_samples"]


def joint_closed_loops(
    inertia: ArrayLike,
    damping: ArrayLike,
    stiffness: ArrayLike,
    gains: ArrayLike,
    config: PIDConfig,
    *,
    integral: bool = True,
) -> np.ndarray:
    """Closed-loop state matrices of ``N`` (joint plant, PID gains) pairs at once.

    Parameters
    ----------
    inertia, damping, stiffness : array_like, shape (N,)
        Plant ``1 / (J s^2 + b s + k)``; broadcast against each other and ``gains``.
    gains : array_like, shape (N, 3)
        Rows of ``(kp, ki, kd)``.
    config : PIDConfig
        Discrete law: sample time, derivative filter pole, computation delay ``d``.
    integral : bool
        Keep the integral state ``I`` (the default). With ``ki = 0`` it is frozen, an exact
        eigenvalue 1 (a held torque offset); ``integral=False`` drops it, for batches whose
        ``ki`` are all zero (where ``I`` starts, and stays, at zero).

    Returns
    -------
    ndarray, shape (N, 5 + d, 5 + d) (or ``4 + d`` without ``I``)
        ``A`` of ``x_{k+1} = A x_k`` for ``x = [q, qdot, y_prev, v, I, w_1..w_d]``.

    Examples
    --------
    >>> a = joint_closed_loops(0.002, 2e-3, 0.12, [[3.0, 0.0, 0.3]], PIDConfig(dt=0.001))
    >>> a.shape, round(float(np.abs(np.linalg.eigvals(a[0])).max()), 12)   # I frozen: 1
    ((1, 6, 6), 1.0)
    >>> a = joint_closed_loops(0.002, 2e-3, 0.12, [[3.0, 0.0, 0.3]], PIDConfig(dt=0.001),
    ...                        integral=False)
    >>> a.shape, round(float(np.abs(np.linalg.eigvals(a[0])).max()), 4)
    ((1, 5, 5), 0.9891)
    """
    if not config.discrete:
        raise ToolkitInputError("joint_closed_loops needs a discrete PIDConfig (dt > 0)")
    g = validate_gains(np.atleast_2d(np.asarray(gains, dtype=float)))
    if g.shape[-1:] != (3,) or g.ndim != 2:
        raise ToolkitInputError(f"gains must have shape (N, 3), got {g.shape}")
    j, b, k = (np.asarray(x, dtype=float) for x in (inertia, damping, stiffness))
    shape = np.broadcast_shapes(j.shape, b.shape, k.shape, g.shape[:1])
    if len(shape) != 1:
        raise ToolkitInputError(f"plant arrays must broadcast to shape (N,), got {shape}")
    n = shape[0]
    j, b, k = (np.broadcast_to(x, (n,)) for x in (j, b, k))
    if not (np.all(np.isfinite(j * b * k)) and np.all(j > 0)):
        raise ToolkitInputError("inertia must be finite and > 0, damping and stiffness finite")
    g = np.broadcast_to(g, (n, 3))
    if not integral and np.any(g[:, 1] > 0):
        raise ToolkitInputError("integral=False needs ki = 0 in every mode")
    # ZOH of [q, qdot]: expm of the augmented (3, 3) continuous matrices, stacked.
    big = np.zeros((n, 3, 3))
    big[:, 0, 1] = 1.0
    big[:, 1, 0], big[:, 1, 1], big[:, 1, 2] = -k / j, -b / j, 1.0 / j
    e = expm(big * config.dt)
    # The law's one state-space form (toolkit.pid_ss), one joint per mode.
    acl, _ = pid_closed_loop(e[:, :2, :2], e[:, :2, 2:], g[:, None, :], config, integral=integral)
    return acl


def common_norm(matrices: np.ndarray) -> np.ndarray:
    """One weight ``P`` for the norm ``||x||_P = sqrt(x' P x)`` of every mode.

    ``P`` is the average of the discrete Lyapunov solutions ``X_i`` of
    ``A_i' X_i A_i - X_i + I = 0``, each divided by its trace (so that no slow mode dominates),
    the average scaled to trace ``n``. For one mode ``||A||_P < 1``; for several it is a cheap
    compromise that keeps the dwell of :func:`min_dwell_samples` short. Any fixed symmetric
    positive definite ``P`` gives a valid (sufficient) dwell condition: the choice only
    affects how conservative it is.

    Parameters
    ----------
    matrices : array_like, shape (M, n, n)
        Representative modes, all Schur stable (else a ToolkitInputError naming the first
        that is not).

    Returns
    -------
    ndarray, shape (n, n)
        Symmetric positive definite, trace ``n``.

    Examples
    --------
    >>> p = common_norm(np.array([[[0.5, 2.0], [0.0, 0.5]]]))
    >>> bool(np.allclose(p, p.T)), bool(np.linalg.eigvalsh(p).min() > 0)
    (True, True)
    """
    a = _stack(matrices)
    rho = _spectral_radius(a)
    bad = np.flatnonzero(~(rho < 1.0))
    if bad.size:
        raise ToolkitInputError(
            f"mode {bad[0]} is not Schur stable (spectral radius {rho[bad[0]]:.6g})"
        )
    eye, p = np.eye(a.shape[-1]), np.zeros(a.shape[1:])
    for mode in a:
        x = solve_discrete_lyapunov(mode.T, eye)
        p += (x + x.T) / (2.0 * np.trace(x))
    return p * (a.shape[-1] / np.trace(p))


def min_dwell_samples(
    matrices: np.ndarray, weight: np.ndarray, max_samples: int = 2000
) -> np.ndarray:
    """Per mode, the shortest dwell ``N`` after which the mode contracts ``||.||_P``.

    ``N`` is the smallest integer with ``||A^k||_P < 1`` for every ``k`` in ``[N, 2N - 1]``.
    That suffices for every ``k >= N``: write ``k = q N + r`` (``q >= 1``, ``0 <= r < N``) as
    ``q - 1`` pieces of ``N`` and one of ``N + r``, all in ``[N, 2N - 1]``; the induced norm is
    submultiplicative, so ``||A^k||_P`` is below the product of the pieces' norms, below 1.
    ``||A^k||_P`` is the 2-norm of ``L' A^k L^-T`` with ``P = L L'`` (Cholesky).

    Parameters
    ----------
    matrices : array_like, shape (M, n, n)
    weight : array_like, shape (n, n)
        Symmetric positive definite ``P`` (e.g. from :func:`common_norm`).
    max_samples : int
        Largest dwell searched.

    Returns
    -------
    ndarray of int, shape (M,)
        ``N`` per mode; ``max_samples + 1`` where no ``N <= max_samples`` works, which includes
        every mode with spectral radius >= 1 (such a mode never contracts).

    Examples
    --------
    >>> a = np.array([[[0.5, 2.0], [0.0, 0.5]], [[1.1, 0.0], [0.0, 0.2]]])
    >>> min_dwell_samples(a, np.eye(2), max_samples=50).tolist()
    [5, 51]
    """
    a = _stack(matrices)
    p = np.asarray(weight, dtype=float)
    if p.shape != a.shape[1:] or not np.allclose(p, p.T):
        raise ToolkitInputError(f"weight must be symmetric of shape {a.shape[1:]}, got {p.shape}")
    try:
        low = np.linalg.cholesky(p)
    except np.linalg.LinAlgError:
        raise ToolkitInputError("weight must be positive definite") from None
    if int(max_samples) != max_samples or max_samples < 1:
        raise ToolkitInputError(f"max_samples must be an integer >= 1, got {max_samples}")
    give_up = int(max_samples) + 1
    dwell = np.full(a.shape[0], give_up)
    active = np.flatnonzero(_spectral_radius(a) < 1.0)
    # B = L' A L^-T, so that ||A^k||_P = ||B^k||_2.
    b = np.linalg.solve(low, (low.T @ a[active]).transpose(0, 2, 1)).transpose(0, 2, 1)
    power = b.copy()
    candidate = np.ones(active.size, dtype=int)
    for step in range(1, 2 * give_up):
        # Frobenius bounds the 2-norm from above: the SVD only where it does not settle it.
        norm = np.linalg.norm(power, "fro", axis=(1, 2))
        unsure = norm >= 1.0
        if unsure.any():
            norm[unsure] = np.linalg.norm(power[unsure], 2, axis=(1, 2))
        candidate = np.where(norm >= 1.0, step + 1, candidate)
        done = (step >= 2 * candidate - 1) | (candidate > max_samples)
        if done.any():
            dwell[active[done]] = np.minimum(candidate[done], give_up)
            keep = ~done
            active, b, power, candidate = active[keep], b[keep], power[keep], candidate[keep]
        if active.size == 0:
            break
        power = power @ b
    return dwell


def dwell_certificate(
    modes_by_phase: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
    config: PIDConfig,
    *,
    phase_samples: int,
    decision_samples: int,
) -> dict[str, object]:
    """Common-norm dwell certificate of the sampled modes of every gait phase.

    What it proves: any switching sequence among the sampled modes (every phase, every sampled
    gain) whose every segment lasts at least ``max_dwell_samples`` samples is exponentially
    stable in the common norm ``||.||_P`` (each segment contracts it, by the argument of
    :func:`min_dwell_samples`). ``switching_certified`` says that a whole phase
    (``phase_samples``) is long enough, ``decision_updates_certified`` that one decision
    (``decision_samples``, gains changing every decision) is. The sampled modes stand for the
    gain boxes (grid plus random points): as in the rest of the certificate, the interior of a
    box is covered by sampling, not by proof. The plant of each phase is assumed to be the
    planned one (no early or late touchdown). A mode that is not Schur stable gets
    ``max_samples + 1`` (2001): nothing is certified. The integral state is kept only when some
    ``ki > 0``; then a mode with ``ki = 0`` holds it (eigenvalue 1) and is not certified either.

    Parameters
    ----------
    modes_by_phase : dict
        Phase name to ``(inertia, damping, stiffness, gains)``: arrays (N,) x 3 and (N, 3).
    config : PIDConfig
        The discrete law.
    phase_samples, decision_samples : int
        Samples per gait phase and per agent decision.

    Returns
    -------
    dict
        JSON-ready: ``weight``, ``max_dwell_samples``, ``worst_phase``, ``worst_gains`` (the
        mode with the longest dwell), ``modes``, ``phase_samples``, ``decision_samples``, the
        two flags, ``per_phase`` (``max_dwell_samples`` and ``modes`` of each phase).

    Examples
    --------
    >>> cert = dwell_certificate({"swing": (0.002, 2e-3, 0.12, [[5.0, 0.0, 0.25]])},
    ...                          PIDConfig(dt=0.001), phase_samples=225, decision_samples=20)
    >>> cert["max_dwell_samples"] <= 225, cert["worst_phase"], cert["modes"]
    (True, 'swing', 1)
    """
    if not modes_by_phase:
        raise ToolkitInputError("modes_by_phase is empty")
    gains = {ph: np.atleast_2d(np.asarray(m[3], dtype=float)) for ph, m in modes_by_phase.items()}
    integral = any(bool(np.any(g[:, 1] > 0)) for g in gains.values() if g.shape[-1:] == (3,))
    mats, phases, rows = [], [], []
    for phase, (inertia, damping, stiffness, _) in modes_by_phase.items():
        a = joint_closed_loops(inertia, damping, stiffness, gains[phase], config, integral=integral)
        mats.append(a)
        phases += [phase] * a.shape[0]
        rows.append(np.broadcast_to(gains[phase], (a.shape[0], 3)))
    a, g = np.concatenate(mats), np.concatenate(rows)
    stable = _spectral_radius(a) < 1.0
    weight = common_norm(a[stable]) if stable.any() else np.eye(a.shape[-1])
    dwell = min_dwell_samples(a, weight)
    worst = int(np.argmax(dwell))
    of = np.array(phases)
    per_phase = {
        ph: {"max_dwell_samples": int(dwell[of == ph].max()), "modes": int((of == ph).sum())}
        for ph in modes_by_phase
    }
    return {
        "weight": "lyapunov-average" if stable.any() else "identity",
        "max_dwell_samples": int(dwell[worst]),
        "worst_phase": phases[worst],
        "worst_gains": [float(x) for x in g[worst]],
        "modes": int(a.shape[0]),
        "phase_samples": int(phase_samples),
        "decision_samples": int(decision_samples),
        "switching_certified": bool(dwell[worst] <= phase_samples),
        "decision_updates_certified": bool(dwell[worst] <= decision_samples),
        "per_phase": per_phase,
    }


def _spectral_radius(a: np.ndarray) -> np.ndarray:
    """Largest eigenvalue modulus of each matrix of a stack (M, n, n)."""
    return np.abs(np.linalg.eigvals(a)).max(axis=-1)


def _stack(matrices: np.ndarray) -> np.ndarray:
    """``matrices`` as a finite float array (M, n, n), or a ToolkitInputError."""
    a = np.asarray(matrices, dtype=float)
    if a.ndim == 2:
        a = a[None]
    if a.ndim != 3 or a.shape[1] != a.shape[2] or a.shape[0] == 0 or not np.isfinite(a).all():
        raise ToolkitInputError(f"matrices must be finite, of shape (M, n, n), got {a.shape}")
    return a
