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


def _random_gains(rng, n):
    return np.column_stack([rng.uniform(1, 10, n), rng.uniform(0, 20, n), rng.uniform(0, 0.5, n)])


class _Unfactored:
    """The same loops without ``frequency_response_factors``: the generic grid pass."""

    def __init__(self, loops):
        self.loops, self.shape = loops, loops.shape

    def frequency_response(self, omega):
        return self.loops.frequency_response(omega)


@pytest.mark.parametrize("dt", [0.0, 0.001])
def test_factored_grid_pass_equals_generic_pass(family, dt):
    """scan_factored (per-factor tables) brackets and peaks exactly what scan does on C*P."""
    from toolkit.margins.grid import scan

    loops = pid_loops(_random_gains(np.random.default_rng(2), 60), family, PIDConfig(dt=dt))
    top = np.pi / dt if dt else 1e5
    w = np.exp(np.linspace(np.log(1e-3), np.log(top), 300))
    fast, generic = scan(loops, w, bool(dt)), scan(_Unfactored(loops), w, bool(dt))
    for key in ("gain_brackets", "phase_brackets", "extrema"):
        a, b = getattr(fast, key), getattr(generic, key)
        assert set(zip(*a, strict=True)) == set(zip(*b, strict=True))
        assert a[0].size > 0
    assert np.array_equal(fast.s_peak_index, generic.s_peak_index)
    assert np.array_equal(fast.t_peak_index, generic.t_peak_index)
    # |1 + L|^2 = 1 + 2 Re L + |L|^2 against (1 + Re L)^2 + (Im L)^2: rounding only
    assert_allclose(fast.s_peak_sq, generic.s_peak_sq, rtol=1e-9)
    assert_allclose(fast.t_peak_sq, generic.t_peak_sq, rtol=1e-9)
    assert set(fast.edge_log_mag) == set(generic.edge_log_mag) == {0, 1, w.size - 2, w.size - 1}
    for e in fast.edge_log_mag:
        assert_allclose(fast.edge_log_mag[e], generic.edge_log_mag[e], rtol=1e-12, atol=1e-12)
    assert_allclose(fast.l0, generic.l0, rtol=1e-12)
    assert (fast.l_nyquist is None) == (generic.l_nyquist is None) == (not dt)


def test_continuous_refinement_polynomials_match_factored_response(family):
    loops = pid_loops(_random_gains(np.random.default_rng(3), 20), family, PIDConfig(dt=0.0))
    rng = np.random.default_rng(4)
    idx = rng.integers(0, 20 * len(family), 500)
    w = np.exp(rng.uniform(np.log(1e-3), np.log(1e5), 500))
    direct = loops.frequency_response(w)[idx, np.arange(500)]
    assert_allclose(loops.frequency_response_at(idx, w), direct, rtol=1e-12)
    rows = np.arange(0, 500, 3)
    assert_allclose(loops.rows_response(idx)(rows, w[rows]), direct[rows], rtol=1e-12)
    s2, t2 = loops.rows_peak_objectives(idx)
    assert_allclose(s2(rows, w[rows]), 1 / np.abs(1 + direct[rows]) ** 2, rtol=1e-10)
    t_ref = np.abs(direct[rows] / (1 + direct[rows])) ** 2
    assert_allclose(t2(np.arange(500), w), np.abs(direct / (1 + direct)) ** 2, rtol=1e-10)
    assert_allclose(t2(rows, w[rows]), t_ref, rtol=1e-10)


def test_results_follow_the_callers_order(family):
    """Chunks are formed from candidates sorted by ki/kp; results come back in input order."""
    gains = _random_gains(np.random.default_rng(5), 30)
    perm = np.random.default_rng(6).permutation(30)
    a = family_margins(gains, family, PIDConfig(dt=0.0), chunk=len(family) * 4)
    b = family_margins(gains[perm], family, PIDConfig(dt=0.0), chunk=len(family) * 4)
    assert_allclose(b.gain_margin_db, a.gain_margin_db[perm], rtol=1e-9)
    assert_allclose(b.phase_margin_deg, a.phase_margin_deg[perm], rtol=1e-9)
    assert np.array_equal(b.stable, a.stable[perm])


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
