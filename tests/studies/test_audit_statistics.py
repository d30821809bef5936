"""The statistics of ``ecpid audit`` on synthetic per-seed values, against scipy and numpy
called directly."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from ecpid.studies.audit import statistics as st
from ecpid.studies.audit.statistics import DIVERGED, FAILED, NEVER, OK

RNG = np.random.default_rng(12)


def test_signed_rank_is_scipys_on_finite_pairs():
    x, y = RNG.normal(1.0, 1.0, 17), RNG.normal(1.4, 1.0, 17)
    d = st.differences(x, np.zeros(17), y, np.zeros(17))
    np.testing.assert_array_equal(d, x - y)
    lower, higher, nonzero = st.signed_rank(d)
    assert nonzero == 17
    assert lower == stats.wilcoxon(x, y, alternative="less").pvalue
    assert higher == stats.wilcoxon(x, y, alternative="greater").pvalue


def test_zero_differences_are_dropped_as_scipys_wilcox_method():
    d = np.array([0.0, 0.0, -0.3, -1.2, 0.5, -2.0, -0.7, 0.0, -0.1])
    lower, higher, nonzero = st.signed_rank(d)
    assert nonzero == 6
    assert lower == stats.wilcoxon(d[d != 0], alternative="less").pvalue
    assert lower == stats.wilcoxon(d, zero_method="wilcox", alternative="less").pvalue


def test_with_n_pairs_the_smallest_one_sided_p_is_two_to_the_minus_n():
    for n in (3, 5, 8):
        lower, higher, _ = st.signed_rank(-np.arange(1.0, n + 1))
        assert lower == pytest.approx(2.0 ** -n) and higher == pytest.approx(1.0)
        # ties among the worst (all differences infinite, the same rank) do not go below it
        lower, _, _ = st.signed_rank(np.full(n, -np.inf))
        assert lower == pytest.approx(2.0 ** -n)


def test_all_tied_pairs_give_no_test():
    values, status = np.array([1.0, 2.0, 3.0]), np.zeros(3)
    d = st.differences(values, status, values, status)
    assert st.signed_rank(d) == (None, None, 0)
    never = np.full(3, NEVER)  # both never settled on every seed: tied
    assert st.signed_rank(st.differences(values, never, values, never)) == (None, None, 0)


def test_worst_values_rank_last_and_diverged_below_never():
    x = np.array([1.0, 2.0, math.nan, math.nan, math.nan, 5.0])
    xs = np.array([OK, OK, NEVER, DIVERGED, DIVERGED, FAILED])
    y = np.array([1.5, 1.0, 3.0, math.nan, math.nan, 1.0])
    ys = np.array([OK, OK, OK, NEVER, DIVERGED, OK])
    d = st.differences(x, xs, y, ys)
    # failed pair left out; never vs a value and diverged vs never: worse by rank; both diverged: tied
    np.testing.assert_array_equal(d, [-0.5, 1.0, np.inf, np.inf, 0.0])
    ranked = st.ranked(d)
    assert ranked[2] == ranked[3] > abs(ranked[:2]).max()
    lower, higher, nonzero = st.signed_rank(d)
    assert nonzero == 4
    # the same as scipy on the ranked differences (the infinite ones tie, last)
    assert higher == stats.wilcoxon([-0.5, 1.0, 3.0, 3.0], alternative="greater").pvalue


def test_summaries_are_numpys_with_the_worst_counted():
    values = np.array([3.0, 1.0, math.nan, 2.0, math.nan, 4.0])
    status = np.array([OK, OK, NEVER, OK, FAILED, OK])
    filled = st.with_worst(values, status, math.inf)
    np.testing.assert_array_equal(filled, [3.0, 1.0, math.inf, 2.0, 4.0])  # failed: left out
    assert st.summary(filled, "median", math.inf) == np.median(filled) == 3.0
    assert st.summary(filled, "mean", math.inf) == math.inf
    assert st.summary(filled, "max", math.inf) == math.inf
    assert st.summary(filled, "every", math.inf) == math.inf
    assert st.summary(filled, "p95", math.inf) == np.quantile(filled, 0.95, method="inverted_cdf")
    finite = np.arange(1.0, 21.0)
    assert st.summary(finite, "p95", math.inf) == 19.0  # 19 of 20 seeds at or below it
    low = st.with_worst(values, status, -math.inf)  # a min bound: the worst is -inf
    assert st.summary(low, "every", -math.inf) == -math.inf
    assert math.isnan(st.summary(np.zeros(0), "median", math.inf))


def test_bootstrap_interval_is_seeded_and_brackets_the_median():
    d = RNG.normal(-0.5, 0.2, 30)
    low, high = st.bootstrap_interval(d)
    assert st.bootstrap_interval(d) == (low, high)  # the same values give the same interval
    assert low < st.median(d) == np.median(d) < high
    # the resampled medians, as numpy computes them
    picks = d[np.random.default_rng(st.BOOTSTRAP_SEED).integers(0, 30, size=(st.BOOTSTRAP_RESAMPLES, 30))]
    medians = np.median(picks, axis=1)
    assert (low, high) == tuple(np.quantile(medians, [0.025, 0.975], method="inverted_cdf"))
    assert st.bootstrap_interval(np.full(5, np.inf)) == (np.inf, np.inf)
    assert st.bootstrap_interval(np.zeros(0)) is None
