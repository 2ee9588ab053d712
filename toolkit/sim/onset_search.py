"""The onset search of the stance validation: a bracketed bisection and a growth test.

:func:`bisect_onset` finds the gain where a stability test switches (the bracket rule of
:meth:`toolkit.sim.validation.LegRig.measured_limit`), for the simulator's measured onsets and
the models' predicted ones alike; :func:`grows` tells a growing real pole (the dead-load
``kp_low`` onset: the stance sinks or slides, no oscillation) from a decaying response.
Both are re-exported by :mod:`toolkit.sim.stance_validation`, which uses them.

Examples
--------
>>> round(bisect_onset(lambda g: g > 3.0, 1.0, "up", rel_width=1e-6), 4)
3.0
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from toolkit.errors import ToolkitInputError

__all__ = ["bisect_onset", "grows"]


def bisect_onset(
    unstable: Callable[[float], bool],
    start: float,
    direction: str,
    guess: float | None = None,
    rel_width: float = 1e-9,
) -> float:
    """The gain where ``unstable`` switches, moving ``direction`` (``"up"``/``"down"``).

    The bracket starts at ``guess`` (default ``start``) -/+ 10% and widens by 1.3 until
    ``unstable`` confirms it (as :meth:`toolkit.sim.validation.LegRig.measured_limit`), on
    either side of the guess, so a guess only saves calls; ``start`` bounds the search:
    ``"down"`` bisects ``1 / g`` and gives ``0.0`` when the loop is still stable at
    ``1e-3 start``, ``"up"`` gives ``inf`` when it is stable beyond ``1e3 start``; ``nan``
    when no stable gain lies within those factors.

    Examples
    --------
    >>> round(bisect_onset(lambda g: g > 2.0, 1.0, "up"), 6)
    2.0
    >>> round(bisect_onset(lambda g: g < 0.5, 1.0, "down", guess=0.4, rel_width=1e-3), 2)
    0.5
    >>> round(bisect_onset(lambda g: g < 2.5, 1.0, "down", rel_width=1e-3), 2)  # above start
    2.5
    """
    if direction not in ("up", "down"):
        raise ToolkitInputError(f"direction must be 'up' or 'down', got {direction!r}")
    if start <= 0:
        raise ToolkitInputError(f"the start gain must be > 0, got {start}")
    flip = direction == "down"

    def bad(x: float) -> bool:  # x: the gain moved "up" (1 / g for "down")
        return unstable(1.0 / x if flip else x)

    base = 1.0 / start if flip else start
    g0 = start if guess is None or not (math.isfinite(guess) and guess > 0) else guess
    x0 = 1.0 / g0 if flip else g0
    lo, hi = 0.9 * x0, 1.1 * x0
    while bad(lo):  # the bracket's stable end: below the guess
        lo, hi = 0.7 * lo, lo
        if lo < 1e-3 * base:
            return math.nan
    while not bad(hi):  # its unstable end: above
        lo, hi = hi, 1.3 * hi
        if hi > 1e3 * base:
            return 0.0 if flip else math.inf
    while hi / lo - 1 > rel_width:
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if not bad(mid) else (lo, mid)
    x = math.sqrt(lo * hi)
    return 1.0 / x if flip else x


def grows(y: np.ndarray, dt: float, window_s: float, saturated: bool = False) -> tuple[bool, float]:
    """Growth test for a real pole: ``(grows, sigma)`` of the first difference of ``y``.

    ``sigma`` (1/s) is the growth rate of the RMS of ``diff(y)`` from the window
    ``[T - 2W, T - W]`` to ``[T - W, T]``, the largest over the columns of ``y``
    (shape ``(n,)`` or ``(n, m)``); late windows, so the fast modes have decayed.

    Examples
    --------
    >>> t = np.arange(1500) * 1e-3
    >>> grows(1 - np.exp(-2 * t), 1e-3, 0.3)[0], grows(np.exp(0.5 * t), 1e-3, 0.3)[0]
    (False, True)
    """
    y = np.asarray(y, dtype=float)
    y = y[:, None] if y.ndim == 1 else y
    w = round(window_s / dt)
    d1 = np.diff(y, axis=0)
    early = np.sqrt(np.mean(d1[-2 * w : -w] ** 2, axis=0))
    late = np.sqrt(np.mean(d1[-w:] ** 2, axis=0))
    if not np.all(np.isfinite(late)) or np.any(early == 0):
        return True, math.inf
    sigma = float(np.max(np.log(np.maximum(late, 1e-300) / early) / (w * dt)))
    return bool(saturated or sigma >= 0.0), sigma
