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


# ---------------------------------------------------------------------------- tests of claims, against loops and scipy


def _loop_means(x, n_boot, seed):
    """The bootstrap means of x, resample by resample in a Python loop (the same draws)."""
    idx = np.random.default_rng(seed).integers(0, len(x), size=(n_boot, len(x)))
    return [sum(x[j] for j in row) / len(row) for row in idx]


@pytest.mark.parametrize("alternative, threshold", [("greater", 0.1), ("less", 0.4), ("greater", 0.5)])
def test_bootstrap_test_is_the_share_of_resampled_means_on_the_null_side(alternative, threshold):
    x = np.random.default_rng(4).exponential(0.3, 12)
    t = stats.bootstrap_test(x, threshold, alternative, n_boot=500, seed=7)
    means = _loop_means(x, 500, 7)
    null = sum((m <= threshold) if alternative == "greater" else (m >= threshold) for m in means)
    assert t["p"] == pytest.approx((1 + null) / 501)
    assert t["estimate"] == pytest.approx(np.mean(x))
    assert (t["low"], t["high"]) == pytest.approx(tuple(np.quantile(means, [0.025, 0.975])))


def test_bootstrap_test_rejects_at_the_rate_it_claims():
    """Under the null (true mean exactly at the threshold) p <= 0.05 about 5 % of the time."""
    rng = np.random.default_rng(5)
    rejections = sum(stats.bootstrap_test(rng.normal(0.0, 1.0, 40), 0.0, n_boot=1000, seed=i)["p"] <= 0.05
                     for i in range(300))
    assert 0.02 <= rejections / 300 <= 0.10, rejections


def test_paired_bootstrap_keeps_the_pairs_and_matches_scipy():
    from scipy import stats as sps

    rng = np.random.default_rng(6)
    base = rng.normal(1.0, 1.0, 30)
    a, b = base + 0.2 + 0.05 * rng.standard_normal(30), base  # a difference hidden by the spread of base
    t = stats.paired_bootstrap([a, b], lambda u, v: (u - v).mean(axis=1), 0.1, n_boot=4000, seed=1)
    assert t["p"] < 0.01 and t["estimate"] == pytest.approx(np.mean(a - b))
    unpaired = stats.bootstrap_test(a, np.mean(b) + 0.1, n_boot=4000, seed=1)
    assert unpaired["p"] > 0.2  # the same difference without the pairing is not significant
    ref = sps.bootstrap((a, b), lambda u, v, axis=-1: np.mean(u - v, axis=axis), paired=True, vectorized=True,
                        method="percentile", n_resamples=4000, random_state=np.random.default_rng(2))
    ci = ref.confidence_interval
    assert t["low"] == pytest.approx(ci.low, abs=0.01) and t["high"] == pytest.approx(ci.high, abs=0.01)
    # the same draws in a loop
    idx = np.random.default_rng(1).integers(0, 30, size=(4000, 30))
    diffs = np.array([np.mean([a[j] - b[j] for j in row]) for row in idx])
    assert t["p"] == pytest.approx((1 + np.sum(diffs <= 0.1)) / 4001)
    with pytest.raises(ValueError, match="same sessions"):
        stats.paired_bootstrap([a, b[:5]], lambda u, v: u.mean(1), 0.0)


def test_binomial_test_is_the_upper_tail_of_the_binomial():
    import math

    for k, n, p0 in ((45, 50, 0.8), (3, 3, 0.5), (0, 10, 0.5), (26, 50, 0.5)):
        loop = sum(math.comb(n, j) * p0**j * (1 - p0) ** (n - j) for j in range(k, n + 1))
        t = stats.binomial_test(k, n, p0)
        assert t["p"] == pytest.approx(min(1.0, loop), rel=1e-9, abs=1e-15)
        assert t["estimate"] == k / n and t["low"] <= k / n <= t["high"]


def _holm_loop(p):
    """Holm's procedure as its definition reads: step down through the sorted p-values."""
    m = len(p)
    order = sorted(range(m), key=lambda i: p[i])
    adj, running = [0.0] * m, 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[i]))
        adj[i] = running
    return adj


def test_holm_matches_its_definition():
    rng = np.random.default_rng(8)
    for _ in range(50):
        p = rng.uniform(0, 0.2, size=int(rng.integers(1, 12))).tolist()
        assert stats.holm(p) == pytest.approx(_holm_loop(p))
    assert stats.holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert stats.holm([]) == []
    with pytest.raises(ValueError, match="p-values"):
        stats.holm([0.5, 1.5])


def test_median_summary():
    x = np.array([0.1, 0.2, 0.3, 10.0, 0.25, 0.2, 0.3, 0.25, 0.15])  # one session blown up: the median stays
    m = stats.median_summary(x)
    assert m["median"] == 0.25 and m["q25"] == pytest.approx(np.quantile(x, 0.25))
    assert m["q75"] == pytest.approx(np.quantile(x, 0.75))
    assert m["low"] <= m["median"] <= m["high"] < 10.0
