"""The paper's reward, term by term: known values of every weighted term and of their sum."""

from __future__ import annotations

import math

import pytest
from numpy.testing import assert_allclose

from toolkit.envs.config import EnvConfig
from toolkit.envs.reward import REWARD_TERMS, PaperReward

INPUTS = dict(
    power_w=3.0,
    energy_j=10.0,
    decision_energy_j=0.06,
    stability=0.8,
    d_kp=0.2,
    d_kd=0.1,
    tracking_rad=0.05,
    ended_badly=False,
)
WEIGHTS = dict(
    w_power=0.1,
    w_energy=0.002,
    w_stability=1.5,
    w_delta_kp=0.5,
    w_delta_kd=0.25,
    w_tracking=2.0,
    fall_penalty=7.0,
)


def test_each_term_is_its_weight_times_its_input() -> None:
    reward = PaperReward(EnvConfig(**WEIGHTS))
    r, terms = reward(**INPUTS)
    expected = {
        "power": -0.1 * 3.0,
        "energy": -0.002 * 10.0,  # cumulative energy (the paper's default)
        "stability": 1.5 * 0.8,
        "delta_kp": -0.5 * 0.2,
        "delta_kd": -0.25 * 0.1,
        "tracking": -2.0 * 0.05,
        "fall": 0.0,
    }
    assert tuple(terms) == REWARD_TERMS
    for key, value in expected.items():
        assert_allclose(terms[key], value, rtol=0, atol=1e-15, err_msg=key)
    assert_allclose(r, 0.655, rtol=0, atol=1e-12)
    assert r == sum(terms.values())


def test_increment_energy_term_uses_the_decision_energy() -> None:
    reward = PaperReward(EnvConfig(**WEIGHTS, energy_term="increment"))
    _, terms = reward(**INPUTS)
    assert_allclose(terms["energy"], -0.002 * 0.06, rtol=0, atol=1e-18)


def test_default_weights_give_the_documented_reward() -> None:
    # defaults: w_power 0.1, w_energy 0.001, w_stability 1, w_delta 0.5, w_tracking 0, fall 10
    r, terms = PaperReward(EnvConfig())(**INPUTS)
    assert_allclose(r, -0.3 - 0.01 + 0.8 - 0.1 - 0.05, rtol=0, atol=1e-12)
    assert terms["tracking"] == 0.0


def test_fall_penalty_once_when_the_episode_ends_badly() -> None:
    reward = PaperReward(EnvConfig(**WEIGHTS))
    r_ok, _ = reward(**INPUTS)
    r_bad, terms = reward(**{**INPUTS, "ended_badly": True})
    assert terms["fall"] == -7.0
    assert_allclose(r_bad - r_ok, -7.0, rtol=0, atol=1e-12)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_inputs_count_as_zero(bad: float) -> None:
    reward = PaperReward(EnvConfig(**WEIGHTS))
    r, terms = reward(**{**INPUTS, "power_w": bad, "stability": bad, "tracking_rad": bad})
    assert terms["power"] == 0.0 and terms["stability"] == 0.0 and terms["tracking"] == 0.0
    assert math.isfinite(r)
    assert_allclose(r, -0.02 - 0.1 - 0.025, rtol=0, atol=1e-12)
