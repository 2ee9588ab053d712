"""Stability index of the reward and the stability monitor behind the safe fallback.

:class:`StabilityIndex` turns the roll-pitch variance over a sliding window (rad^2) and the
base-height deviation from its reference (a stand-in for the CoM deviation, m) into
``S = exp(-var_rp / rp_scale - (dev / com_scale)^2)`` in ``(0, 1]``.

:class:`StabilityMonitor` trips when the base tilts past ``angle``, sinks below ``height``
or the joints track worse than ``tracking_rad``; then the env reverts to the nominal gains
and holds them for ``hold_decisions`` decisions (:class:`Fallback`).

Examples
--------
>>> idx = StabilityIndex(window=3, rp_scale=0.01, com_scale=0.05)
>>> idx.update(np.zeros(20), np.zeros(20), height_dev=0.0)
1.0
>>> mon = StabilityMonitor(angle=0.35, height=0.13, tracking_rad=0.5)
>>> mon.tripped(roll=0.4, pitch=0.0, height=0.2), mon.tripped(roll=0.1, pitch=0.1, height=0.2)
(True, False)
"""

from __future__ import annotations

__all__ = ["Fallback", "StabilityIndex", "StabilityMonitor"]

import math

import numpy as np


class StabilityIndex:
    """Sliding-window roll-pitch variance and height deviation, as an index in (0, 1].

    Parameters
    ----------
    window : int
        Number of decisions in the window.
    rp_scale : float
        Roll-pitch variance (rad^2) that lowers ``S`` by a factor ``e``.
    com_scale : float
        Height deviation (m) that lowers ``S`` by a factor ``e``.
    """

    def __init__(self, window: int, rp_scale: float, com_scale: float) -> None:
        self.window = max(1, int(window))
        self.rp_scale, self.com_scale = float(rp_scale), float(com_scale)
        self.reset()

    def reset(self) -> None:
        """Empty the window."""
        # Per decision, oldest first: (n, sum roll, sum roll^2, sum pitch, sum pitch^2). Rows
        # in a fixed array, not a deque of arrays: summing them then needs no conversion.
        self._stats = np.zeros((self.window, 5))
        self._filled = 0
        self.variance = 0.0

    def update(self, roll: np.ndarray, pitch: np.ndarray, height_dev: float) -> float:
        """Add one decision's roll and pitch samples; return ``S``."""
        r, p = np.asarray(roll, dtype=float), np.asarray(pitch, dtype=float)
        stats, m = self._stats, self._filled
        if r.size:
            if m == self.window:
                stats[:-1] = stats[1:]  # drop the oldest
                m -= 1
            # add.reduce: ndarray.sum's floats without its Python wrapper.
            stats[m] = (r.size, np.add.reduce(r), r @ r, np.add.reduce(p), p @ p)
            self._filled = m = m + 1
        if not m:
            return 1.0
        n, sr, srr, sp, spp = np.add.reduce(stats[:m], axis=0)
        var = max(0.0, srr / n - (sr / n) ** 2) + max(0.0, spp / n - (sp / n) ** 2)
        self.variance = float(var)
        dev = float(height_dev) if math.isfinite(height_dev) else 1e3
        s = math.exp(-self.variance / self.rp_scale - (dev / self.com_scale) ** 2)
        return s if math.isfinite(s) else 0.0


class StabilityMonitor:
    """Thresholds that call for the safe fallback.

    Parameters
    ----------
    angle : float
        Largest ``|roll|`` or ``|pitch|``, rad.
    height : float
        Lowest base height above the ground, m.
    tracking_rad : float
        Largest joint RMS tracking error over a decision, rad.
    """

    def __init__(self, angle: float, height: float, tracking_rad: float) -> None:
        self.angle, self.height, self.tracking_rad = float(angle), float(height), tracking_rad

    def tripped(self, roll: float, pitch: float, height: float) -> bool:
        """Whether one physics sample breaks the attitude or height limits (NaN trips)."""
        return not (abs(roll) <= self.angle and abs(pitch) <= self.angle and height >= self.height)

    def tracking_tripped(self, rms_error: float) -> bool:
        """Whether a decision's RMS tracking error breaks the limit (NaN trips)."""
        return not rms_error <= self.tracking_rad


class Fallback:
    """Hold state of the safe fallback.

    Examples
    --------
    >>> fb = Fallback(hold_decisions=2)
    >>> fb.trigger(), fb.active, fb.count
    (True, True, 1)
    >>> fb.tick(); fb.tick(); fb.active
    False
    """

    def __init__(self, hold_decisions: int) -> None:
        self.hold_decisions = max(1, int(hold_decisions))
        self.reset()

    def reset(self) -> None:
        """No fallback active, count zero."""
        self.remaining = 0
        self.count = 0

    @property
    def active(self) -> bool:
        """Whether the nominal gains are being held."""
        return self.remaining > 0

    def trigger(self) -> bool:
        """Start (or restart) the hold; returns whether this started a new fallback."""
        new = not self.active
        self.count += int(new)
        self.remaining = self.hold_decisions
        return new

    def tick(self) -> None:
        """One decision of the hold has passed."""
        self.remaining = max(0, self.remaining - 1)
