"""What the margin engine asks of a batch of loops: the :class:`LoopBatch` protocol.

:class:`LoopBatch` is what every batch must supply. Two optional capabilities let the engine
take faster paths, each found by ``isinstance`` (the protocols are runtime-checkable), never by
looking for a method name:

* :class:`FactoredLoopBatch`: loops of shape ``(N, M)`` that factorise as ``L = C[n] P[m]``;
  the grid pass (:func:`toolkit.margins.grid.scan_factored`) works on the factors.
* :class:`RowwiseLoopBatch`: loops that bind a fixed set of rows once for all refinement
  iterations (:func:`toolkit.margins.refine.rows_evaluator`), and may give the peak
  objectives ``|S|^2`` and ``|T|^2`` directly (:func:`toolkit.margins.peaks.sensitivity_peaks`).

A class declares what it implements by subclassing the protocols
(:class:`~toolkit.margins.TransferFunctionLoops`: :class:`LoopBatch`;
:class:`toolkit.loops.PIDPlantLoops`: both capabilities); a class that only has the methods
qualifies as well.

Examples
--------
>>> from toolkit.margins import TransferFunctionLoops
>>> tf = TransferFunctionLoops([1.0], [1.0, 1.0])
>>> isinstance(tf, LoopBatch), isinstance(tf, FactoredLoopBatch), isinstance(tf, RowwiseLoopBatch)
(True, False, False)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["Evaluate", "FactoredLoopBatch", "LoopBatch", "RowwiseLoopBatch"]

#: ``(rows, omega) -> values`` of the bound loops ``index[rows]``, one frequency (rad/s) each.
Evaluate = Callable[[np.ndarray, np.ndarray], np.ndarray]


@runtime_checkable
class LoopBatch(Protocol):
    """A batch of SISO loop transfer functions ``L`` (``K = prod(shape)`` loops, C order).

    ``dt`` is 0.0 for continuous time, else the sample time (s). ``frequency_response(omega)``
    maps ``(G,)`` rad/s to ``(K, G)`` complex ``L(j w)`` / ``L(exp(j w dt))``;
    ``frequency_response_at(index, omega)`` evaluates one frequency per listed loop;
    ``characteristic_polynomial()`` is ``(K, n+1)`` real, highest power first, minimal form;
    ``frequency_band()`` brackets all pole/zero break frequencies.

    >>> from toolkit.margins import TransferFunctionLoops
    >>> isinstance(TransferFunctionLoops([1.0], [1.0, 1.0]), LoopBatch)
    True
    """

    @property
    def dt(self) -> float:
        """Sample time (s), 0.0 for continuous loops."""
        ...

    @property
    def shape(self) -> tuple[int, ...]:
        """Batch shape: the shape of every field of the engine's result."""
        ...

    def frequency_response(self, omega: np.ndarray) -> np.ndarray:
        """``(K, G)`` complex ``L`` on a shared frequency vector (rad/s)."""
        ...

    def frequency_response_at(self, index: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """``(P,)`` complex ``L`` of loop ``index[p]`` at ``omega[p]``."""
        ...

    def characteristic_polynomial(self) -> np.ndarray:
        """``(K, n+1)`` closed-loop characteristic polynomials, highest power first."""
        ...

    def frequency_band(self) -> tuple[float, float]:
        """``(w_lo, w_hi)`` rad/s bracketing every pole and zero break frequency."""
        ...


@runtime_checkable
class FactoredLoopBatch(LoopBatch, Protocol):
    """Loops of shape ``(N, M)`` with ``L[n, m] = C[n] P[m]`` at every frequency.

    ``frequency_response_factors(omega)`` gives ``C`` ``(N, G)`` and ``P`` ``(M, G)``; flattened
    loop ``n * M + m`` is ``C[n] * P[m]``. The grid pass then costs ``(N + M) G`` complex
    evaluations instead of ``N M G``.

    >>> from toolkit.loops import pid_loops
    >>> from toolkit.plants import JointPlant, PlantFamily
    >>> fam = PlantFamily("g", (JointPlant("g", "j", "op", 1e-3, 0.0, 1e-3, 0.0, 1e-3),), 1e-3)
    >>> isinstance(pid_loops(np.array([[3.0, 0.0, 0.3]]), fam), FactoredLoopBatch)
    True
    """

    def frequency_response_factors(self, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The factors ``C`` ``(N, G)`` and ``P`` ``(M, G)`` on a shared grid (rad/s)."""
        ...


@runtime_checkable
class RowwiseLoopBatch(LoopBatch, Protocol):
    """Loops that bind a fixed set of rows once, for the iterations of the refinement.

    ``rows_response(index)`` returns an :data:`Evaluate` of ``L`` for loops ``index[rows]``;
    ``rows_peak_objectives(index)`` returns two of ``|S|^2`` and ``|T|^2`` for the same loops,
    or None where the loops have no cheaper form of them than ``L`` itself.

    >>> from toolkit.loops import pid_loops
    >>> from toolkit.plants import JointPlant, PlantFamily
    >>> fam = PlantFamily("g", (JointPlant("g", "j", "op", 1e-3, 0.0, 1e-3, 0.0, 1e-3),), 1e-3)
    >>> isinstance(pid_loops(np.array([[3.0, 0.0, 0.3]]), fam), RowwiseLoopBatch)
    True
    """

    def rows_response(self, index: np.ndarray) -> Evaluate:
        """``(rows, omega) -> L`` of loops ``index[rows]``, one frequency each."""
        ...

    def rows_peak_objectives(self, index: np.ndarray) -> tuple[Evaluate, Evaluate] | None:
        """``(rows, omega) -> |S|^2`` and ``-> |T|^2`` of loops ``index[rows]``, or None."""
        ...
