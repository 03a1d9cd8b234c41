"""Statistics over learning sessions for results tables: mean, spread, 95 % intervals, counts.

Pure NumPy on host values (a finished run's per-session numbers), no JAX. Sessions are
independent draws, so intervals are over the session axis ``S``:

* :func:`bootstrap_interval`: percentile bootstrap of the mean (resampling sessions with
  replacement, a fixed seed, so a table is reproducible);
* :func:`t_interval`: Student t interval of the mean (exact for normal data);
* :func:`wilson_interval`: interval of a proportion, for counts such as "sessions that
  lift the bottle at all five positions".
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

__all__ = ["sample_std", "bootstrap_interval", "t_interval", "wilson_interval", "summary", "count", "fmt",
           "fmt_count"]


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
