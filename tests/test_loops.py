"""PID x joint-plant loops: the fast path agrees with generic transfer functions."""

import control
import numpy as np
import pytest
from numpy.testing import assert_allclose

from toolkit.errors import ToolkitInputError
from toolkit.loops import family_margins, pid_loops
from toolkit.margins import TransferFunctionLoops, margins
from toolkit.pid import PIDConfig, pid_transfer_function
from toolkit.plants import linearize
from toolkit.robots import load_robot


@pytest.fixture(scope="module")
def family():
    return linearize(load_robot("solo12"))["KFE"]


GAINS = np.array([[3.0, 0.0, 0.3], [5.0, 10.0, 0.2], [1.0, 2.0, 0.05], [3.0, 0.0, 0.7]])


@pytest.mark.parametrize("dt", [0.0, 0.001])
def test_fast_path_equals_polynomial_loops(family, dt):
    cfg = PIDConfig(dt=dt)
    loops = pid_loops(GAINS, family, cfg)
    w = np.logspace(-1, np.log10(np.pi / 0.001) - 0.01, 64)
    fast = loops.frequency_response(w)
    for k in (0, 7, 100, len(family) + 3, 3 * len(family) + 5):
        n, m = divmod(k, len(family))
        plant = family.plants[m]
        tf = pid_transfer_function(GAINS[n], cfg) * (
            plant.discrete_tf() if dt else plant.continuous_tf()
        )
        ref = tf(np.exp(1j * w * dt)) if dt else tf(1j * w)
        # python-control multiplies out badly scaled polynomials: agree to ~1e-6 relative.
        assert_allclose(fast[k], ref, rtol=1e-5)
        assert_allclose(loops.frequency_response_at(np.full(w.size, k), w), ref, rtol=1e-5)


def test_margins_fast_path_equal_generic_path(family):
    cfg = PIDConfig(dt=0.001)
    m_fast = family_margins(GAINS, family, cfg)
    tfs = [pid_transfer_function(g, cfg) * p.discrete_tf() for g in GAINS for p in family]
    m_gen = margins(TransferFunctionLoops.from_control(tfs))
    assert_allclose(m_fast.gain_margin_db.ravel(), m_gen.gain_margin_db, rtol=1e-6)
    assert_allclose(m_fast.phase_margin_deg.ravel(), m_gen.phase_margin_deg, rtol=1e-6)
    assert_allclose(m_fast.ms.ravel(), m_gen.ms, rtol=1e-6)
    assert np.array_equal(m_fast.stable.ravel(), m_gen.stable)


def test_chunking_does_not_change_results(family):
    rng = np.random.default_rng(1)
    gains = np.column_stack([rng.uniform(1, 8, 40), rng.uniform(0, 5, 40), rng.uniform(0, 0.5, 40)])
    whole = family_margins(gains, family)
    parts = family_margins(gains, family, chunk=len(family) * 7)
    # Chunks have their own frequency bands, so refined peaks agree to refinement accuracy.
    assert_allclose(parts.ms, whole.ms, rtol=1e-5)
    assert np.array_equal(parts.stable, whole.stable)


def test_stability_matches_python_control_poles(family):
    cfg = PIDConfig(dt=0.001)
    m = family_margins(GAINS, family, cfg)
    for n, g in enumerate(GAINS):
        for k in (0, 50, 115):
            loop = pid_transfer_function(g, cfg) * family.plants[k].discrete_tf()
            poles = control.feedback(loop, 1).poles()
            assert bool(m.stable[n, k]) == bool(np.all(np.abs(poles) < 1))


def test_kd_chatter_boundary_is_predicted(family):
    """Large Kd makes the 1 kHz loop with its delay unstable (the chatter in PyBullet)."""
    m = family_margins(np.array([[3.0, 0.0, 0.3], [3.0, 0.0, 1.5]]), family)
    swing = [i for i, p in enumerate(family.plants) if p.operating_point == "swing"]
    assert m.stable[0, swing].all()
    assert not m.stable[1, swing].any()


def test_mismatched_sample_time_is_rejected(family):
    with pytest.raises(ToolkitInputError, match="mismatched sample times"):
        pid_loops(GAINS, family, PIDConfig(dt=0.002))
    with pytest.raises(ToolkitInputError, match="shape"):
        pid_loops(np.ones((2, 2)), family)
