"""What the block path of the trot loop keeps of each physics step: :class:`StepLog`.

:meth:`toolkit.sim.TrotSimulation.run` fills one per block of control steps (the gain-tuning
env's decision) instead of building a :class:`~toolkit.sim.StepRecord` per step.

Examples
--------
>>> log = StepLog(12)
>>> log.count, log.tau.shape
(0, (0, 12))
"""

from __future__ import annotations

__all__ = ["StepLog"]

import math

import numpy as np


class StepLog:
    """What :meth:`~toolkit.sim.TrotSimulation.run` keeps of each step it logs, as arrays.

    What a block of control steps leaves for its statistics (the gain-tuning env's decision),
    without a :class:`~toolkit.sim.StepRecord` per step. While it runs, the rows go to lists
    (an append costs less than a write into an array, every 1 kHz step); the arrays are built
    when the run returns or raises, one per quantity, row ``i`` for logged step ``i``.

    Parameters
    ----------
    n_joints : int

    Attributes
    ----------
    tau, qdot : ndarray, shape (count, n_joints)
        Applied torques and the joint velocities they acted at.
    err2 : ndarray, shape (count,)
        Squared tracking error ``|q_ref - q|^2`` summed over joints.
    rp : ndarray, shape (count, 2)
        Base roll and pitch, rad.
    height : ndarray, shape (count,)
        Base height above the ground, m.
    count : int
        Steps logged by the last run.
    x : float
        Base position along ``x`` after the last logged step (NaN before any), m.
    """

    def __init__(self, n_joints: int) -> None:
        self.n_joints = int(n_joints)
        self.x = math.nan
        self._begin()
        self._end()

    def _begin(self) -> None:
        self._tau: list[np.ndarray] = []
        self._qdot: list[np.ndarray] = []
        self._error: list[np.ndarray] = []
        self._rp: list[float] = []  # roll, pitch, roll, pitch, ...
        self._height: list[float] = []

    def _end(self) -> None:
        self.count = len(self._height)
        if not self.count:
            empty = np.zeros((0, self.n_joints))
            self.tau, self.qdot, self.err2 = empty, empty.copy(), np.zeros(0)
            self.rp, self.height = np.zeros((0, 2)), np.zeros(0)
            return
        self.tau, self.qdot = np.array(self._tau), np.array(self._qdot)
        self.err2 = np.array([e @ e for e in self._error])  # e @ e as each step would
        self.rp = np.array(self._rp).reshape(self.count, 2)
        self.height = np.array(self._height)
