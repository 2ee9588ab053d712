"""Tests of toolkit.sim.energy against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from toolkit.sim import EnergyMeter, cost_of_transport


def test_energy_meter_known_values(solo12) -> None:
    meter = EnergyMeter(solo12)
    tau = np.zeros(12)
    qdot = np.zeros(12)
    tau[:3] = [1.0, -2.0, 0.5]
    qdot[:3] = [2.0, 1.0, -4.0]
    # tau*qdot = [2, -2, -2]: |.| sum 6, positive part 2.
    # Joule: R/(N kt)^2 = 0.3/0.225^2 per N m^2, sum tau^2 = 5.25.
    joule = 0.3 / 0.225**2 * 5.25
    s1 = meter.update(tau, qdot, dt=0.01, base_x=1.0)
    assert_allclose(
        [s1.mech_power, s1.pos_mech_power, s1.joule_power, s1.elec_power],
        [6.0, 2.0, joule, 2.0 + joule],
    )
    assert s1.distance == 0.0 and math.isinf(s1.cot)
    s2 = meter.update(tau, qdot, dt=0.01, base_x=1.5)
    assert_allclose([s2.mech_energy, s2.elec_energy], [0.12, 0.02 * (2.0 + joule)])
    summary = meter.summary()
    assert_allclose(summary.duration, 0.02)
    assert_allclose(summary.avg_mech_power, 6.0)
    assert_allclose(summary.avg_elec_power, 2.0 + joule)
    assert_allclose(summary.distance, 0.5)
    m = solo12.total_mass
    assert_allclose(summary.cot, 0.02 * (2.0 + joule) / (m * 9.81 * 0.5))
    assert_allclose(summary.cot_mech, 0.12 / (m * 9.81 * 0.5))
    meter.reset()
    assert math.isnan(meter.summary().avg_mech_power)


def test_cost_of_transport_edge_cases() -> None:
    assert cost_of_transport(9.81, 2.0, -1.0) == pytest.approx(0.5)
    assert math.isinf(cost_of_transport(1.0, 2.0, 0.0))
    assert math.isnan(cost_of_transport(0.0, 2.0, 0.0))
    assert math.isnan(cost_of_transport(math.nan, 2.0, 1.0))
