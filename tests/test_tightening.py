"""Chance back-offs: closed form, limits, monotonicity and empirical violation rate."""

import numpy as np
import pytest
from scipy.stats import norm

import superr
from superr.tightening import back_off, chance_factor


def test_back_off_zero_at_half_and_monotone():
    assert chance_factor(0.5) == 0.0
    ds = np.linspace(0.001, 0.5, 60)
    f = [chance_factor(d) for d in ds]
    assert np.all(np.diff(f) < 0)
    a, S = np.array([0.0, 1.0]), np.diag([1e-3, 4e-3])
    assert back_off(a, S, 0.5)[0] == 0.0
    assert back_off(a, S, 0.01)[0] > back_off(a, S, 0.1)[0] > 0


def test_back_off_is_erfinv_formula_and_normal_quantile():
    a, S = np.array([0.3, -0.4]), np.array([[2e-3, 5e-4], [5e-4, 1e-3]])
    from scipy.special import erfinv

    for d in (0.01, 0.048, 0.1, 0.3):
        expect = erfinv(1 - 2 * d) * np.sqrt(2 * a @ S @ a)  # eq. 25
        assert back_off(a, S, d)[0] == pytest.approx(expect, rel=1e-12)
        assert back_off(a, S, d)[0] == pytest.approx(norm.ppf(1 - d) * np.sqrt(a @ S @ a))


def test_tightened_constraint_violated_with_probability_delta(rng):
    a, b, S = np.array([1.0, 2.0]), 1.0, np.array([[0.04, 0.01], [0.01, 0.02]])
    for d in (0.02, 0.1, 0.3):
        beta = back_off(a, S, d)[0]
        xbar = np.array([b - beta, 0.0])  # the tightened constraint is active at the mean
        x = rng.multivariate_normal(xbar, S, size=200000)
        rate = np.mean(x @ a > b)
        assert rate == pytest.approx(d, abs=4 * np.sqrt(d * (1 - d) / 200000))


@pytest.mark.parametrize("bad", [0.0, -0.1, 0.5000001, 1.0, float("nan"), "x"])
def test_delta_outside_range_is_rejected(bad):
    with pytest.raises(superr.InputError, match="delta"):
        chance_factor(bad)
