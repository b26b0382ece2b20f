import numpy as np
import pytest
import scipy.stats  # installed with jax, which requires it

from jaxrl_cc.common import stats


def test_mean_ci_covers_mean_and_shrinks_with_n():
    rng = np.random.default_rng(0)
    small = rng.normal(5.0, 1.0, 5)
    large = rng.normal(5.0, 1.0, 200)
    m, lo, hi = stats.mean_ci(small)
    assert lo < m < hi and m == pytest.approx(small.mean())
    _, lo2, hi2 = stats.mean_ci(large)
    assert (hi2 - lo2) < (hi - lo)
    assert lo2 < 5.0 < hi2
    assert np.isnan(stats.mean_ci([1.0])[1])


def test_iqm_ignores_outliers():
    assert stats.iqm([1, 2, 3, 4, 1000, -1000, 2.5, 3.5]) == pytest.approx(np.mean([2, 2.5, 3, 3.5]))
    assert stats.iqm([7.0]) == 7.0 and stats.iqm([1.0, 5.0, 2.0, 100.0]) == 3.5  # n=4: sorted entries 1..2 (floor(1), ceil(3) - 1)
    assert np.isnan(stats.iqm([]))


def test_iqm_rows_is_iqm_of_each_row():
    x = np.random.default_rng(1).normal(size=(6, 7))
    np.testing.assert_array_equal(stats.iqm_rows(x), [stats.iqm(row) for row in x])
    for n in range(1, 10):  # an independent reference: scipy's mean with floor(n/4) cut from each end
        r = np.random.default_rng(n).normal(size=(3, n))
        np.testing.assert_allclose(stats.iqm_rows(r), scipy.stats.trim_mean(r, 0.25, axis=1), rtol=1e-12)
    assert np.isnan(stats.iqm_rows(np.zeros((2, 0)))).all()
    with pytest.raises(ValueError, match=r"x must have shape \[k, n\], got shape \(3,\)"):
        stats.iqm_rows(np.zeros(3))


def test_difference_ci_resamples_each_group_and_brackets_the_difference():
    d, lo, hi = stats.difference_ci([1.0, 3.0], [0.0, 0.0])
    assert d == 2.0 and 1.0 <= lo <= 2.0 <= hi <= 3.0  # resampled means of x lie in [1, 3], y's are 0
    d, lo, hi = stats.difference_ci([5.0, 5.0, 5.0], [1.0, 2.0, 3.0])
    assert d == 3.0 and 2.0 <= lo < 3.0 < hi <= 4.0
    assert np.isnan(stats.difference_ci([1.0], [0.0, 1.0])[1])
    with pytest.raises(ValueError, match="confidence"):
        stats.difference_ci([1.0, 2.0], [1.0, 2.0], confidence=1.0)


def test_probability_of_improvement_by_hand():
    assert stats.probability_of_improvement([1, 2], [0, 2]) == 0.625  # (1 + 0 + 1 + 0.5) / 4
    p, lo, hi = stats.probability_of_improvement_ci([3.0, 4.0], [1.0, 2.0])
    assert p == 1.0 and lo == hi == 1.0  # every resample keeps x above y


def test_probability_of_improvement_ci_narrows_with_a_lower_confidence():
    x, y = [1.0, 3.0, 5.0, 2.0, 4.0], [2.0, 1.0, 3.0, 0.0, 2.5]
    p, lo95, hi95 = stats.probability_of_improvement_ci(x, y)
    _, lo50, hi50 = stats.probability_of_improvement_ci(x, y, confidence=0.5)
    assert p == stats.probability_of_improvement(x, y)
    assert lo95 <= lo50 <= p <= hi50 <= hi95 and lo95 < lo50 and hi50 < hi95
    with pytest.raises(ValueError, match="confidence"):
        stats.probability_of_improvement_ci(x, y, confidence=0.0)


def test_bootstrap_ci_drops_non_finite_values_and_is_mean_ci_for_the_mean():
    assert stats.bootstrap_ci([1.0, np.nan, 2.0, np.inf, 4.0]) == stats.mean_ci([1.0, 2.0, 4.0])
    assert all(np.isnan(stats.bootstrap_ci([np.nan, np.nan])))  # nothing left: every value nan
    v, lo, hi = stats.bootstrap_ci([3.0, np.nan], stats.iqm)  # one value: no interval
    assert v == 3.0 and np.isnan(lo) and np.isnan(hi)
    m, lo, hi = stats.bootstrap_ci([1.0, 5.0, 2.0, 8.0], np.median, num_boot=500)
    assert m == 3.5 and lo <= m <= hi
