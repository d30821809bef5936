"""The statistics of a verdict, as pure functions of per-seed values (numpy, scipy).

A seed's result has a status (:data:`OK` with a value; :data:`NEVER`: the metric has no
value, the response never rose or settled; :data:`DIVERGED`; :data:`FAILED`: the run
raised, so it is no evidence and is left out). Lower is better for every metric, and
the worst results rank last: any value < never < diverged.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats as _stats

OK, NEVER, DIVERGED, FAILED = 0, 1, 2, 3
#: Resamples of the bootstrap interval of the median paired difference, and its seed
#: (fixed: the same values give the same interval).
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 0
#: The empirical quantile rule of ``p95`` and of the bootstrap interval (an order
#: statistic, so it is defined with infinite worst values too): ``numpy.quantile``'s
#: ``inverted_cdf``, the smallest value at or below which the fraction lies.
QUANTILE_METHOD = "inverted_cdf"


def with_worst(values: np.ndarray, status: np.ndarray, worst: float) -> np.ndarray:
    """The judged seeds' values (FAILED left out), ``worst`` (+inf or -inf) standing for
    never and diverged."""
    values, status = np.asarray(values, float), np.asarray(status)
    keep = status != FAILED
    return np.where(status[keep] == OK, values[keep], worst)


def summary(values: np.ndarray, statistic: str, worst: float) -> float:
    """``median``, ``mean``, ``p95`` (the 95 % quantile, :data:`QUANTILE_METHOD`),
    ``max`` or ``every`` (the worst value: the largest for ``worst = +inf``, else the
    smallest) of ``values``; NaN for no values."""
    values = np.asarray(values, float)
    if not values.size:
        return math.nan
    if statistic == "median":
        return float(np.median(values))
    if statistic == "mean":
        return float(np.mean(values))
    if statistic == "p95":
        return float(np.quantile(values, 0.95, method=QUANTILE_METHOD))
    if statistic == "max":
        return float(np.max(values))
    if statistic == "every":
        return float(np.max(values) if worst > 0 else np.min(values))
    raise ValueError(f"unknown statistic {statistic!r}")


def differences(x: np.ndarray, x_status: np.ndarray, y: np.ndarray, y_status: np.ndarray) -> np.ndarray:
    """Paired differences ``x - y`` over the pairs where neither run failed: the values'
    difference where both have one; 0 where both are equally bad (both never, or both
    diverged); +inf where ``x`` is worse by rank (never or diverged against a value, or
    diverged against never), -inf where ``y`` is."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    xs, ys = np.asarray(x_status), np.asarray(y_status)
    keep = (xs != FAILED) & (ys != FAILED)
    x, y, xs, ys = x[keep], y[keep], xs[keep], ys[keep]
    both = (xs == OK) & (ys == OK)
    by_rank = np.where(xs > ys, np.inf, -np.inf)
    out = np.where(both, np.where(both, x, 0.0) - np.where(both, y, 0.0), by_rank)
    return np.where(~both & (xs == ys), 0.0, out)


def ranked(d: np.ndarray) -> np.ndarray:
    """``d`` with each infinite difference replaced by a finite one of the same sign
    larger than every finite one (all the same size, so they tie among themselves and
    rank last), what the signed-rank test can take."""
    d = np.asarray(d, float)
    finite = np.abs(d[np.isfinite(d)])
    big = 1.0 + 2.0 * (float(finite.max()) if finite.size else 0.0)
    return np.where(np.isfinite(d), d, np.sign(d) * big)


def signed_rank(d: np.ndarray) -> tuple[float | None, float | None, int]:
    """One-sided Wilcoxon signed-rank p-values that the paired differences ``d`` lie
    below zero and above zero (``scipy.stats.wilcoxon``, zero differences dropped,
    ``method="auto"``: exact for n <= 50 without ties, exhaustive permutations for
    n <= 13 with ties, else the normal approximation), and the number of nonzero
    differences. With none, there is no test: ``(None, None, 0)``."""
    d = ranked(d)
    nonzero = int(np.count_nonzero(d))
    if not nonzero:
        return None, None, 0
    lower = _stats.wilcoxon(d, zero_method="wilcox", alternative="less").pvalue
    higher = _stats.wilcoxon(d, zero_method="wilcox", alternative="greater").pvalue
    return float(lower), float(higher), nonzero


def median(d: np.ndarray) -> float:
    """The median of ``d`` (infinite values allowed; NaN when undefined: none, or the two
    middle values are opposite infinities)."""
    d = np.asarray(d, float)
    if not d.size:
        return math.nan
    with np.errstate(invalid="ignore"):
        return float(np.median(d))


def bootstrap_interval(d: np.ndarray, *, level: float = 0.95, resamples: int = BOOTSTRAP_RESAMPLES,
                       seed: int = BOOTSTRAP_SEED) -> tuple[float, float] | None:
    """Percentile bootstrap interval of the median of ``d`` (pairs resampled with
    replacement, ``numpy.random.default_rng(seed)``); None without values."""
    d = np.asarray(d, float)
    if not d.size:
        return None
    rng = np.random.default_rng(seed)
    picks = d[rng.integers(0, d.size, size=(resamples, d.size))]
    with np.errstate(invalid="ignore"):
        medians = np.median(picks, axis=1)
    medians = medians[~np.isnan(medians)]
    if not medians.size:
        return None
    tail = (1.0 - level) / 2.0
    low, high = np.quantile(medians, [tail, 1.0 - tail], method=QUANTILE_METHOD)
    return float(low), float(high)
