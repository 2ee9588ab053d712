"""The PID law: simulation and transfer function agree; bumpless gain change; anti-windup."""

import control
import numpy as np
import pytest
from numpy.testing import assert_allclose

from toolkit.errors import ToolkitInputError
from toolkit.pid import (
    DiscretePID,
    PIDConfig,
    PIDGains,
    pid_frequency_response,
    pid_polynomials,
    pid_transfer_function,
)


@pytest.mark.parametrize("delay", [0, 1, 2])
@pytest.mark.parametrize("cutoff", [None, 150.0])
def test_discrete_pid_matches_its_transfer_function(delay, cutoff):
    cfg = PIDConfig(dt=0.001, derivative_cutoff_hz=cutoff, delay_samples=delay)
    gains = PIDGains(3.0, 20.0, 0.3)
    pid = DiscretePID(gains, n=1, torque_limit=1e9, config=cfg)
    rng = np.random.default_rng(0)
    y = rng.normal(size=400)
    pid.reset(np.zeros(1))
    u = np.array([pid.step(np.zeros(1), y[k : k + 1])[0] for k in range(y.size)])
    # The law sees the error -y: u = C(z) (-y), with y_{-1} = 0 as after reset(0).
    resp = control.forced_response(pid_transfer_function(gains, cfg), U=-y)
    assert_allclose(u, np.squeeze(resp.outputs), atol=1e-9)


def test_frequency_response_matches_polynomials():
    cfg = PIDConfig(dt=0.001)
    gains = np.array([[3.0, 1.0, 0.3], [2.0, 0.0, 0.1]])
    w = np.logspace(-1, np.log10(np.pi / cfg.dt), 50)
    c = pid_frequency_response(gains, w, cfg)
    num, den = pid_polynomials(gains, cfg)
    z = np.exp(1j * w * cfg.dt)
    for i in range(2):
        assert_allclose(c[i], np.polyval(num[i], z) / np.polyval(den[i], z), rtol=1e-10)


def test_integrator_cancelled_when_ki_is_zero():
    _num, den = pid_polynomials(np.array([3.0, 0.0, 0.3]), PIDConfig(dt=0.001))
    assert not np.isclose(np.polyval(den, 1.0), 0.0)
    _num, den = pid_polynomials(np.array([3.0, 1.0, 0.3]), PIDConfig(dt=0.001))
    assert np.isclose(np.polyval(den, 1.0), 0.0)


def test_changing_ki_is_bumpless():
    pid = DiscretePID(
        PIDGains(2.0, 50.0, 0.0),
        n=1,
        torque_limit=100.0,
        config=PIDConfig(dt=0.001, delay_samples=0),
    )
    pid.reset(np.zeros(1))
    for _ in range(100):
        before = pid.step(np.ones(1), np.zeros(1))[0]
    pid.set_gains(PIDGains(2.0, 500.0, 0.0))
    after = pid.step(np.ones(1), np.zeros(1))[0]
    # Only this sample's new increment Ki dt e differs; the accumulated part is unchanged.
    assert after - before == pytest.approx(500.0 * 0.001, rel=1e-9)


def test_anti_windup_and_saturation():
    limit = 2.7
    pid = DiscretePID(
        PIDGains(1.0, 100.0, 0.0),
        n=1,
        torque_limit=limit,
        config=PIDConfig(dt=0.001, delay_samples=0),
    )
    pid.reset(np.zeros(1))
    for _ in range(5000):
        tau = pid.step(np.array([10.0]), np.zeros(1))
        assert abs(tau[0]) <= limit
    assert pid.integral[0] <= limit
    # After the error reverses, the output leaves saturation at once (no wound-up integral).
    tau = pid.step(np.array([-1.0]), np.zeros(1))
    assert tau[0] < limit


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -1.0])
def test_bad_gains_are_rejected(bad):
    with pytest.raises(ToolkitInputError, match="kd"):
        PIDGains(1.0, 0.0, bad)


def test_continuous_derivative_needs_a_filter():
    with pytest.raises(ToolkitInputError, match="filter"):
        pid_polynomials(np.array([1.0, 0.0, 0.5]), PIDConfig(dt=0.0, derivative_cutoff_hz=None))


def test_bad_config():
    with pytest.raises(ToolkitInputError, match="Nyquist"):
        PIDConfig(dt=0.001, derivative_cutoff_hz=600.0)
    with pytest.raises(ToolkitInputError, match="delay_samples"):
        PIDConfig(delay_samples=-1)


def _scalar_law(g, lim, cfg, y0, refs, ys, rates):
    """The module docstring's law for one joint in plain floats, in the same order."""
    kp, ki, kd = g
    a = cfg.filter_pole
    c = (1.0 - a) / cfg.dt
    v, integral, y_prev = 0.0, 0.0, y0
    pending, out = [0.0] * cfg.delay_samples, []
    for r, y, rdot in zip(refs, ys, rates, strict=True):
        e = r - y
        v = a * v + c * (y - y_prev)
        y_prev = y
        u_free = kp * e + kd * (rdot - v)
        candidate = integral + ki * cfg.dt * e
        u = u_free + candidate
        held = integral if (abs(u) > lim and u * e > 0.0) else candidate
        integral = min(max(held, -lim), lim)
        tau = min(max(u_free + integral, -lim), lim)
        pending.append(tau)
        out.append(pending.pop(0))
    return out


def test_discrete_pid_is_the_scalar_law_to_the_bit():
    """Saturated and unsaturated samples alike: the vectorised law is the scalar one."""
    rng = np.random.default_rng(0)
    n, steps, lim = 6, 400, 2.7
    cfg = PIDConfig(dt=0.001, derivative_cutoff_hz=200.0, delay_samples=1)
    gains = np.column_stack([rng.uniform(1, 20, n), rng.uniform(0, 50, n), rng.uniform(0, 1, n)])
    refs = 0.3 * np.sin(np.linspace(0, 20, steps))[:, None] + 0.05 * rng.normal(size=(steps, n))
    ys = np.cumsum(0.002 * rng.normal(size=(steps, n)), axis=0)
    rates = rng.normal(size=(steps, n))
    pid = DiscretePID(PIDGains(*gains.T), n, lim, cfg)
    pid.reset(ys[0])
    taus = np.array([pid.step(refs[k], ys[k], rates[k]) for k in range(steps)])
    saturated = np.abs(taus) == lim
    assert saturated.any() and not saturated.all()
    for j in range(n):
        law = _scalar_law(gains[j], lim, cfg, ys[0, j], refs[:, j], ys[:, j], rates[:, j])
        assert taus[:, j].tolist() == law


def test_step_fast_is_step_to_the_bit():
    """The hot-path kernel against the readable law: saturated samples and gain changes."""
    rng = np.random.default_rng(2)
    n, steps, lim = 12, 300, 2.7
    cfg = PIDConfig(dt=0.001, derivative_cutoff_hz=200.0, delay_samples=1)
    refs = 0.3 * np.sin(np.linspace(0, 20, steps))[:, None] + 0.05 * rng.normal(size=(steps, n))
    ys = np.cumsum(0.002 * rng.normal(size=(steps, n)), axis=0)
    rates, ffs = rng.normal(size=(steps, n)), 0.1 * rng.normal(size=(steps, n))
    law, fast = (DiscretePID(PIDGains(3.0, 1.0, 0.3), n, lim, cfg) for _ in range(2))
    out = {"law": [], "fast": []}
    for k in range(steps):
        if k % 50 == 0:
            g = np.column_stack(
                [rng.uniform(1, 20, n), rng.uniform(0, 50, n), rng.uniform(0, 1, n)]
            )
            g[:, 1] *= k % 100 == 0  # Ki to zero and back
            law.set_gains(PIDGains(*g.T))
            fast.set_gains(PIDGains(*g.T))
        ff = ffs[k] if k % 2 else None
        out["law"].append(law.step(refs[k], ys[k], rates[k], ff))
        out["fast"].append(fast.step_fast(refs[k], ys[k], rates[k], ff))
        assert law.integral.tolist() == fast.integral.tolist()
    taus = np.array(out["law"])
    assert (np.abs(taus) == lim).any() and not (np.abs(taus) == lim).all()
    assert taus.tolist() == np.array(out["fast"]).tolist()
