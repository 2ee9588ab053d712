"""The PID law's ``C`` evaluated for batches of gains: polynomials and frequency response.

:mod:`toolkit.pid` states the law and its ``C(z)`` (``C(s)`` for ``dt = 0``); the functions
here evaluate that same ``C``, delay included, for arrays of ``(kp, ki, kd)`` at once, as the
margin engine, the CasADi design and the views need, and :func:`validate_gains` is the one
check of such arrays (finite, non-negative) that every consumer of gains calls. Only the
config's attributes are read, so :class:`~toolkit.pid.PIDConfig` is imported for typing only:
:mod:`toolkit.pid` imports this module and re-exports its names.

Examples
--------
>>> from toolkit.pid import PIDConfig
>>> c = pid_frequency_response(np.array([[3.0, 0.0, 0.3]]), np.array([10.0]), PIDConfig())
>>> c.shape
(1, 1)
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from toolkit.errors import ToolkitInputError

if TYPE_CHECKING:  # toolkit.pid imports this module: the config is needed for typing only
    from toolkit.pid import PIDConfig

__all__ = [
    "pid_frequency_response",
    "pid_polynomials",
    "pid_response_elementwise",
    "validate_gains",
]


def validate_gains(gains: ArrayLike, name: str = "gains") -> np.ndarray:
    """Check that gains are finite and non-negative; return them as a float array.

    Parameters
    ----------
    gains : array_like
        Gain values of any shape.
    name : str
        Name used in the error message.

    Raises
    ------
    ToolkitInputError
        Naming the first NaN, infinite or negative value.

    Examples
    --------
    >>> validate_gains([1.0, -2.0], "kd")
    Traceback (most recent call last):
    ...
    toolkit.errors.ToolkitInputError: kd must be >= 0, got -2.0
    """
    arr = np.asarray(gains, dtype=float)
    finite = np.isfinite(arr)
    if not finite.all():
        raise ToolkitInputError(f"{name} must be finite, got {arr[~finite].flat[0]}")
    if (arr < 0).any():
        raise ToolkitInputError(f"{name} must be >= 0, got {arr[arr < 0].flat[0]}")
    return arr


def pid_polynomials(
    gains: np.ndarray, config: PIDConfig, *, cancel_integrator: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator of ``C`` for a batch of gains, delay included.

    Parameters
    ----------
    gains : ndarray, shape (..., 3)
        Rows of ``(kp, ki, kd)``.
    config : PIDConfig
        Sample time, derivative filter and delay.
    cancel_integrator : bool
        Where ``ki == 0`` the factor ``(z - 1)`` (or ``s``) common to numerator and
        denominator is divided out, so the closed loop gains no spurious marginal pole.

    Returns
    -------
    num, den : ndarray, shape (..., n)
        Coefficients in descending powers of ``z`` (or ``s``), padded with leading zeros to a
        common length.

    Examples
    --------
    >>> from toolkit.pid import PIDConfig
    >>> num, den = pid_polynomials(np.array([2.0, 0.0, 0.0]), PIDConfig(dt=0.0))
    >>> num[-1], den[-1]
    (np.float64(2.0), np.float64(1.0))
    """
    g = np.asarray(gains, dtype=float)
    if g.shape[-1:] != (3,):
        raise ToolkitInputError(f"gains must have shape (..., 3), got {g.shape}")
    validate_gains(g)
    kp, ki, kd = g[..., 0], g[..., 1], g[..., 2]
    one = np.ones_like(kp)
    if config.discrete:
        dt, a = config.dt, config.filter_pole
        c = (1.0 - a) / dt
        # (z - 1)(z - a) = z^2 - (1 + a) z + a
        den = np.stack([one, -(1 + a) * one, a * one], axis=-1)
        num = (
            kp[..., None] * den
            + (ki * dt)[..., None] * np.stack([one, -a * one, 0 * one], axis=-1)
            + (kd * c)[..., None] * np.stack([one, -2 * one, one], axis=-1)
        )
        red_den = np.stack([0 * one, one, -a * one], axis=-1)
        red_num = kp[..., None] * red_den + (kd * c)[..., None] * np.stack(
            [0 * one, one, -one], axis=-1
        )
        # Computation delay: multiply the denominator by z^d.
        pad = [(0, 0)] * (den.ndim - 1) + [(0, config.delay_samples)]
        den, red_den = np.pad(den, pad), np.pad(red_den, pad)
        num = np.pad(num, [(0, 0)] * (num.ndim - 1) + [(config.delay_samples, 0)])
        red_num = np.pad(red_num, [(0, 0)] * (red_num.ndim - 1) + [(config.delay_samples, 0)])
    else:
        tf = config.filter_time_constant
        if tf == 0 and np.any(kd > 0):
            raise ToolkitInputError(
                "a derivative term needs a filter in continuous time: set derivative_cutoff_hz"
            )
        # s (Tf s + 1)
        den = np.stack([tf * one, one, 0 * one], axis=-1)
        num = (
            kp[..., None] * den
            + ki[..., None] * np.stack([0 * one, tf * one, one], axis=-1)
            + kd[..., None] * np.stack([one, 0 * one, 0 * one], axis=-1)
        )
        red_den = np.stack([0 * one, tf * one, one], axis=-1)
        red_num = kp[..., None] * red_den + kd[..., None] * np.stack(
            [0 * one, one, 0 * one], axis=-1
        )
    if cancel_integrator:
        no_integrator = (ki == 0)[..., None]
        num = np.where(no_integrator, red_num, num)
        den = np.where(no_integrator, red_den, den)
    return num, den


def pid_frequency_response(gains: np.ndarray, omega: np.ndarray, config: PIDConfig) -> np.ndarray:
    """Frequency response of ``C`` (delay included) for a batch of gains.

    Parameters
    ----------
    gains : ndarray, shape (N, 3)
        Rows of ``(kp, ki, kd)``.
    omega : ndarray, shape (G,)
        Frequencies in rad/s.
    config : PIDConfig
        The law's timing.

    Returns
    -------
    ndarray, shape (N, G), complex

    Examples
    --------
    >>> from toolkit.pid import PIDConfig
    >>> c = pid_frequency_response(np.array([[1.0, 0.0, 0.0]]), np.array([1.0]), PIDConfig(0.0))
    >>> complex(c[0, 0])
    (1+0j)
    """
    g = np.atleast_2d(np.asarray(gains, dtype=float))
    validate_gains(g)
    w = np.asarray(omega, dtype=float)
    return pid_response_elementwise(g[:, 0:1], g[:, 1:2], g[:, 2:3], w, config)


def pid_response_elementwise(
    kp: np.ndarray, ki: np.ndarray, kd: np.ndarray, omega: np.ndarray, config: PIDConfig
) -> np.ndarray:
    """``C`` (delay included) for broadcastable gain and frequency arrays; gains unchecked.

    The one evaluation of the law's frequency response: :func:`pid_frequency_response` calls
    it on an (N, 1) x (G,) grid, the margin engine's refinement on one frequency per loop.

    Examples
    --------
    >>> from toolkit.pid import PIDConfig
    >>> c = pid_response_elementwise(np.array([1.0]), np.array([0.0]), np.array([0.0]),
    ...                              np.array([0.0]), PIDConfig(dt=0.001))
    >>> complex(c[0])
    (1+0j)
    """
    w = np.asarray(omega, dtype=float)
    if config.discrete:
        z = np.exp(1j * w * config.dt)
        a = config.filter_pole
        with np.errstate(divide="ignore", invalid="ignore"):
            integ: np.ndarray = config.dt * z / (z - 1.0)
        deriv = (1.0 - a) * (z - 1.0) / (config.dt * (z - a))
        delay = z ** (-config.delay_samples)
        return (kp + _integral_term(ki, integ) + kd * deriv) * delay
    s = 1j * w
    tf = config.filter_time_constant
    if tf == 0 and np.any(kd > 0):
        raise ToolkitInputError(
            "a derivative term needs a filter in continuous time: set derivative_cutoff_hz"
        )
    with np.errstate(divide="ignore", invalid="ignore"):
        integ = 1.0 / s
    return kp + _integral_term(ki, integ) + kd * s / (tf * s + 1.0)


def _integral_term(ki: np.ndarray, integ: np.ndarray) -> np.ndarray:
    """``ki * integ`` with ``0 * inf = 0``: without integral action L(0) stays finite."""
    with np.errstate(invalid="ignore"):
        return np.where(ki == 0, 0.0, ki * integ)
