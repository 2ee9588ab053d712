"""The discrete PID law of :mod:`toolkit.pid` in state-space form, closed around a sampled plant.

:class:`~toolkit.pid.DiscretePID` implements, per joint, at sample ``k`` (module docstring of
:mod:`toolkit.pid`)::

    v_k = a v_{k-1} + c (y_k - y_{k-1}),            c = (1 - a) / dt
    I_k = I_{k-1} + Ki dt (r_k - y_k)
    u_k = Kp (r_k - y_k) + I_k + Kd (rdot_k - v_k) + ff_k
    tau_k = u_{k-d}

:func:`pid_state_space` writes this as ``xc_{k+1} = Ac xc_k + Bc w_k``, ``tau_k = Cc xc_k +
Dc w_k`` with

* state ``xc = [y_prev, v, I, w_1, ..., w_d]``: the previous measurement, the filtered
  derivative, the integral state ``Ki * integral(e)`` (N m) and the ``d`` torques computed but
  not yet applied, newest first (``I`` is left out with ``integral=False``);
* input ``w = [y, r, rdot, ff]`` (:data:`PID_INPUTS`): measurement, reference, reference rate,
  feedforward torque.

This is the physical state of :class:`~toolkit.pid.DiscretePID` (``_y_prev``, ``_v``,
``integral``, ``_pending``), so a change of gains or of plant between two samples keeps it:
the switched closed loop is ``x_{k+1} = A_{sigma(k)} x_k`` with the same ``x``, and because
``I`` stores ``Ki * integral(e)`` a change of ``Ki`` changes only what is accumulated from then
on (bumpless), as in the implementation.

What the model does not contain: the torque saturation and the anti-windup clamp of the
integral. It is the law exactly (to rounding) for as long as no joint saturates
(``|u_k| <= tau_max``); a saturated sample is outside it.

:func:`pid_closed_loop` closes the law around a discrete plant ``x_{k+1} = Ad x_k + Bd tau_k``,
``y_k = Cy x_k`` (e.g. the ZOH of a continuous plant): one PID per plant input, the
controller states ordered by kind (all ``y_prev``, then all ``v``, ...). It is the one
closed-loop build of the toolkit (:func:`toolkit.mimo.decentralized_closed_loop`,
:func:`toolkit.certify.switching.joint_closed_loops`). The reference path is the closed
loop's ``B_r``: :func:`reference_step` simulates it for batches of (gains, plant) loops, for
the certificate's torque check and the step-response view alike.
"""

from __future__ import annotations

import numpy as np

from toolkit.errors import ToolkitInputError
from toolkit.pid import PIDConfig, validate_gains

__all__ = [
    "PID_INPUTS",
    "pid_closed_loop",
    "pid_state_space",
    "reference_step",
]

#: Input order of :func:`pid_state_space`: measurement, reference, reference rate, feedforward.
PID_INPUTS = ("measurement", "reference", "reference_rate", "feedforward")


def pid_state_space(
    gains: np.ndarray, config: PIDConfig, *, integral: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """State-space matrices ``(Ac, Bc, Cc, Dc)`` of the discrete PID for a batch of gains.

    Parameters
    ----------
    gains : array_like, shape (..., 3)
        Rows of ``(kp, ki, kd)``.
    config : PIDConfig
        Discrete law: sample time, derivative filter pole ``a``, computation delay ``d``.
    integral : bool
        Keep the integral state ``I`` (the default). With ``ki = 0`` it is frozen (an
        eigenvalue of exactly 1 in any closed loop); ``integral=False`` drops it, for batches
        whose ``ki`` are all zero.

    Returns
    -------
    ac : ndarray, shape (..., nc, nc)
    bc : ndarray, shape (..., nc, 4)
    cc : ndarray, shape (..., 1, nc)
    dc : ndarray, shape (..., 1, 4)
        ``nc = 3 + d`` (``2 + d`` without ``I``); state ``[y_prev, v, I, w_1..w_d]`` and input
        :data:`PID_INPUTS` (module docstring). ``Dc = 0`` when ``d >= 1``.

    Examples
    --------
    >>> ac, bc, cc, dc = pid_state_space([3.0, 0.0, 0.3], PIDConfig(dt=0.001))
    >>> ac.shape, bc.shape, cc.tolist(), dc.tolist()   # tau_k = w_1: one sample of delay
    ((4, 4), (4, 4), [[0.0, 0.0, 0.0, 1.0]], [[0.0, 0.0, 0.0, 0.0]])
    """
    if not config.discrete:
        raise ToolkitInputError("pid_state_space needs a discrete PIDConfig (dt > 0)")
    g = validate_gains(np.asarray(gains, dtype=float))
    if g.shape[-1:] != (3,):
        raise ToolkitInputError(f"gains must have shape (..., 3), got {g.shape}")
    kp, ki, kd = g[..., 0], g[..., 1], g[..., 2]
    if not integral and np.any(ki > 0):
        raise ToolkitInputError("integral=False needs ki = 0 in every mode")
    dt, a, d = config.dt, config.filter_pole, config.delay_samples
    c = (1.0 - a) / dt
    ip, iv = 0, 1
    ii = 2 if integral else None
    w1 = 3 if integral else 2
    nc = w1 + d
    batch = g.shape[:-1]
    # v_k = a v_{k-1} - c y_prev + c y_k
    v_state, v_in = np.zeros((*batch, nc)), np.zeros((*batch, 4))
    v_state[..., ip], v_state[..., iv], v_in[..., 0] = -c, a, c
    # u_k = Kp e_k + I_{k-1} + Ki dt e_k + Kd (rdot_k - v_k) + ff_k, e_k = r_k - y_k; the
    # measurement's coefficient is written in the order the earlier builds used (same floats).
    u_state = -kd[..., None] * v_state
    u_in = np.zeros((*batch, 4))
    u_in[..., 0] = -kd * c - kp - ki * dt
    u_in[..., 1] = kp + ki * dt
    u_in[..., 2] = kd
    u_in[..., 3] = 1.0
    ac, bc = np.zeros((*batch, nc, nc)), np.zeros((*batch, nc, 4))
    bc[..., ip, 0] = 1.0  # y_prev <- y_k
    ac[..., iv, :], bc[..., iv, :] = v_state, v_in
    if ii is not None:
        u_state[..., ii] = 1.0
        ac[..., ii, ii] = 1.0
        bc[..., ii, 0], bc[..., ii, 1] = -ki * dt, ki * dt
    cc, dc = np.zeros((*batch, 1, nc)), np.zeros((*batch, 1, 4))
    if d == 0:
        cc[..., 0, :], dc[..., 0, :] = u_state, u_in
    else:
        ac[..., w1, :], bc[..., w1, :] = u_state, u_in  # w_1 <- u_k
        for m in range(1, d):
            ac[..., w1 + m, w1 + m - 1] = 1.0  # w_{m+1} <- w_m
        cc[..., 0, nc - 1] = 1.0  # the torque computed d samples ago is applied now
    return ac, bc, cc, dc


def pid_closed_loop(
    ad: np.ndarray,
    bd: np.ndarray,
    gains: np.ndarray,
    config: PIDConfig,
    *,
    cy: np.ndarray | None = None,
    integral: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Closed loop of a discrete plant under one PID per input: ``(A, B_r)``.

    The plant is ``x_{k+1} = Ad x_k + Bd tau_k``, ``y_k = Cy x_k`` (no feedthrough: the
    measurement is taken before the torque of the sample acts). The closed loop is
    ``z_{k+1} = A z_k + B_r r_k`` for ``z = [x, y_prev (n), v (n), I (n), w_1 (n), ...,
    w_d (n)]``, with the reference rate and feedforward at zero.

    Parameters
    ----------
    ad : array_like, shape (..., nx, nx)
    bd : array_like, shape (..., nx, n)
        Discrete plant, e.g. the ZOH of a continuous one; batch axes broadcast with ``gains``.
    gains : array_like, shape (..., n, 3) or (3,)
        ``(kp, ki, kd)`` of each input's PID.
    config : PIDConfig
        Discrete law.
    cy : array_like, shape (n, nx), optional
        Measurement matrix; defaults to the first ``n`` states (the joint angles of
        ``x = [q, qdot]``).
    integral : bool
        As in :func:`pid_state_space`.

    Returns
    -------
    a : ndarray, shape (..., nx + n nc, nx + n nc)
    b_r : ndarray, shape (..., nx + n nc, n)

    Examples
    --------
    >>> ad, bd = np.array([[1.0, 1e-3], [0.0, 1.0]]), np.array([[5e-4], [1.0]])
    >>> a, b_r = pid_closed_loop(ad, bd, [3.0, 0.0, 0.3], PIDConfig(dt=0.001))
    >>> a.shape, b_r[:, 0].round(3).tolist()   # the reference enters I and w_1
    ((6, 6), [0.0, 0.0, 0.0, 0.0, 0.0, 3.0])
    """
    ad, bd = np.asarray(ad, dtype=float), np.asarray(bd, dtype=float)
    if ad.ndim < 2 or bd.ndim < 2 or ad.shape[-1] != ad.shape[-2] or bd.shape[-2] != ad.shape[-1]:
        raise ToolkitInputError(
            f"need ad (..., nx, nx) and bd (..., nx, n), got {ad.shape}, {bd.shape}"
        )
    nx, n = ad.shape[-1], bd.shape[-1]
    g = np.asarray(gains, dtype=float)
    batch = np.broadcast_shapes(ad.shape[:-2], bd.shape[:-2], g.shape[:-2])
    g = np.broadcast_to(g, (*batch, n, 3))
    if cy is None:
        cy = np.eye(n, nx)
    cy = np.asarray(cy, dtype=float)
    if cy.shape != (n, nx):
        raise ToolkitInputError(f"cy must have shape ({n}, {nx}), got {cy.shape}")
    ac, bc, cc, dc = pid_state_space(g, config, integral=integral)  # (..., n, nc, ...)
    nc = ac.shape[-1]
    size = nx + n * nc
    a = np.zeros((*batch, size, size))
    b_r = np.zeros((*batch, size, n))
    j = np.arange(n)
    for s in range(nc):
        rows = nx + s * n + j
        for t in range(nc):
            a[..., rows, nx + t * n + j] = ac[..., :, s, t]
        a[..., rows, :nx] = bc[..., :, s, 0, None] * cy  # measurement into the controller
        b_r[..., rows, j] = bc[..., :, s, 1]
    # The plant input tau = Cc xc + Dc w.
    if config.delay_samples == 0:  # tau_k depends on y_k and r_k directly
        for s in range(nc):
            a[..., :nx, nx + s * n + j] = bd * cc[..., :, 0, s][..., None, :]
        a[..., :nx, :nx] = ad + bd @ (dc[..., :, 0, 0, None] * cy)
        b_r[..., :nx, :] = bd * dc[..., :, 0, 1][..., None, :]
    else:  # Cc selects w_d, the torque computed d samples ago
        a[..., :nx, :nx] = ad
        a[..., :nx, nx + (nc - 1) * n + j] = bd
    return a, b_r


def reference_step(
    gains: np.ndarray,
    plant_num: np.ndarray,
    plant_den: np.ndarray,
    config: PIDConfig,
    n_steps: int,
    amplitude: float = 1.0,
    *,
    peak: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Angle and applied torque after a reference step, for ``N`` gains x ``M`` plants.

    The reference path of the law: :func:`pid_closed_loop` around each sampled plant
    ``N_p / D_p`` (its observable canonical form, so that its state's first entry is the
    angle), simulated from rest with a step of height ``amplitude`` at sample 0 (no
    saturation). The torque is the one applied to the plant (``d`` samples after it was
    computed).

    Parameters
    ----------
    gains : array_like, shape (N, 3)
    plant_num, plant_den : array_like, shape (M, 3)
        Strictly proper second-order plants in ``z``, e.g. the ZOH polynomials of
        :func:`toolkit.plants.joint_plant_arrays`.
    config : PIDConfig
    n_steps : int
        Samples simulated.
    amplitude : float
        Step height, rad.
    peak : bool
        Return the peaks ``max_k |y_k|`` and ``max_k |tau_k|`` (N, M) instead of the series
        (nothing of length ``n_steps`` is stored); a diverging loop's peak is ``inf``.

    Returns
    -------
    angle, torque : ndarray, shape (N, M, n_steps), or (N, M) with ``peak``
        Diverging loops overflow to ``inf`` or ``nan`` in the series.

    Examples
    --------
    >>> y, u = reference_step([[3.0, 0.0, 0.3]], [[0.0, 5e-4, 5e-4]], [[1.0, -2.0, 1.0]],
    ...                       PIDConfig(dt=0.001), 2000, 0.1)
    >>> u[0, 0, :2].round(6).tolist(), round(float(y[0, 0, -1]), 4)   # delay, Kp r; y -> r
    ([0.0, 0.3], 0.1)
    """
    g = np.atleast_2d(validate_gains(np.asarray(gains, dtype=float)))
    pn = np.atleast_2d(np.asarray(plant_num, dtype=float))
    pd = np.atleast_2d(np.asarray(plant_den, dtype=float))
    if g.ndim != 2 or g.shape[1] != 3:
        raise ToolkitInputError(f"gains must have shape (N, 3), got {g.shape}")
    if pn.shape[1:] != (3,) or pd.shape != pn.shape or np.any(pd[:, 0] == 0) or np.any(pn[:, 0]):
        raise ToolkitInputError("plants must be strictly proper second-order polynomials (M, 3)")
    if int(n_steps) != n_steps or n_steps < 1:
        raise ToolkitInputError(f"n_steps must be an integer >= 1, got {n_steps}")
    # Observable canonical form of N_p / D_p: y = x_1.
    lead = pd[:, :1]
    num, den = pn / lead, pd / lead
    ad = np.zeros((len(pd), 2, 2))
    ad[:, 0, 0], ad[:, 0, 1], ad[:, 1, 0] = -den[:, 1], 1.0, -den[:, 2]
    bd = num[:, 1:, None]
    a, b_r = pid_closed_loop(ad[None], bd[None], g[:, None, None, :], config)  # (N, M, S, S)
    _, _, cc, dc = pid_state_space(g, config)
    shape, size = a.shape[:2], a.shape[-1]
    # tau_k = c_tau z_k + d_tau r_k (the law's output row, the plant's angle is z_1).
    c_tau = np.zeros((len(g), size))
    c_tau[:, 0], c_tau[:, 2:] = dc[:, 0, 0], cc[:, 0, :]
    d_tau = dc[:, 0, 1]
    # Simulate on the common sparsity pattern, one loop per column (a few vector operations
    # per sample instead of dense batched products).
    flat_a = a.reshape(-1, size, size)
    rows, cols = np.nonzero(np.any(flat_a != 0, axis=0))
    coef = np.ascontiguousarray(flat_a[:, rows, cols].T)  # (nnz, L)
    drive = np.ascontiguousarray(amplitude * b_r.reshape(-1, size).T)  # (S, L)
    c_out = np.repeat(c_tau, shape[1], axis=0).T  # (S, L)
    d_out = np.repeat(amplitude * d_tau, shape[1])
    state = np.zeros((size, flat_a.shape[0]))
    angle = np.zeros(flat_a.shape[0]) if peak else np.empty((int(n_steps), flat_a.shape[0]))
    torque = np.zeros_like(angle)
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(int(n_steps)):
            y, tau = state[0], (c_out * state).sum(axis=0) + d_out
            if peak:
                angle, torque = np.maximum(angle, np.abs(y)), np.maximum(torque, np.abs(tau))
            else:
                angle[k], torque[k] = y, tau
            new = drive.copy()
            for i, j, c in zip(rows, cols, coef, strict=True):
                new[i] += c * state[j]
            state = new
    if peak:  # an overflow (inf, or nan from inf - inf) is a diverging loop
        angle, torque = (np.where(np.isfinite(x), x, np.inf) for x in (angle, torque))
        return angle.reshape(shape), torque.reshape(shape)
    return np.moveaxis(angle, 0, -1).reshape(*shape, -1), np.moveaxis(torque, 0, -1).reshape(
        *shape, -1
    )
