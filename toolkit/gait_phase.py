"""The gait phase of a scheduled gain set: which legs are in stance, sample by sample.

:class:`GaitClock` gives the trot's planned contacts as numbers and :class:`PhaseSchedule` turns
them into the per-leg phase the gains are selected by, with the certificate's hold after each
switch (see :mod:`toolkit.envs.certificate`). Both the gain-tuning env and the deployed
:class:`toolkit.deploy.SafeGainScheduler` use them, with :mod:`toolkit.gain_law`, so that the
robot switches its gains exactly as the env did in training.

Like :mod:`toolkit.gain_law`, this module imports only numpy and the standard library.
"""

from __future__ import annotations

__all__ = ["GaitClock", "PhaseSchedule"]

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class GaitClock:
    """The trot's planned contacts as numbers: ``period`` (s), ``duty`` (stance fraction)
    and each leg's phase ``offsets`` (0 or 0.5 for a trot pair), in the robot's leg order.

    Examples
    --------
    >>> GaitClock(0.45, 0.5, (0.0, 0.5, 0.5, 0.0)).contacts([0.1]).tolist()
    [[False, True, True, False]]
    """

    period: float
    duty: float
    offsets: tuple[float, ...]

    def __post_init__(self) -> None:
        # The offsets as an array once: contacts() runs every decision (not a field: eq,
        # repr and hash see the tuple only).
        object.__setattr__(self, "_offset", np.array(self.offsets, dtype=float))

    def contacts(self, times: Sequence[float] | np.ndarray) -> np.ndarray:
        """Planned stance flags ``(len(times), n_legs)`` (those of
        :meth:`toolkit.gait.TrotGait.contacts`, the same floats)."""
        offset: np.ndarray = self._offset  # type: ignore[attr-defined]
        phase = np.remainder(np.asarray(times, dtype=float) / self.period, 1.0)
        # TrotGait._leg_phase: swing while (phase - offset) % 1 < 1 - duty.
        return ~(np.remainder(phase[:, None] - offset, 1.0) < 1.0 - self.duty)


class PhaseSchedule:
    """Per-leg stance/swing phase of the gain schedule, one block of samples at a time.

    Parameters
    ----------
    clock : GaitClock
        The planned contacts.
    min_samples : (int, int) or None
        Least samples of a stance and a swing phase that began at a switch (a certificate's
        ``phase_samples``); ``None`` follows the plan exactly.

    Attributes
    ----------
    contacts : ndarray of bool, shape (n_legs,)
        The phase after the last committed sample (true: stance).
    phases : ndarray of bool, shape (samples, n_legs)
        The running block's phases (:meth:`begin`).

    Examples
    --------
    >>> sched = PhaseSchedule(GaitClock(0.45, 0.5, (0.0, 0.5, 0.5, 0.0)), (225, 225))
    >>> sched.reset(standing=True)
    >>> sched.begin(0.0, 0.001, 3).tolist()[0]
    [False, True, True, False]
    """

    def __init__(self, clock: GaitClock, min_samples: tuple[int, int] | None = None) -> None:
        self.clock = clock
        self.min_samples = None if min_samples is None else tuple(int(n) for n in min_samples)
        n_legs = len(clock.offsets)
        self.contacts = np.ones(n_legs, dtype=bool)
        self._age = np.zeros(n_legs, dtype=np.int64)  # samples in the current phase
        self._held = np.zeros(n_legs, dtype=bool)  # whether the current phase began at a switch
        self.phases = self.contacts[None, :]
        self._switches: list[int] = []  # the block's switch samples, popped from the end
        self._t0, self._dt, self._sample, self._next = 0.0, 1.0, 0, -1

    def reset(self, t: float = 0.0, *, standing: bool = False) -> None:
        """Start an episode in the planned phase at ``t`` (a first phase: never held), or with
        ``standing`` every leg in stance (the settling, on all four feet, before the gait)."""
        self.contacts = self.clock.contacts([t])[0]
        if standing:
            self.contacts[:] = True
        self._age[:] = 0
        self._held[:] = False
        self.hold(t)

    def hold(self, t: float) -> None:
        """A block in which the phases stay those committed (no physics runs)."""
        self.phases, self._t0, self._sample, self._switches, self._next = (
            self.contacts[None, :],
            t,
            0,
            [],
            -1,
        )

    def begin(self, t0: float, dt: float, n: int) -> np.ndarray:
        """The phases ``(n, n_legs)`` of the next ``n`` samples from ``t0``, at the times
        :meth:`toolkit.sim.TrotSimulation.run` steps (``t += dt``); not committed."""
        times = [t0]
        for _ in range(n - 1):
            times.append(times[-1] + dt)
        phases = self.block(times)
        self._t0, self._dt, self._sample = t0, dt, 0
        changed = np.logical_or.reduce(phases[1:] != phases[:-1], axis=1)
        self._switches = (np.flatnonzero(changed) + 1).tolist()[::-1]  # popped from the end
        self._next = self._switches.pop() if self._switches else -1
        return phases

    def advance(self) -> np.ndarray | None:
        """Once ahead of every sample of the block: its new phases where they switch, else
        ``None`` (the env's per-sample hook: cheap)."""
        i = self._sample
        self._sample = i + 1
        if i != self._next:
            return None
        self._next = self._switches.pop() if self._switches else -1
        return self.phases[i]

    def index(self, t: float) -> int:
        """The block's sample at time ``t`` (clamped to the block)."""
        i = round((t - self._t0) / self._dt)
        return min(max(i, 0), len(self.phases) - 1)

    def block(self, times: Sequence[float]) -> np.ndarray:
        """The phases ``(len(times), n_legs)`` of the next samples (not committed)."""
        planned = self.clock.contacts(times)
        if self.min_samples is not None:
            # Only a leg whose plan leaves its phase in the block can need a hold (most
            # decisions have no switch at all).
            for leg in np.flatnonzero(np.logical_or.reduce(planned != self.contacts, axis=0)):
                self._hold(planned[:, leg], int(leg))
        self.phases = planned
        return planned

    def _hold(self, col: np.ndarray, leg: int) -> None:
        """Delay, in place, the switches of ``col`` that would end a held phase too early."""
        assert self.min_samples is not None
        state, age, pos, n = bool(self.contacts[leg]), int(self._age[leg]), 0, len(col)
        held = bool(self._held[leg])
        while pos < n:
            rest = np.flatnonzero(col[pos:] != state)
            if not len(rest):
                return
            i = pos + int(rest[0])
            need = self.min_samples[0 if state else 1] - (age + i - pos)
            if held and need > 0:
                stop = min(i + need, n)
                col[i:stop] = state
                age, pos = age + stop - pos, stop
                continue  # the plan may still (or again) switch at stop
            state, age, held, pos = not state, 0, True, i

    def commit(self, k: int) -> None:
        """Advance by the first ``k`` samples of the last :meth:`block` (those that ran)."""
        rows = self.phases[:k]
        n = len(rows)
        if not n:
            return
        changed = rows != np.vstack([self.contacts[None, :], rows[:-1]])  # (n, n_legs)
        switched = np.logical_or.reduce(changed, axis=0)
        last = n - 1 - np.argmax(changed[::-1], axis=0)  # each leg's last switch in the block
        self._age = np.where(switched, n - last, self._age + n)
        self._held = self._held | switched
        self.contacts = rows[-1].copy()
