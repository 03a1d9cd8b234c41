"""Statistics over learning sessions for results tables: mean, spread, 95 % intervals, counts.

Pure NumPy on host values (a finished run's per-session numbers), no JAX. Sessions are
independent draws, so intervals are over the session axis ``S``:

* :func:`bootstrap_interval`: percentile bootstrap of the mean (resampling sessions with
  replacement, a fixed seed, so a table is reproducible);
* :func:`t_interval`: Student t interval of the mean (exact for normal data);
* :func:`wilson_interval`: interval of a proportion, for counts such as "sessions that
  lift the bottle at all five positions".

Tests of a claim against a minimum effect, one-sided, with p-values that
:func:`holm` corrects across a family of claims:

* :func:`bootstrap_test`: a statistic of one sample (mean, median, σ / μ) beyond a
  threshold, p from the bootstrap distribution (the inverted percentile interval);
* :func:`paired_bootstrap`: the same for a statistic of several samples of the same
  sessions, resampled together (session i of each sample stays with session i);
* :func:`binomial_test`: a fraction of sessions above a proportion (exact, one-sided);
* :func:`holm`: Holm's step-down adjustment of p-values (family-wise error rate).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

__all__ = ["sample_std", "bootstrap_interval", "t_interval", "wilson_interval", "summary", "count", "fmt",
           "fmt_count", "bootstrap_test", "paired_bootstrap", "binomial_test", "holm", "median_summary"]


def sample_std(x, axis=None) -> np.ndarray:
    """The sample standard deviation over sessions (ddof = 1), 0 where there is one value;
    NaNs are left out. The one sigma of every table and log line (the plots' bands are quantiles, pi2jax.plots.band).

    Args:
        x: values, e.g. [S] or [U, S]; axis: the session axis (None: all values).
    """
    a = np.asarray(x, dtype=float)
    n = np.sum(~np.isnan(a), axis=axis)
    centred = a - np.nanmean(a, axis=axis, keepdims=axis is not None)
    ss = np.nansum(centred**2, axis=axis)
    return np.sqrt(np.where(n > 1, ss / np.maximum(n - 1, 1), 0.0))


def _values(x) -> np.ndarray:
    a = np.asarray(x, dtype=float).ravel()
    if a.size == 0:
        raise ValueError("no values (an empty session axis)")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"values must be finite, got {a[~np.isfinite(a)][:3].tolist()} among {a.size}")
    return a


def _check_level(level: float) -> None:
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level!r}")


def bootstrap_interval(x, level: float = 0.95, n_boot: int = 10000, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean over sessions.

    Args:
        x: [S] one value per session.
        level: coverage, e.g. 0.95.
        n_boot: bootstrap resamples.
        seed: seed of the resampling (fixed: the same values give the same interval).

    Returns:
        (low, high); (x, x) for a single session.
    """
    a = _values(x)
    _check_level(level)
    if a.size == 1:
        return float(a[0]), float(a[0])
    rng = np.random.default_rng(seed)
    means = a[rng.integers(0, a.size, size=(n_boot, a.size))].mean(axis=1)  # [n_boot]
    lo, hi = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def t_interval(x, level: float = 0.95) -> tuple[float, float]:
    """Student t interval of the mean over sessions, ``mean ± t_{S-1} std / sqrt(S)``.

    Args:
        x: [S] one value per session (S >= 2 for a finite interval).

    Returns:
        (low, high); (-inf, inf) for a single session.
    """
    from scipy import stats as sps

    a = _values(x)
    _check_level(level)
    if a.size == 1:
        return -math.inf, math.inf
    half = sps.t.ppf((1 + level) / 2, a.size - 1) * a.std(ddof=1) / math.sqrt(a.size)
    return float(a.mean() - half), float(a.mean() + half)


def wilson_interval(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a proportion ``k / n`` (e.g. successful sessions).

    Returns:
        (low, high) as proportions in [0, 1].
    """
    from scipy import stats as sps

    if not (isinstance(n, (int, np.integer)) and n >= 1 and 0 <= k <= n):
        raise ValueError(f"need 0 <= k <= n and n >= 1, got k={k!r}, n={n!r}")
    _check_level(level)
    z = sps.norm.ppf((1 + level) / 2)
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def summary(x, level: float = 0.95, method: str = "bootstrap", n_boot: int = 10000, seed: int = 0) -> dict:
    """Mean, sample standard deviation (ddof = 1; 0 for one session) and an interval.

    Args:
        x: [S] one value per session.
        method: ``bootstrap`` (percentile, :func:`bootstrap_interval`) or ``t``.

    Returns:
        dict with ``n``, ``mean``, ``std``, ``low``, ``high``, ``level``, ``method``, ``values``.
    """
    a = _values(x)
    if method == "bootstrap":
        lo, hi = bootstrap_interval(a, level, n_boot, seed)
    elif method == "t":
        lo, hi = t_interval(a, level)
    else:
        raise ValueError(f"method must be 'bootstrap' or 't', got {method!r}")
    return dict(n=int(a.size), mean=float(a.mean()), std=float(a.std(ddof=1)) if a.size > 1 else 0.0,
                low=lo, high=hi, level=level, method=method, values=a.tolist())


def count(mask: Sequence[bool] | np.ndarray, level: float = 0.95) -> dict:
    """How many sessions satisfy a condition, with a Wilson interval of the proportion.

    Args:
        mask: [S] bool, one per session.

    Returns:
        dict with ``k``, ``n``, ``low``, ``high`` (proportions), ``level``.
    """
    m = np.asarray(mask, dtype=bool).ravel()
    k, n = int(m.sum()), int(m.size)
    lo, hi = wilson_interval(k, n, level)
    return dict(k=k, n=n, low=lo, high=hi, level=level)


def fmt(s: dict | None, digits: int = 3, signed: bool = False) -> str:
    """``mean ± std [low, high]`` of a :func:`summary`, or ``-``."""
    if s is None:
        return "-"
    f = f"{{:+.{digits}f}}" if signed else f"{{:.{digits}f}}"
    g = f"{{:.{digits}f}}"
    return f"{f.format(s['mean'])} ± {g.format(s['std'])} [{f.format(s['low'])}, {f.format(s['high'])}]"


def fmt_count(c: dict | None) -> str:
    """``k / n [low %, high %]`` of a :func:`count`, or ``-``."""
    if c is None:
        return "-"
    return f"{c['k']} / {c['n']} [{100 * c['low']:.0f}–{100 * c['high']:.0f} %]"


# ---------------------------------------------------------------------------- tests of claims


def _p_beyond(stat: np.ndarray, threshold: float, alternative: str) -> float:
    """One-sided bootstrap p of ``statistic > threshold`` (``greater``) or ``< threshold``
    (``less``): the share of resampled statistics on the null side, ``(1 + #) / (B + 1)``
    (the level at which the percentile interval's one-sided bound reaches the threshold)."""
    if alternative not in ("greater", "less"):
        raise ValueError(f"alternative must be 'greater' or 'less', got {alternative!r}")
    null = stat <= threshold if alternative == "greater" else stat >= threshold
    return float((1 + np.count_nonzero(null)) / (stat.size + 1))


def _resample_index(n: int, n_boot: int, seed: int) -> np.ndarray:
    """[n_boot, n] session indices drawn with replacement (the one draw every test uses)."""
    return np.random.default_rng(seed).integers(0, n, size=(n_boot, n))


def bootstrap_test(x, threshold: float, alternative: str = "greater", statistic=None, level: float = 0.95,
                   n_boot: int = 10000, seed: int = 0) -> dict:
    """Is a statistic of the sessions beyond ``threshold``? One-sided percentile bootstrap.

    Args:
        x: [S] one value per session.
        threshold: the minimum effect the claim needs (e.g. -0.005 m for "decreases by at least 5 mm").
        alternative: ``greater`` (the claim: statistic > threshold) or ``less``.
        statistic: ``f(samples [B, S]) -> [B]`` (default: the mean over axis 1).
        level: of the two-sided percentile interval reported.

    Returns:
        dict with ``estimate`` (the statistic of ``x``), ``low``, ``high`` (interval),
        ``p`` (one-sided), ``threshold``, ``alternative``, ``n``.
    """
    a = _values(x)
    _check_level(level)
    f = statistic or (lambda v: v.mean(axis=1))
    est = float(f(a[None])[0])
    if a.size == 1:
        return dict(estimate=est, low=est, high=est, p=1.0, threshold=threshold, alternative=alternative, n=1)
    stat = f(a[_resample_index(a.size, n_boot, seed)])
    lo, hi = np.quantile(stat, [(1 - level) / 2, (1 + level) / 2])
    return dict(estimate=est, low=float(lo), high=float(hi), p=_p_beyond(stat, threshold, alternative),
                threshold=threshold, alternative=alternative, n=int(a.size))


def paired_bootstrap(samples: Sequence, statistic, threshold: float, alternative: str = "greater",
                     level: float = 0.95, n_boot: int = 10000, seed: int = 0) -> dict:
    """A statistic of several samples of the same sessions (``samples[j][i]``: session i
    under condition j, e.g. an ablation and the full policy), beyond ``threshold``: the
    sessions are resampled together, so what pairs them is kept.

    Args:
        samples: J arrays [S] (equal S).
        statistic: ``f(*resampled [B, S] each) -> [B]``, e.g. ``lambda a, b: (a - b).mean(1)``.

    Returns:
        as :func:`bootstrap_test`.

    Raises:
        ValueError: samples of different sizes, naming them.
    """
    arrays = [_values(s) for s in samples]
    sizes = {a.size for a in arrays}
    if len(sizes) != 1:
        raise ValueError(f"paired samples must have the same sessions, got sizes {[a.size for a in arrays]}")
    _check_level(level)
    n = sizes.pop()
    est = float(statistic(*(a[None] for a in arrays))[0])
    if n == 1:
        return dict(estimate=est, low=est, high=est, p=1.0, threshold=threshold, alternative=alternative, n=1)
    idx = _resample_index(n, n_boot, seed)
    stat = np.asarray(statistic(*(a[idx] for a in arrays)), float)
    lo, hi = np.nanquantile(stat, [(1 - level) / 2, (1 + level) / 2])
    return dict(estimate=est, low=float(lo), high=float(hi),
                p=_p_beyond(np.nan_to_num(stat, nan=threshold), threshold, alternative),
                threshold=threshold, alternative=alternative, n=int(n))


def binomial_test(k: int, n: int, p0: float, level: float = 0.95) -> dict:
    """Is the fraction of sessions ``k / n`` above ``p0``? Exact one-sided binomial test,
    ``P(X >= k)`` for ``X ~ Binomial(n, p0)``, with the Wilson interval of ``k / n``.

    Returns:
        dict with ``estimate`` (k / n), ``low``, ``high``, ``p``, ``threshold`` (p0), ``k``, ``n``.
    """
    from scipy import stats as sps

    if not 0 <= p0 < 1:
        raise ValueError(f"p0 must be in [0, 1), got {p0!r}")
    lo, hi = wilson_interval(k, n, level)
    p = float(sps.binom.sf(k - 1, n, p0))
    return dict(estimate=k / n, low=lo, high=hi, p=min(1.0, p), threshold=p0, alternative="greater", k=int(k),
                n=int(n))


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values (controls the family-wise error rate): sorted
    ascending, the i-th (from 0) becomes ``max_{j <= i} min(1, (m - j) p_(j))``; returned in
    the order given. A claim holds at level α when its adjusted p is at most α."""
    p = np.asarray(pvalues, float)
    if p.size == 0:
        return []
    if np.any((p < 0) | (p > 1) | ~np.isfinite(p)):
        raise ValueError(f"p-values must lie in [0, 1], got {p[(p < 0) | (p > 1) | ~np.isfinite(p)][:3].tolist()}")
    order = np.argsort(p, kind="stable")
    m = p.size
    adj = np.minimum(1.0, np.maximum.accumulate((m - np.arange(m)) * p[order]))
    out = np.empty(m)
    out[order] = adj
    return out.tolist()


def median_summary(x, level: float = 0.95, n_boot: int = 10000, seed: int = 0) -> dict:
    """Median over sessions with a percentile-bootstrap interval, and the quartiles.

    Returns:
        dict with ``n``, ``median``, ``q25``, ``q75``, ``low``, ``high``, ``level``.
    """
    a = _values(x)
    _check_level(level)
    t = bootstrap_test(a, 0.0, statistic=lambda v: np.median(v, axis=1), level=level, n_boot=n_boot, seed=seed)
    q25, q75 = np.quantile(a, [0.25, 0.75])
    return dict(n=int(a.size), median=float(np.median(a)), q25=float(q25), q75=float(q75), low=t["low"],
                high=t["high"], level=level)
