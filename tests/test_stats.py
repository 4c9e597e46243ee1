"""cnaplib.stats: IQM, bootstrap intervals and probability of improvement against hand-computed answers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats as scipy_stats

from cnaplib import stats


def test_iqm_of_five_values_is_the_mean_of_the_middle_three():
    # scipy's trim_mean(x, 0.25) cuts int(0.25 * 5) = 1 value at each end
    assert stats.iqm([1.0, 2.0, 3.0, 4.0, 100.0]) == pytest.approx(3.0)
    assert stats.iqm([5.0, -1.0, 2.0, 9.0, 3.0]) == pytest.approx((2.0 + 3.0 + 5.0) / 3)
    # 8 values: 2 cut at each end
    assert stats.iqm([8, 1, 7, 2, 6, 3, 5, 4]) == pytest.approx((3 + 4 + 5 + 6) / 4)


def test_the_fast_iqm_and_poi_inside_the_bootstrap_equal_rliables():
    rng = np.random.default_rng(3)
    for n in (2, 5, 7, 40):
        x = rng.normal(size=n).round(1)  # rounded: ties as well
        y = rng.normal(size=n + 1).round(1)
        assert stats._iqm_sorted(x) == pytest.approx(scipy_stats.trim_mean(x, 0.25))
        assert stats._iqm_sorted(x) == pytest.approx(stats.iqm(x))
        assert stats._poi_counts(x, y) == pytest.approx(stats.probability_of_improvement(x, y))


def test_probability_of_improvement_hand_cases():
    assert stats.probability_of_improvement([1, 2, 3], [1, 2, 3]) == 0.5
    assert stats.probability_of_improvement([10, 11, 12], [1, 2, 3]) == 1.0
    assert stats.probability_of_improvement([1, 2, 3], [10, 11, 12]) == 0.0
    # pairs (x, y): 2>1, 2=2 (half), 2<3; 4 beats all three: (1 + 0.5 + 0 + 3) / 6
    assert stats.probability_of_improvement([2, 4], [1, 2, 3]) == pytest.approx(4.5 / 6)


def test_intervals_contain_their_estimate_and_are_deterministic():
    rng = np.random.default_rng(0)
    x, y = rng.normal(1.0, 1.0, size=10), rng.normal(0.0, 1.0, size=10)
    state = np.random.get_state()[1].copy()
    low, high = stats.bootstrap_ci(x, "iqm")
    assert low <= stats.iqm(x) <= high
    low, high = stats.bootstrap_ci(x, "mean")
    assert low <= x.mean() <= high
    low, high = stats.mean_difference_ci(x, y)
    assert low <= x.mean() - y.mean() <= high
    low, high = stats.poi_ci(x, y)
    assert low <= stats.probability_of_improvement(x, y) <= high
    assert stats.bootstrap_ci(x) == stats.bootstrap_ci(x)  # same seed, same interval
    assert stats.bootstrap_ci(x, seed=1) != stats.bootstrap_ci(x, seed=2)
    assert (np.random.get_state()[1] == state).all()  # the caller's global RNG is left alone


def test_mean_interval_is_close_to_the_normal_interval_and_shrinks_with_more_seeds():
    rng = np.random.default_rng(1)
    big = rng.normal(0.0, 1.0, size=400)
    low, high = stats.bootstrap_ci(big, "mean")
    half = 1.96 * big.std() / math.sqrt(len(big))  # independent answer: the normal approximation
    assert (high - low) / 2 == pytest.approx(half, rel=0.15)
    widths = [high - low for low, high in (stats.bootstrap_ci(big[:n], "iqm") for n in (5, 40, 400))]
    assert widths[0] > widths[1] > widths[2] > 0


def test_identical_arms_give_poi_one_half_and_a_difference_interval_around_zero():
    x = np.array([1.0, 3.0, 2.0, 5.0, 4.0])
    assert stats.probability_of_improvement(x, x) == 0.5
    low, high = stats.mean_difference_ci(x, x)
    assert low < 0 < high
    low, high = stats.poi_ci(np.arange(10.0) + 100, np.arange(10.0))
    assert low == high == 1.0  # every resample of a dominating arm dominates


def test_one_value_has_no_interval():
    assert all(math.isnan(v) for v in stats.bootstrap_ci([3.0]))
    assert all(math.isnan(v) for v in stats.mean_difference_ci([3.0], [1.0, 2.0]))
    assert stats.iqm([3.0]) == 3.0


@pytest.mark.parametrize("bad, words", [([], "at least one"), ([1.0, float("nan")], "finite"), ([[1.0, 2.0]], "1-D")])
def test_bad_values_raise_naming_the_problem(bad, words):
    with pytest.raises(ValueError, match=words):
        stats.iqm(bad)
    with pytest.raises(ValueError, match="baseline"):
        stats.mean_difference_ci([1.0, 2.0], bad)


def test_bad_options_raise():
    with pytest.raises(ValueError, match="statistic must be one of"):
        stats.bootstrap_ci([1.0, 2.0], "median")
    with pytest.raises(ValueError, match="reps must be"):
        stats.bootstrap_ci([1.0, 2.0], reps=5)
    with pytest.raises(ValueError, match="confidence must"):
        stats.poi_ci([1.0, 2.0], [1.0, 2.0], confidence=95)
