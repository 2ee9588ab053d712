"""The discrete PID loop ``L = C P`` in CasADi, for the IPOPT design and the adversarial search.

``_symbolic_loop`` writes the law of :mod:`toolkit.pid` (delay, filtered derivative, integral)
times the ZOH plant as real and imaginary CasADi expressions of the gains and the frequency;
``tests/test_pid_state_space.py`` checks it against :func:`toolkit.pid.pid_frequency_response`
at many (gains, frequency) points. ``_loop_terms`` is the numeric twin on a fixed grid: ``L`` is
linear in ``(Kp, Ki, Kd)``, so three complex arrays give it for any gains.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from toolkit.certify.checker import FamilyChecker
from toolkit.pid import PIDConfig, pid_frequency_response

__all__: list[str] = []


def _loop_terms(checker: FamilyChecker, omega: np.ndarray) -> np.ndarray:
    """Complex ``A[k] (M*G,)`` with ``L = kp A0 + ki A1 + kd A2`` on the grid."""
    eye = np.eye(3)
    c = pid_frequency_response(eye, omega, checker.config)  # (3, G)
    z = np.exp(1j * omega * checker.config.dt)
    powers = z[None, :] ** np.arange(2, -1, -1)[:, None]
    p = (checker.plant_num @ powers) / (checker.plant_den @ powers)  # (M, G)
    return (c[:, None, :] * p[None]).reshape(3, -1)


def _symbolic_loop(
    g: Any, w: Any, num: np.ndarray, den: np.ndarray, cfg: PIDConfig
) -> tuple[Any, Any]:
    """``(Re L, Im L)`` of the discrete loop as CasADi expressions of gains and frequency."""
    dt, a, d = cfg.dt, cfg.filter_pole, cfg.delay_samples
    th = w * dt

    # CasADi expressions are Any: their operators are untyped in casadi's stubs
    def zp(k: float) -> tuple[Any, Any]:  # z**k as (re, im)
        return (ca.cos(k * th), ca.sin(k * th))

    def mul(x: tuple[Any, Any], y: tuple[Any, Any]) -> tuple[Any, Any]:
        return (x[0] * y[0] - x[1] * y[1], x[0] * y[1] + x[1] * y[0])

    def div(x: tuple[Any, Any], y: tuple[Any, Any]) -> tuple[Any, Any]:
        n = y[0] ** 2 + y[1] ** 2
        return ((x[0] * y[0] + x[1] * y[1]) / n, (x[1] * y[0] - x[0] * y[1]) / n)

    z1, z2 = zp(1), zp(2)
    zm1 = (z1[0] - 1.0, z1[1])
    integ = div((dt * z1[0], dt * z1[1]), zm1)
    deriv = div(((1 - a) * zm1[0] / dt, (1 - a) * zm1[1] / dt), (z1[0] - a, z1[1]))
    c = (g[0] + g[1] * integ[0] + g[2] * deriv[0], g[1] * integ[1] + g[2] * deriv[1])
    c = mul(c, zp(-d))
    pn = (num[0] * z2[0] + num[1] * z1[0] + num[2], num[0] * z2[1] + num[1] * z1[1])
    pd = (den[0] * z2[0] + den[1] * z1[0] + den[2], den[0] * z2[1] + den[1] * z1[1])
    return mul(c, div(pn, pd))
