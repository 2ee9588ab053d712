"""Stage 3: stability margins of thousands of loops at once (the vectorised engine).

The engine (:mod:`toolkit.margins.engine`) takes any :class:`LoopBatch` (declared in
:mod:`~toolkit.margins.protocol`, with the optional :class:`FactoredLoopBatch` and
:class:`RowwiseLoopBatch` capabilities of its fast paths) and returns a frozen :class:`Margins`;
its parts are the log-grid scan (:mod:`~toolkit.margins.grid`, a frozen
:class:`~toolkit.margins.grid.GridScan`), the bracket refinement (:mod:`~toolkit.margins.refine`),
the crossovers hidden inside a grid interval (:mod:`~toolkit.margins.hidden`), the sensitivity
peaks (:mod:`~toolkit.margins.peaks`) and the exact polynomial roots
(:mod:`~toolkit.margins.polyroots`).

Examples
--------
>>> import numpy as np
>>> from toolkit.margins import TransferFunctionLoops, margins
>>> m = margins(TransferFunctionLoops(np.array([[0, 0, 0, 1.0]]), np.array([[1.0, 2, 1, 0]])))
>>> round(float(m.gain_margin_db[0]), 2)
6.02
"""

from toolkit.margins.engine import (
    Margins,
    TransferFunctionLoops,
    closed_loop_poles,
    is_stable,
    margins,
)
from toolkit.margins.protocol import FactoredLoopBatch, LoopBatch, RowwiseLoopBatch

__all__ = [
    "FactoredLoopBatch",
    "LoopBatch",
    "Margins",
    "RowwiseLoopBatch",
    "TransferFunctionLoops",
    "closed_loop_poles",
    "is_stable",
    "margins",
]
