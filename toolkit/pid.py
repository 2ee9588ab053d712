"""The one discrete PID law of the toolkit, and its exact transfer function.

The simulation drives the robot with :class:`DiscretePID`, and the margin analysis uses
:func:`pid_transfer_function` / :func:`pid_polynomials` of the *same* law, so analysis and
simulation agree by construction. Its state-space form, for closed loops (MIMO check,
switching certificate, reference steps), is :mod:`toolkit.pid_ss`; the batch evaluation of
``C`` below (polynomials and frequency response of many gains at once, and the gains' check) is
:mod:`toolkit.pid_frequency`, re-exported here.

The law, per joint, at sample ``k`` with period ``dt``::

    e_k  = r_k - y_k
    v_k  = a v_{k-1} + (1 - a) (y_k - y_{k-1}) / dt        # filtered derivative of the measurement
    I_k  = I_{k-1} + Ki dt e_k                              # the state carries Ki * integral(e)
    u_k  = Kp e_k + I_k + Kd (rdot_k - v_k) + feedforward_k
    tau  = clip(u_{k-d}, -tau_max, tau_max)                 # d samples of computation delay

with ``a = exp(-2 pi f_c dt)`` for a derivative-filter cutoff ``f_c`` (``a = 0`` without a
filter). Because the integral state stores ``Ki * integral(e)`` rather than ``integral(e)``, a
change of ``Ki`` changes only what is accumulated from then on: no torque jump (bumpless). The
integrator stops accumulating while the output is saturated in the direction of the error
(conditional integration), and its state is clamped to the torque limit (anti-windup).

Seen from the plant input, with the reference at zero, the controller is ``-C(z)`` with::

    C(z) = z^-d [ Kp + Ki dt z / (z - 1) + Kd (1 - a) (z - 1) / (dt (z - a)) ]

In continuous time (``dt = 0``) the same gains give ``C(s) = Kp + Ki / s + Kd s / (Tf s + 1)``
with ``Tf = 1 / (2 pi f_c)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np

from toolkit.errors import ToolkitInputError
from toolkit.pid_frequency import (
    pid_frequency_response,
    pid_polynomials,
    pid_response_elementwise,
    validate_gains,
)

__all__ = [
    "HAND_TUNED_GAINS",
    "DiscretePID",
    "PIDConfig",
    "PIDGains",
    "pid_frequency_response",
    "pid_polynomials",
    "pid_response_elementwise",
    "pid_transfer_function",
    "validate_gains",
]

#: Gains used on the real Solo12 (quadruped-reactive-walking): Kp 3, Ki 0, Kd 0.3; the
#: hand-tuned baseline of every comparison.
HAND_TUNED_GAINS = (3.0, 0.0, 0.3)


@dataclass(frozen=True)
class PIDConfig:
    """Timing and filtering of the PID law.

    Parameters
    ----------
    dt : float
        Control period in seconds; ``0.0`` selects the continuous-time law (analysis only).
    derivative_cutoff_hz : float or None
        Cutoff of the first-order filter on the derivative of the measurement. ``None`` means
        an unfiltered backward difference (discrete) and is refused in continuous time, where
        a pure derivative is improper.
    delay_samples : int
        Computation delay in samples: the torque computed at sample ``k`` is applied at
        ``k + delay_samples``. The real Solo12 loop reads, computes and writes within one
        period, so the default is 1.

    Examples
    --------
    >>> cfg = PIDConfig(dt=0.001, derivative_cutoff_hz=200.0)
    >>> round(cfg.filter_pole, 4)
    0.2846
    """

    dt: float = 0.001
    derivative_cutoff_hz: float | None = 200.0
    delay_samples: int = 1

    def __post_init__(self) -> None:
        if not math.isfinite(self.dt) or self.dt < 0:
            raise ToolkitInputError(f"PID sample time dt must be finite and >= 0, got {self.dt}")
        fc = self.derivative_cutoff_hz
        if fc is not None and (not math.isfinite(fc) or fc <= 0):
            raise ToolkitInputError(f"derivative_cutoff_hz must be finite and > 0, got {fc}")
        if self.dt > 0 and fc is not None and fc >= 0.5 / self.dt:
            raise ToolkitInputError(
                f"derivative_cutoff_hz {fc} must lie below the Nyquist frequency {0.5 / self.dt} Hz"
            )
        if int(self.delay_samples) != self.delay_samples or self.delay_samples < 0:
            raise ToolkitInputError(
                f"delay_samples must be a non-negative integer, got {self.delay_samples}"
            )
        if self.dt == 0 and self.delay_samples:
            # A continuous-time analysis has no sample delay; keep the field honest.
            object.__setattr__(self, "delay_samples", 0)

    @property
    def discrete(self) -> bool:
        """Whether the law is discrete (``dt > 0``)."""
        return self.dt > 0

    @property
    def filter_pole(self) -> float:
        """Pole ``a`` of the discrete derivative filter (0 when unfiltered)."""
        if self.derivative_cutoff_hz is None or not self.discrete:
            return 0.0
        return math.exp(-2.0 * math.pi * self.derivative_cutoff_hz * self.dt)

    @property
    def filter_time_constant(self) -> float:
        """Time constant ``Tf`` of the continuous derivative filter (0 when unfiltered)."""
        if self.derivative_cutoff_hz is None:
            return 0.0
        return 1.0 / (2.0 * math.pi * self.derivative_cutoff_hz)


@dataclass(frozen=True)
class PIDGains:
    """Proportional, integral and derivative gains, scalars or one value per joint.

    Gains are in joint units: ``kp`` in N m/rad, ``ki`` in N m/(rad s), ``kd`` in N m s/rad.

    Examples
    --------
    >>> PIDGains(3.0, 0.0, 0.3).as_array()
    array([3. , 0. , 0.3])
    >>> PIDGains(float("nan"), 0.0, 0.3)
    Traceback (most recent call last):
    ...
    toolkit.errors.ToolkitInputError: kp must be finite, got nan
    """

    kp: float | np.ndarray
    ki: float | np.ndarray = 0.0
    kd: float | np.ndarray = 0.0

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            value = np.asarray(getattr(self, name), dtype=float)
            validate_gains(value, name)
            if value.ndim:
                value = value.copy()
                value.setflags(write=False)
                object.__setattr__(self, name, value)
            else:
                object.__setattr__(self, name, float(value))

    def as_array(self) -> np.ndarray:
        """The gains stacked as ``[..., 3]`` (kp, ki, kd last)."""
        kp, ki, kd = np.broadcast_arrays(
            np.asarray(self.kp, float), np.asarray(self.ki, float), np.asarray(self.kd, float)
        )
        return np.stack([kp, ki, kd], axis=-1)


def pid_transfer_function(
    gains: PIDGains | np.ndarray, config: PIDConfig
) -> control.TransferFunction:
    """The PID law as a python-control transfer function (one set of scalar gains).

    Examples
    --------
    >>> C = pid_transfer_function(PIDGains(3.0, 0.0, 0.3), PIDConfig(dt=0.001))
    >>> C.dt
    0.001
    """
    arr = gains.as_array() if isinstance(gains, PIDGains) else np.asarray(gains, dtype=float)
    if arr.shape != (3,):
        raise ToolkitInputError(f"one (kp, ki, kd) triple expected, got shape {arr.shape}")
    num, den = pid_polynomials(arr, config)
    dt = config.dt if config.discrete else 0
    return control.tf(np.trim_zeros(num, "f") if num.any() else [0.0], np.trim_zeros(den, "f"), dt)


# The ufuncs of DiscretePID.step_fast, called by name (see there).
_add, _sub, _mul, _gt, _negative = np.add, np.subtract, np.multiply, np.greater, np.negative
_min, _max = np.minimum, np.maximum


class DiscretePID:
    """Vectorised discrete PID over ``n`` joints: the law described in the module docstring.

    Parameters
    ----------
    gains : PIDGains
        Scalars or arrays of length ``n``.
    n : int
        Number of joints.
    torque_limit : float or ndarray
        Symmetric saturation, N m.
    config : PIDConfig
        Must be discrete.

    Attributes
    ----------
    integral : ndarray, shape (n,)
        The integral state ``Ki * integral(e)``, N m.
    error : ndarray, shape (n,)
        ``reference - measurement`` of the last :meth:`step` (zeros after :meth:`reset`).

    Examples
    --------
    >>> pid = DiscretePID(PIDGains(3.0, 0.0, 0.3), n=2, torque_limit=2.7)
    >>> pid.reset(np.zeros(2))
    >>> tau = pid.step(np.array([0.1, 0.0]), np.zeros(2))   # delayed: first output is zero
    >>> tau.tolist(), pid.step(np.array([0.1, 0.0]), np.zeros(2)).round(3).tolist()
    ([0.0, 0.0], [0.3, 0.0])
    """

    def __init__(
        self,
        gains: PIDGains,
        n: int,
        torque_limit: float | np.ndarray,
        config: PIDConfig | None = None,
    ) -> None:
        self.config = config or PIDConfig()
        if not self.config.discrete:
            raise ToolkitInputError("DiscretePID needs a discrete PIDConfig (dt > 0)")
        self.n = int(n)
        limit = np.broadcast_to(np.asarray(torque_limit, dtype=float), (self.n,)).copy()
        if not np.all(np.isfinite(limit)) or np.any(limit <= 0):
            raise ToolkitInputError(f"torque_limit must be finite and > 0, got {limit}")
        self.torque_limit = limit
        self.set_gains(gains)
        self.reset(np.zeros(self.n))

    def set_gains(self, gains: PIDGains | np.ndarray) -> None:
        """Change the gains; bumpless because the integral state already holds ``Ki * int(e)``."""
        arr = gains.as_array() if isinstance(gains, PIDGains) else np.asarray(gains, float)
        if arr.shape != (self.n, 3):  # broadcast_to costs more than the rest when not needed
            arr = np.broadcast_to(arr, (self.n, 3))
        validate_gains(arr)
        # One copy, transposed: three contiguous rows.
        self.kp, self.ki, self.kd = np.array(arr.T, dtype=float, order="C")
        self._ki_dt = self.ki * float(self.config.dt)

    @property
    def saturated(self) -> np.ndarray:
        """Which joints' last unsaturated command exceeded the torque limit, ``(n,)`` bool."""
        return np.abs(self._u) > self.torque_limit

    @property
    def gains(self) -> np.ndarray:
        """Current gains, shape ``(n, 3)``."""
        return np.stack([self.kp, self.ki, self.kd], axis=-1)

    def reset(self, y0: np.ndarray) -> None:
        """Clear the integral, filter and delay states; ``y0`` is the first measurement."""
        self._dt, self._pole = float(self.config.dt), float(self.config.filter_pole)
        self._gain_v = (1.0 - self._pole) / self._dt  # the derivative filter's input gain
        self._neg_limit = -self.torque_limit  # for step_fast
        self._y_prev = np.asarray(y0, dtype=float).copy()
        self._v = np.zeros(self.n)
        self.integral = np.zeros(self.n)
        self._pending = [np.zeros(self.n) for _ in range(self.config.delay_samples)]
        self._u = np.zeros(self.n)
        self.error = np.zeros(self.n)

    def step(
        self,
        reference: np.ndarray,
        measurement: np.ndarray,
        reference_rate: np.ndarray | None = None,
        feedforward: np.ndarray | None = None,
    ) -> np.ndarray:
        """Advance one sample and return the torque to apply now (after the delay).

        After the call, :attr:`error` holds this sample's ``reference - measurement``.
        """
        lim = self.torque_limit
        y = np.asarray(measurement, dtype=float)
        e = np.asarray(reference, dtype=float) - y
        # Filtered derivative of the measurement (not of the error: no kick on a step).
        v = self._pole * self._v + self._gain_v * (y - self._y_prev)
        rate_error = -v if reference_rate is None else reference_rate - v
        u_free = self.kp * e + self.kd * rate_error
        if feedforward is not None:
            u_free = u_free + feedforward
        # The integral state holds Ki * integral(e): a change of Ki is bumpless.
        candidate = self.integral + self._ki_dt * e
        u = u_free + candidate
        # Conditional integration: hold the integral while saturated in the error's direction;
        # then clamp it to the torque limit (anti-windup).
        winding = (np.abs(u) > lim) & (u * e > 0.0)
        self.integral = np.clip(np.where(winding, self.integral, candidate), -lim, lim)
        u = u_free + self.integral
        tau = np.clip(u, -lim, lim)
        self._v, self._y_prev = v, y.copy()
        self._u, self.error = u, e
        if self._pending:
            self._pending.append(tau)
            return self._pending.pop(0)
        return tau

    def step_fast(
        self,
        reference: np.ndarray,
        measurement: np.ndarray,
        reference_rate: np.ndarray | None = None,
        feedforward: np.ndarray | None = None,
    ) -> np.ndarray:
        """:meth:`step` as the simulation's hot-path kernel: the same operations, the same floats.

        At 1 kHz on 12 joints the operators' dispatch is a good part of the law's cost
        (``benchmarks/pid.py``: :meth:`step` 1.2-1.6x slower, 5-8 us more per sample, about
        1.3 points of the env's 1.25x cost over bare PyBullet), so the ufuncs are called by name
        (``np.multiply(x, y)`` for ``x * y``), ``np.clip`` is minimum/maximum and the hold of
        the integral a ``copyto`` skipped when no joint saturates. ``tests/test_pid.py``
        checks it against :meth:`step` to the bit, saturated samples included.
        """
        lim, neg = self.torque_limit, self._neg_limit
        y = np.asarray(measurement, dtype=float)
        e = _sub(np.asarray(reference, dtype=float), y)
        v = _add(_mul(self._pole, self._v), _mul(self._gain_v, _sub(y, self._y_prev)))
        self._v = v
        self._y_prev = y.copy()
        damping = _negative(v) if reference_rate is None else _sub(reference_rate, v)
        u_free = _add(_mul(self.kp, e), _mul(self.kd, damping))
        if feedforward is not None:
            u_free = _add(u_free, feedforward)
        candidate = _add(self.integral, _mul(self._ki_dt, e))
        u = _add(u_free, candidate)
        saturated = _gt(np.absolute(u), lim)
        if True in saturated.tolist():  # any(), cheaper than a reduction on 12 values
            winding = np.bitwise_and(saturated, _gt(_mul(u, e), 0.0))
            np.copyto(candidate, self.integral, where=winding)
        self.integral = _min(_max(candidate, neg), lim)
        u = _add(u_free, self.integral)
        tau = _min(_max(u, neg), lim)
        self._u = u
        self.error = e
        if self._pending:
            self._pending.append(tau)
            return self._pending.pop(0)
        return tau
