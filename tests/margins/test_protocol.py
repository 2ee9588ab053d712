"""The declared loop-batch protocol: capabilities found by isinstance, a frozen grid result."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from numpy.testing import assert_allclose

from toolkit.loops import PIDPlantLoops, pid_loops
from toolkit.margins import (
    FactoredLoopBatch,
    LoopBatch,
    RowwiseLoopBatch,
    TransferFunctionLoops,
    margins,
)
from toolkit.margins.grid import GridScan, log_grid, scan
from toolkit.margins.refine import rows_evaluator
from toolkit.pid import PIDConfig
from toolkit.plants import JointPlant, PlantFamily

GAINS = np.array([[3.0, 0.0, 0.3], [5.0, 10.0, 0.2], [1.0, 2.0, 0.05], [8.0, 4.0, 0.6]])


@pytest.fixture(scope="module")
def family() -> PlantFamily:
    plants = tuple(  # J, k, b, rotor inertia, dt; one open-loop unstable stance plant
        JointPlant("KFE", "j", op, 2.5e-3, k, b, 3.6e-4, 1e-3)
        for op, k, b in (("swing", 0.0, 2e-3), ("stance", -0.4, 3e-4), ("stance", 0.3, 1e-4))
    )
    return PlantFamily("KFE", plants, 1e-3)


class _Required:
    """Only the required LoopBatch members, forwarded: the engine's generic paths."""

    def __init__(self, loops: LoopBatch) -> None:
        self._loops = loops

    @property
    def dt(self) -> float:
        return self._loops.dt

    @property
    def shape(self) -> tuple[int, ...]:
        return self._loops.shape

    def frequency_response(self, omega: np.ndarray) -> np.ndarray:
        return self._loops.frequency_response(omega)

    def frequency_response_at(self, index: np.ndarray, omega: np.ndarray) -> np.ndarray:
        return self._loops.frequency_response_at(index, omega)

    def characteristic_polynomial(self) -> np.ndarray:
        return self._loops.characteristic_polynomial()

    def frequency_band(self) -> tuple[float, float]:
        return self._loops.frequency_band()


class _Rowwise(_Required):
    """The required members plus the row-wise capability, without subclassing a protocol."""

    def rows_response(self, index):
        return self._loops.rows_response(index)

    def rows_peak_objectives(self, index):
        return self._loops.rows_peak_objectives(index)


def test_classes_declare_their_capabilities(family: PlantFamily) -> None:
    pid = pid_loops(GAINS, family)
    tf = TransferFunctionLoops([1.0], [1.0, 1.0])
    # declared by subclassing (issubclass is refused: the protocols have property members)
    assert {FactoredLoopBatch, RowwiseLoopBatch, LoopBatch} <= set(PIDPlantLoops.__mro__)
    assert LoopBatch in TransferFunctionLoops.__mro__
    assert FactoredLoopBatch not in TransferFunctionLoops.__mro__
    assert isinstance(pid, FactoredLoopBatch) and isinstance(pid, RowwiseLoopBatch)
    assert isinstance(tf, LoopBatch)
    assert not isinstance(tf, FactoredLoopBatch) and not isinstance(tf, RowwiseLoopBatch)


def test_capabilities_are_structural(family: PlantFamily) -> None:
    """A class with the methods qualifies without naming the protocol; one without does not."""
    pid = pid_loops(GAINS, family)
    assert isinstance(_Required(pid), LoopBatch)
    assert not isinstance(_Required(pid), RowwiseLoopBatch)
    assert isinstance(_Rowwise(pid), RowwiseLoopBatch)
    assert not isinstance(_Rowwise(pid), FactoredLoopBatch)
    assert not isinstance(object(), LoopBatch)


def test_rows_evaluator_takes_the_rowwise_binding(family: PlantFamily) -> None:
    pid = pid_loops(GAINS, family, PIDConfig(dt=0.0))
    idx = np.array([0, 5, 11])
    rows, w = np.array([0, 2]), np.array([3.0, 40.0])
    bound = rows_evaluator(pid, idx)
    generic = rows_evaluator(_Required(pid), idx)
    assert bound.__qualname__.startswith("PIDPlantLoops.rows_response")
    assert not generic.__qualname__.startswith("PIDPlantLoops")
    assert_allclose(bound(rows, w), generic(rows, w), rtol=1e-12)


@pytest.mark.parametrize("dt", [0.0, 1e-3])
@pytest.mark.parametrize("wrapper", [_Required, _Rowwise])
def test_fast_paths_agree_with_the_generic_ones(family: PlantFamily, dt: float, wrapper) -> None:
    """The factored grid pass and the row-wise refinement give the generic paths' margins."""
    pid = pid_loops(GAINS, family, PIDConfig(dt=dt))
    fast, generic = margins(pid), margins(wrapper(pid))
    assert generic.gain_margin_db.shape == fast.gain_margin_db.shape == (4, 3)
    for name in ("gain_margin_db", "phase_margin_deg", "ms", "mt", "gain_crossover_rad_s"):
        assert_allclose(getattr(generic, name), getattr(fast, name), rtol=1e-7, err_msg=name)
    assert np.array_equal(generic.stable, fast.stable)
    assert np.isfinite(fast.phase_margin_deg).all()


def test_grid_scan_is_frozen() -> None:
    tf = TransferFunctionLoops([[2.0], [4.0]], [[1.0, 3.0, 2.0, 0.0], [1.0, 3.0, 2.0, 0.0]])
    u = log_grid(1.0, 2.0, 1e4, 40, False)
    g = scan(tf, np.exp(u), False)
    assert isinstance(g, GridScan)
    assert g.s_peak_index.shape == g.s_peak_sq.shape == g.l0.shape == (2,)
    assert g.l_nyquist is None
    assert sorted(g.edge_log_mag) == [0, 1, u.size - 2, u.size - 1]
    with pytest.raises(dataclasses.FrozenInstanceError):
        g.l0 = np.zeros(2)  # type: ignore[misc]
    with pytest.raises(TypeError):
        g.edge_log_mag[0] = np.zeros(2)  # type: ignore[index]
    # one gain and one phase crossover per loop, each in its own grid interval
    assert sorted(g.gain_brackets[0].tolist()) == [0, 1]
    assert sorted(g.phase_brackets[0].tolist()) == [0, 1]


def test_margins_leave_the_scan_unchanged() -> None:
    """The peak search works on copies: a grid scan can be read after the engine ran."""
    from toolkit.margins.peaks import sensitivity_peaks

    tf = TransferFunctionLoops([400.0], [1.0, 0.0])  # gain crossover at 400, above the grid
    u = np.log(np.logspace(-1, 1, 41))
    g = scan(tf, np.exp(u), False)
    before = (g.s_peak_sq.copy(), g.t_peak_sq.copy())
    ms, _, mt = sensitivity_peaks(tf, u, g, np.array([0]), np.array([np.log(400.0)]), False)
    assert np.array_equal(g.s_peak_sq, before[0]) and np.array_equal(g.t_peak_sq, before[1])
    assert_allclose(ms, 1.0, rtol=1e-6)  # L = 400/s: |S| rises monotonically to 1
    assert_allclose(mt, 1.0, rtol=1e-6)  # |T| falls from 1 at w = 0
