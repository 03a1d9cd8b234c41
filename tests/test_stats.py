"""pi2jax.stats: interval coverage on synthetic sessions (fixed seeds), counts, errors."""

import numpy as np
import pytest

from pi2jax import stats

REPS, N = 400, 50


def _coverage(draw, true_mean, interval):
    rng = np.random.default_rng(1)
    hits = 0
    for i in range(REPS):
        lo, hi = interval(draw(rng), i)
        hits += lo <= true_mean <= hi
    return hits / REPS


@pytest.mark.parametrize("level", [0.95, 0.5])
def test_t_interval_coverage_normal(level):
    cov = _coverage(lambda r: r.normal(1.0, 2.0, N), 1.0, lambda x, i: stats.t_interval(x, level))
    assert abs(cov - level) < 0.06, cov  # binomial sd of the coverage at 400 reps <= 0.025


@pytest.mark.parametrize("level", [0.95, 0.5])
def test_bootstrap_coverage_skewed(level):
    # exponential sessions (skewed, like costs): the percentile bootstrap covers close to level
    cov = _coverage(lambda r: r.exponential(0.3, N), 0.3,
                    lambda x, i: stats.bootstrap_interval(x, level, n_boot=2000, seed=i))
    assert abs(cov - level) < 0.06, cov


def test_bootstrap_is_reproducible_and_inside_the_range():
    x = np.random.default_rng(0).normal(size=20)
    a, b = stats.bootstrap_interval(x, seed=3), stats.bootstrap_interval(x, seed=3)
    assert a == b
    assert x.min() <= a[0] < x.mean() < a[1] <= x.max()


def test_summary_and_count():
    s = stats.summary([1.0, 2.0, 3.0, 4.0], method="t")
    assert s["n"] == 4 and s["mean"] == 2.5 and np.isclose(s["std"], np.std([1, 2, 3, 4], ddof=1))
    assert s["low"] < 2.5 < s["high"]
    c = stats.count([True, True, False, True])
    assert (c["k"], c["n"]) == (3, 4) and c["low"] < 0.75 < c["high"]
    assert stats.count([True] * 50)["high"] == 1.0 and stats.count([True] * 50)["low"] > 0.9
    assert stats.fmt(s).startswith("2.500 ± 1.291 [")
    assert stats.fmt_count(c).startswith("3 / 4 [")


def test_wilson_coverage():
    rng = np.random.default_rng(2)
    p, hits = 0.8, 0
    for _ in range(REPS):
        k = int(rng.binomial(N, p))
        lo, hi = stats.wilson_interval(k, N)
        hits += lo <= p <= hi
    assert abs(hits / REPS - 0.95) < 0.04, hits / REPS


def test_errors_name_the_problem():
    with pytest.raises(ValueError, match="level"):
        stats.t_interval([1.0, 2.0], level=1.5)
    with pytest.raises(ValueError, match="finite"):
        stats.summary([1.0, np.nan])
    with pytest.raises(ValueError, match="no values"):
        stats.summary([])
    with pytest.raises(ValueError, match="method"):
        stats.summary([1.0, 2.0], method="z")
    with pytest.raises(ValueError, match="k <= n"):
        stats.wilson_interval(5, 3)


def test_sample_std_is_the_one_sigma_everywhere():
    rng = np.random.default_rng()
    x = rng.normal(size=(7, 5))
    np.testing.assert_allclose(stats.sample_std(x, axis=1), np.std(x, axis=1, ddof=1))
    np.testing.assert_allclose(stats.sample_std(x[0]), np.std(x[0], ddof=1))
    assert stats.sample_std([3.0]) == 0.0  # one session: no spread, not NaN
    x[0, 1] = np.nan  # a missing value is left out
    np.testing.assert_allclose(stats.sample_std(x, axis=1)[0], np.std(np.delete(x[0], 1), ddof=1))
