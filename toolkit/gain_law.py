"""The gain-update law, once: what the env and the deployed runtime both apply (numpy only).

The gain-tuning env (:class:`toolkit.envs.gain_tuning.Solo12GainTuningEnv`) and the deployed
:class:`toolkit.deploy.SafeGainScheduler` import these objects, so that a controller on a robot
applies the certified set exactly as the env did in training (the same floats):

- :class:`GainLaw`: an action in ``[-1, 1]^(groups x 3)`` to gains (delta or absolute), the
  projection onto the boxes and the fallback gains (the projected nominal gains);
- the per-leg stance/swing phase of the gain schedule is :mod:`toolkit.gait_phase`'s
  (:class:`~toolkit.gait_phase.GaitClock`, :class:`~toolkit.gait_phase.PhaseSchedule`);
- :func:`select_joint_gains`: each joint's gains from the action groups' gains and the phase;
- :class:`StabilityMonitor` and :class:`Fallback`: when the nominal gains take over, and for
  how long.

This module imports only numpy, the standard library and :mod:`toolkit.errors`: a runtime on a
robot loads neither the RL stack nor the analysis core.

Examples
--------
>>> law = GainLaw(np.array([[1.0, 0.0, 0.1]]), np.array([[3.0, 0.0, 0.3]]),
...               np.array([[2.0, 0.0, 0.2]]), "delta", 0.1)
>>> requested, applied = law.apply(np.array([[2.9, 0.0, 0.2]]), np.ones(3))
>>> requested.round(3).tolist(), applied.round(3).tolist()
([[3.1, 0.0, 0.22]], [[3.0, 0.0, 0.22]])
>>> law.decide(applied, np.ones(3), fallback_active=True)[1].tolist()  # held: nominal
[[2.0, 0.0, 0.2]]
"""

from __future__ import annotations

__all__ = [
    "Fallback",
    "GainLaw",
    "StabilityMonitor",
    "check_action_mode",
    "check_max_delta_fraction",
    "select_joint_gains",
]

import math

import numpy as np

from toolkit.errors import ToolkitInputError

try:  # np.clip's ufunc without np.clip's Python dispatch (about 2 us a call); the same floats
    from numpy._core.umath import clip as _clip  # type: ignore[attr-defined]
except ImportError:  # pragma: no cover - another numpy layout: the public wrapper
    _clip = np.clip
_isfinite = np.isfinite
_F64 = np.dtype(np.float64)


def select_joint_gains(
    gains: np.ndarray,
    joint_group: np.ndarray,
    leg_of_joint: np.ndarray,
    contacts: np.ndarray | None,
    contact_dependent: bool,
) -> np.ndarray:
    """Per-joint gains ``(n_joints, 3)`` from action-group gains ``(n_groups, 3)``.

    Parameters
    ----------
    gains : ndarray, shape (n_groups, 3)
    joint_group : ndarray of int, shape (2, n_joints)
        Action group of each joint, row 0 in stance (or always), row 1 in swing.
    leg_of_joint : ndarray of int, shape (n_joints,)
    contacts : ndarray of bool, shape (n_legs,), or None
        Per leg, stance (true) or swing; ignored unless ``contact_dependent``.
    contact_dependent : bool
        Whether the grouping switches with the phase (``"stance_swing"``).

    Examples
    --------
    >>> g = np.array([[1.0, 0, 0], [2.0, 0, 0]])
    >>> jg, legs = np.array([[0, 0], [1, 1]]), np.array([0, 1])
    >>> select_joint_gains(g, jg, legs, np.array([True, False]), True)[:, 0].tolist()
    [1.0, 2.0]
    """
    if contact_dependent and contacts is not None:
        swing = ~np.asarray(contacts, dtype=bool)[leg_of_joint]
        idx = np.where(swing, joint_group[1], joint_group[0])
    else:
        idx = joint_group[0]
    return gains[idx]


def check_action_mode(mode: str) -> None:
    """Refuse an action mode other than ``"delta"`` and ``"absolute"``.

    Examples
    --------
    >>> check_action_mode("delta")
    >>> check_action_mode("relative")
    Traceback (most recent call last):
    ...
    toolkit.errors.ToolkitInputError: action_mode must be 'delta' or 'absolute', got 'relative'
    """
    if mode not in ("delta", "absolute"):
        raise ToolkitInputError(f"action_mode must be 'delta' or 'absolute', got {mode!r}")


def check_max_delta_fraction(value: float) -> None:
    """Refuse a per-decision bound outside ``(0, 1]`` (the message shows ``value`` as given).

    Examples
    --------
    >>> check_max_delta_fraction(0.1)
    >>> check_max_delta_fraction(2)
    Traceback (most recent call last):
    ...
    toolkit.errors.ToolkitInputError: max_delta_fraction must be in (0, 1], got 2
    """
    if not (math.isfinite(value) and 0 < value <= 1):
        raise ToolkitInputError(f"max_delta_fraction must be in (0, 1], got {value}")


class GainLaw:
    """Actions to gains and gains into their boxes, per action group.

    Parameters
    ----------
    lower, upper : ndarray, shape (n_groups, 3)
        Each action group's box (its phase's box of a scheduled set).
    nominal : ndarray, shape (n_groups, 3)
        The nominal gains (the fallback and the replacement of non-finite gains).
    mode : {"delta", "absolute"}
        ``"delta"``: ``g <- g + a * (max_delta_fraction * (upper - lower))`` (the step per
        decision is one constant per box: in this grouping, for the same floats);
        ``"absolute"``: ``g = lower + (a + 1) / 2 * (upper - lower)``.
    max_delta_fraction : float
        Largest change per decision in delta mode, fraction of the box width, in ``(0, 1]``.
    project : bool
        Project into the boxes (else only repair negatives and non-finite values).

    Examples
    --------
    >>> law = GainLaw(np.zeros((1, 3)), np.ones((1, 3)), np.full((1, 3), 0.5), "absolute")
    >>> law.apply(None, [-1.0, 0.0, 1.0])[1].tolist(), law.normalised(np.ones((1, 3))).tolist()
    ([[0.0, 0.5, 1.0]], [[1.0, 1.0, 1.0]])
    """

    def __init__(
        self,
        lower: np.ndarray,
        upper: np.ndarray,
        nominal: np.ndarray,
        mode: str = "delta",
        max_delta_fraction: float = 0.05,
        project: bool = True,
    ) -> None:
        check_action_mode(mode)
        mdf = float(max_delta_fraction)
        check_max_delta_fraction(mdf)
        self.lower = np.array(lower, dtype=float)
        self.upper = np.array(upper, dtype=float)
        self.nominal = np.array(nominal, dtype=float)
        if not (self.lower.shape == self.upper.shape == self.nominal.shape) or (
            self.lower.ndim != 2 or self.lower.shape[1] != 3
        ):
            raise ToolkitInputError(
                f"gain-law bounds must all be (n_groups, 3), got {self.lower.shape}, "
                f"{self.upper.shape}, {self.nominal.shape}"
            )
        self.mode, self.max_delta_fraction, self.project_gains = mode, mdf, bool(project)
        self.width = self.upper - self.lower
        self._inv_width = np.divide(
            1.0, self.width, out=np.zeros_like(self.width), where=self.width > 0
        )
        self._has_width = self.width > 0
        self._max_step = self.max_delta_fraction * self.width  # per decision, delta mode
        self._shape, self._n, self._delta = self.lower.shape, self.lower.size, mode == "delta"
        self._all_finite = np.ones(self._shape, dtype=bool).tobytes()  # _finite's reference

    @property
    def shape(self) -> tuple[int, int]:
        """Shape of the gains: ``(n_groups, 3)``."""
        return (len(self.lower), 3)

    @property
    def action_size(self) -> int:
        """Length of the flat action vector (``3 x n_groups``, group-major)."""
        return 3 * len(self.lower)

    def project(self, gains: np.ndarray) -> np.ndarray:
        """Gains ``(n_groups, 3)`` inside the boxes (non-finite ones read as nominal); with
        projection off only negatives and non-finite values are repaired."""
        return self._project_into(np.asarray(gains, dtype=float), None)

    def fallback_gains(self) -> np.ndarray:
        """The gains the safe fallback applies: the nominal gains, projected."""
        return self.project(self.nominal)

    def apply(self, current: np.ndarray | None, action: object) -> tuple[np.ndarray, np.ndarray]:
        """``(requested, applied)`` gains for ``action`` from the ``current`` gains.

        The action is clipped to ``[-1, 1]`` (non-finite entries count as 0); ``current`` is
        only read in delta mode. The arithmetic is :meth:`apply_into`'s, into new arrays.

        Raises
        ------
        ToolkitInputError
            When the action does not hold one value per gain (its shape named).

        Examples
        --------
        >>> law = GainLaw(np.zeros((1, 3)), np.ones((1, 3)), np.full((1, 3), 0.5), "delta", 0.5)
        >>> requested, applied = law.apply(np.full((1, 3), 0.75), [1.0, float("nan"), -9.0])
        >>> requested.tolist(), applied.tolist()
        ([[1.25, 0.75, 0.25]], [[1.0, 0.75, 0.25]])
        """
        requested, applied = np.empty(self._shape), np.empty(self._shape)
        self.apply_into(current, self._action(action), requested, applied)
        return requested, applied

    def apply_into(
        self,
        current: np.ndarray | None,
        action: object,
        requested: np.ndarray,
        applied: np.ndarray | None = None,
    ) -> np.ndarray:
        """:meth:`apply` into a preallocated ``requested`` (and ``applied``), the same floats
        (the law's one body); returns the applied gains.

        Parameters
        ----------
        current : ndarray, shape (n_groups, 3), or None
            Read in delta mode only, before ``applied`` is written (it may be ``applied``'s
            memory, not ``requested``'s).
        action : array_like
            ``action_size`` values, any shape (a real-dtype array is cast straight into
            ``requested``, as ``np.asarray(action, dtype=float)`` would).
        requested : ndarray of float64, shape (n_groups, 3)
            Receives the requested gains.
        applied : ndarray of float64, shape (n_groups, 3), or None
            Receives the applied (projected) gains; ``None``: a new array.

        Raises
        ------
        ToolkitInputError
            A wrong-size action (as :meth:`apply`), or buffers that are not float64 arrays of
            shape ``(n_groups, 3)`` (or are the same array).

        Examples
        --------
        >>> law = GainLaw(np.zeros((1, 3)), np.ones((1, 3)), np.full((1, 3), 0.5), "absolute")
        >>> req = np.empty((1, 3))
        >>> law.apply_into(None, np.array([0.0, 3.0, np.inf], np.float32), req).tolist()
        [[0.5, 1.0, 0.5]]
        """
        shape = self._shape
        try:  # attribute checks (a non-array fails them too): cheaper than isinstance
            fits = (
                requested.shape == shape
                and requested.dtype == _F64
                and requested is not current
                and (
                    applied is None
                    or (
                        applied.shape == shape
                        and applied.dtype == _F64
                        and applied is not requested
                    )
                )
            )
        except AttributeError:
            fits = False
        if not fits:
            raise ToolkitInputError(
                f"apply_into needs float64 arrays of shape {shape}: requested (not the current "
                "gains) and applied (or None), two distinct arrays"
            )
        r = requested  # the action, clipped, then the step: every operation in place
        try:  # an array of the size: cast into r as np.asarray(action, dtype=float) casts
            if action.size != self._n:  # type: ignore[attr-defined]
                raise ValueError
            r[...] = action.reshape(shape)  # type: ignore[attr-defined]
        except (AttributeError, TypeError, ValueError):  # else converted as apply does, or refused
            r[...] = self._action(action).reshape(shape)
        if not self._finite(r):  # np.where(np.isfinite(a), a, 0.0), in place
            np.copyto(r, 0.0, where=~_isfinite(r))
        # minimum/maximum: np.clip's result here (no NaN left, nonzero bounds), less overhead.
        np.maximum(r, -1.0, out=r)
        np.minimum(r, 1.0, out=r)
        if self._delta:  # current + a * max_step
            np.multiply(r, self._max_step, out=r)
            np.add(current, r, out=r)  # type: ignore[arg-type]
        else:  # lower + 0.5 * (a + 1.0) * width, in Python's order of the operations
            np.add(r, 1.0, out=r)
            np.multiply(0.5, r, out=r)
            np.multiply(r, self.width, out=r)
            np.add(self.lower, r, out=r)
        return self._project_into(r, applied)

    def decide(
        self, current: np.ndarray, action: object, *, fallback_active: bool
    ) -> tuple[np.ndarray, np.ndarray]:
        """One decision's ``(requested, applied)`` gains: the action's (:meth:`apply`), or,
        while the fallback holds, the nominal gains (the action is ignored)."""
        if fallback_active:
            return self.nominal.copy(), self.fallback_gains()
        return self.apply(current, action)

    def normalised(self, gains: np.ndarray) -> np.ndarray:
        """Gains mapped to ``[-1, 1]`` over their box (0 where a box has zero width)."""
        return (2.0 * (gains - self.lower) * self._inv_width - 1.0) * self._has_width

    def change(self, old: np.ndarray, new: np.ndarray) -> np.ndarray:
        """Mean absolute change per gain (Kp, Ki, Kd) over groups, in box widths."""
        # np.mean's arithmetic (sum over axis 0, then divide) without its Python wrapper.
        return np.add.reduce(np.abs(new - old) * self._inv_width, axis=0) / len(new)

    def _finite(self, x: np.ndarray) -> bool:
        """Whether every entry of ``x`` (of the law's shape) is finite; exact and silent (a
        sum or a dot product would warn on an overflow or on ``inf - inf``) and cheaper than
        ``.all()``'s reduction (the bytes of a bool array are 0 and 1)."""
        return _isfinite(x).tobytes() == self._all_finite

    def _project_into(self, g: np.ndarray, out: np.ndarray | None) -> np.ndarray:
        """:meth:`project` of float64 ``g`` into ``out`` (``None``: a new array)."""
        if g.shape != self._shape or not self._finite(g):
            # The repair; another shape (projection off) broadcasts against the nominal gains.
            g = np.where(_isfinite(g), g, self.nominal)
        if not self.project_gains:
            return np.maximum(g, 0.0, out=out)
        return _clip(g, self.lower, self.upper, out=out)

    def _action(self, action: object) -> np.ndarray:
        """``action`` as a float array of ``action_size`` values, or its one-line error."""
        try:
            a = np.asarray(action, dtype=float)
        except (TypeError, ValueError):
            a = None
        n = self._n
        if a is None or a.size != n:
            got = "a ragged or non-numeric action" if a is None else f"shape {a.shape}"
            raise ToolkitInputError(
                f"action must have {n} values (shape ({n},) or {self.shape}), got {got}"
            )
        return a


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

    Examples
    --------
    >>> mon = StabilityMonitor(angle=0.35, height=0.13, tracking_rad=0.5)
    >>> mon.tripped(0.4, 0.0, 0.2), mon.tracking_tripped(float("nan"))
    (True, True)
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
