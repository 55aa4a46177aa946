"""Small statistics for the experiment tables (pure: no I/O).

Times to a completeness level are *censored*: a run that never reaches the level within
its budget only says "more than the budget". :func:`censored_mean` counts such a run at
its budget and says so, so a ratio built from it is a bound, not a value.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["censored_values", "censored_mean", "bootstrap_ratio", "bootstrap_mean", "ratio_text"]


def censored_values(times, budgets) -> tuple[np.ndarray, bool]:
    """(``times`` with each missing time (None / NaN) replaced by its budget, whether any was).

    >>> censored_values([100.0, None], [600.0, 600.0])
    (array([100., 600.]), True)
    """
    t = np.array([math.nan if v is None else float(v) for v in times], float)
    cens = np.isnan(t)
    return np.where(cens, np.asarray(budgets, float), t), bool(cens.any())


def censored_mean(times, budgets) -> tuple[float, bool]:
    """(mean of ``times`` with each missing time (None / NaN) counted at its budget,
    whether any was censored)."""
    v, cens = censored_values(times, budgets)
    return float(np.mean(v)) if len(v) else math.nan, cens


def bootstrap_ratio(num, den, n_boot: int = 4000, seed: int = 0, level: float = 0.95):
    """Ratio ``mean(num) / mean(den)`` and its percentile bootstrap interval at ``level``,
    resampling the seeds of each group independently (the groups are separate flights).
    ``num`` and ``den`` hold finite values (censored runs already at their budget).

    >>> r, lo, hi = bootstrap_ratio([300.0, 300.0], [100.0, 100.0])
    >>> (r, lo, hi)
    (3.0, 3.0, 3.0)
    """
    a, b = np.asarray(num, float), np.asarray(den, float)
    if len(a) == 0 or len(b) == 0 or not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        return math.nan, math.nan, math.nan
    r = float(a.mean() / b.mean())
    rng = np.random.default_rng(seed)
    ra = a[rng.integers(0, len(a), (n_boot, len(a)))].mean(axis=1)
    rb = b[rng.integers(0, len(b), (n_boot, len(b)))].mean(axis=1)
    q = np.quantile(ra / rb, [(1 - level) / 2, (1 + level) / 2])
    return r, float(q[0]), float(q[1])


def ratio_text(r: float, lo: float, hi: float, num_censored: bool, den_censored: bool) -> str:
    """``2.1x [1.6, 2.9]``; ``≥`` when the numerator had runs that never reached the level
    (counted at the budget, so the true ratio is larger), ``≤`` for the denominator,
    ``?`` when both did."""
    if math.isnan(r):
        return "-"
    mark = "?" if num_censored and den_censored else "≥" if num_censored else "≤" if den_censored else ""
    return f"{mark}{r:.2f}x [{lo:.2f}, {hi:.2f}]"


def bootstrap_mean(values, n_boot: int = 4000, seed: int = 0, level: float = 0.95):
    """Mean of ``values`` and its percentile bootstrap interval at ``level`` (for paired
    differences: one value per seed, both methods on the same candidates).

    >>> bootstrap_mean([0.25, 0.25])
    (0.25, 0.25, 0.25)
    """
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return math.nan, math.nan, math.nan
    rng = np.random.default_rng(seed)
    q = np.quantile(v[rng.integers(0, len(v), (n_boot, len(v)))].mean(axis=1), [(1 - level) / 2, (1 + level) / 2])
    return float(v.mean()), float(q[0]), float(q[1])
