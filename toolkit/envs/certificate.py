"""What the env enforces of a switching certificate, and ``info["in_certificate"]``.

A switching-certified gain set (:attr:`toolkit.certify.gainset.GainSet.switching_certified`)
proves decay for (see :mod:`toolkit.certify.lmi`): gains anywhere in the phase's box at every
sample (the stance box while a joint's leg is in stance, the swing box while in swing), the
toolkit's discrete PID at the certified period, and stance and swing phases of at least
``phase_samples`` samples each (the trot's). Two objects hold the env to that:

- :class:`PhaseSchedule`: per leg, the stance/swing phase that selects the gains, sample by
  sample. It follows the gait's planned contacts (:meth:`toolkit.gait.TrotGait.contacts`, the
  same floats, :func:`planned_contacts`), except that, under a certificate, a phase that began
  at a switch is held until it has lasted its ``phase_samples``: the gait clock accumulates
  ``t += dt``, so a 225-sample trot phase is planned as 224, 225 or 226 samples, and a
  224-sample phase is outside the proof. The hold delays such a switch by one sample (the
  planned switch times lie within one sample of the exact grid, so the lag never grows). The
  first phase of an episode (from the reset, its settling included) is not held: it starts the
  trajectory, not at a switch, and only costs the proof's bounded transient. Under a
  certificate the settling before the gait counts as stance for every leg (it stands on all
  four feet; the plan at ``t = 0`` would put the first swing pair on swing gains there).
- :class:`CertificateGuard`: whether the gains applied over a run of samples lay in the
  certified box of each joint's phase at every sample (exact bounds: the certificate covers
  its box, not a tolerance around it).

The guard is *active* only when the set carries a certificate whose model the env runs: every
group's switching model is ``"arbitrary in the box at every sample"``, its law is the env's
PID (period, derivative filter, delay) and the env's trot phases are at least its
``phase_samples``. Otherwise (a margin-only or provisional set, another trot, another law)
``in_certificate`` is always false and the schedule follows the plan unchanged.

Examples
--------
>>> from toolkit.robots import load_robot
>>> from toolkit.sim.runner import trot_gait
>>> gait = trot_gait(load_robot("solo12"))
>>> planned_contacts(gait, [0.0, 0.3]).tolist()
[[False, True, True, False], [True, False, False, True]]
>>> sched = PhaseSchedule(gait, (225, 225))
>>> sched.reset()
>>> times = [0.0]
>>> for _ in range(999):
...     times.append(times[-1] + 0.001)
>>> block = sched.block(times)
>>> sched.commit(len(times))
>>> [int(i) + 1 for i in np.flatnonzero(block[1:, 0] != block[:-1, 0])]  # every 225 samples
[225, 450, 675, 900]
"""

from __future__ import annotations

__all__ = ["CertificateGuard", "PhaseSchedule", "gait_clock", "planned_contacts"]

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

import toolkit.gait_phase as _phase
from toolkit.gait import TrotConfig, TrotGait
from toolkit.gait_phase import GaitClock
from toolkit.pid import PIDConfig
from toolkit.plants import PHASES

if TYPE_CHECKING:
    from toolkit.certify.gainset import GainSet
    from toolkit.envs.actions import GainGrouping

#: The switching model the guard enforces (the only one :mod:`toolkit.certify.lmi` proves).
ARBITRARY = "arbitrary in the box at every sample"


def planned_contacts(gait: TrotGait, times: Sequence[float] | np.ndarray) -> np.ndarray:
    """The gait's planned stance flags ``(len(times), n_legs)``: ``gait.contacts(t)`` per time,
    vectorised with the same floating-point operations (so the same booleans).

    >>> from toolkit.robots import load_robot
    >>> from toolkit.sim.runner import trot_gait
    >>> planned_contacts(trot_gait(load_robot("solo12")), [0.1]).tolist()
    [[False, True, True, False]]
    """
    return gait_clock(gait).contacts(times)


def gait_clock(gait: TrotGait) -> GaitClock:
    """The numbers of a trot's planned contacts (:class:`toolkit.gait_phase.GaitClock`): its
    period, duty and each leg's phase offset (0, or 0.5 for the second trot pair).

    >>> from toolkit.robots import load_robot
    >>> from toolkit.sim.runner import trot_gait
    >>> gait_clock(trot_gait(load_robot("solo12"))).offsets
    (0.0, 0.5, 0.5, 0.0)
    """
    cfg = gait.config
    pair_of = {leg: i for i, pair in enumerate(gait.pairs) for leg in pair}
    offsets = tuple(pair_of.get(leg, 0) * 0.5 for leg in gait.robot.legs)
    return GaitClock(float(cfg.period), float(cfg.duty), offsets)


class PhaseSchedule(_phase.PhaseSchedule):
    """Per-leg stance/swing phase of the env's gain schedule, one block of samples at a time
    (:class:`toolkit.gait_phase.PhaseSchedule` over the gait's clock, :func:`gait_clock`).

    Parameters
    ----------
    gait : TrotGait
        The planned contacts.
    min_samples : (int, int) or None
        Least samples of a stance and a swing phase that began at a switch (a certificate's
        ``phase_samples``); ``None`` follows the plan exactly.
    """

    def __init__(self, gait: TrotGait, min_samples: tuple[int, int] | None = None) -> None:
        super().__init__(gait_clock(gait), min_samples)
        self.gait = gait


class CertificateGuard:
    """Checks gains against a gain set's switching certificate, per joint and phase.

    Parameters
    ----------
    gain_set : GainSet
    grouping : GainGrouping
        Which action group drives each joint in each phase.
    pid_config : PIDConfig
        The env's discrete law.
    trot : TrotConfig
        The env's trot (its phases in whole samples:
        :func:`toolkit.certify.lmi.trot_phase_samples`).

    Attributes
    ----------
    active : bool
        Whether the set's certificate covers the env's law and gait (else nothing is inside).
    reason : str
        Why it is not active (empty when it is).
    min_samples : (int, int) or None
        Stance and swing samples a switched-to phase must last (``None`` when not active).
    """

    def __init__(
        self,
        gain_set: GainSet,
        grouping: GainGrouping,
        pid_config: PIDConfig,
        trot: TrotConfig,
    ) -> None:
        self.grouping = grouping
        self.active, self.reason, self.min_samples = False, "", None
        proofs = gain_set.switching
        if not (gain_set.certified and proofs is not None):
            self.reason = "the gain set has no switching certificate"
            return
        # A set with a proof was loaded through toolkit.certify.lmi already: no new import cost.
        from toolkit.certify.lmi import trot_phase_samples
        from toolkit.certify.proof import certificate_from_dict

        certs = [certificate_from_dict(proofs[g], f"group {g}") for g in gain_set.groups]
        need = {ph: max(int(c.switching["phase_samples"][ph]) for c in certs) for ph in PHASES}
        models = {str(c.switching.get("gains")) for c in certs}
        if models != {ARBITRARY}:
            self.reason = f"switching model {sorted(models)} is not enforced by the env"
        elif any(c.config != pid_config for c in certs):
            self.reason = f"the certified law differs from the env's PID {pid_config}"
        else:
            have = trot_phase_samples(trot, pid_config.dt)
            if any(have[ph] < need[ph] for ph in PHASES):
                self.reason = f"the trot's phases {have} are shorter than certified {need}"
        if self.reason:
            return
        self.active, self.min_samples = True, (need["stance"], need["swing"])
        # Per phase and joint, the certificate's own box (exact: no tolerance).
        joint_type = grouping.box_of[grouping.joint_group[0]]
        self._lower = np.array(
            [[certs[t].boxes[ph][0] for t in joint_type] for ph in PHASES], dtype=float
        )
        self._upper = np.array(
            [[certs[t].boxes[ph][1] for t in joint_type] for ph in PHASES], dtype=float
        )
        # Per action group, the intersection of the boxes of the phases it can drive: gains in
        # it are inside whatever the schedule did (the common case, checked first).
        lo, hi = np.full((grouping.n_groups, 3), -np.inf), np.full((grouping.n_groups, 3), np.inf)
        for row in (0, 1):
            for j, g in enumerate(grouping.joint_group[row]):
                lo[g] = np.maximum(lo[g], self._lower[row, j])
                hi[g] = np.minimum(hi[g], self._upper[row, j])
        self._group_lo, self._group_hi = lo, hi

    def inside_decision(
        self,
        gains: np.ndarray,
        phases: np.ndarray,
        trip: int | None = None,
        fallback: np.ndarray | None = None,
    ) -> bool:
        """:meth:`inside` for a decision: ``gains`` over the ``phases`` of its samples, or up
        to sample ``trip`` and the ``fallback`` gains from there (the monitor tripped)."""
        if trip is None or fallback is None or trip >= len(phases):
            return self.inside(gains, phases)
        return self.inside(gains, phases[:trip]) and self.inside(fallback, phases[trip:])

    def inside(self, gains: np.ndarray, phases: np.ndarray) -> bool:
        """Whether action-group gains ``(n_groups, 3)`` applied over samples whose leg phases
        are ``phases`` ``(samples, n_legs)`` (true: stance) lay in each joint's box of its
        phase at every sample; false when the guard is not active."""
        if not self.active:
            return False
        g = np.asarray(gains, dtype=float)
        inside = np.logical_and.reduce  # ndarray.all without its Python wrapper
        if inside(g >= self._group_lo, axis=None) and inside(g <= self._group_hi, axis=None):
            return True
        legs = np.asarray(phases, dtype=bool)
        leg_of = self.grouping.leg_of_joint
        some_stance = np.logical_or.reduce(legs, axis=0)  # (n_legs,)
        some_swing = np.logical_or.reduce(~legs, axis=0)
        used = np.stack([some_stance[leg_of], some_swing[leg_of]])  # (2, joints)
        joint = g[self.grouping.joint_group]  # (2, joints, 3): stance row, swing row
        ok = inside((joint >= self._lower) & (joint <= self._upper), axis=2)
        return bool(inside(ok | ~used, axis=None))
