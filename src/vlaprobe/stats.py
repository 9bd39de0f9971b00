"""Statistics of online success: Wilson intervals, exact McNemar, Fisher exact, paired bootstrap.

Wilson comes from statsmodels, the exact tests from scipy; the paired bootstrap resamples paired units
with a seeded generator. Tests check each against its library reference on random inputs.
"""

from __future__ import annotations

import numpy as np


def wilson_interval(k: int, n: int, alpha: float = 0.05) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion k/n at level 1 - alpha. The interval always contains
    k/n; statsmodels' floating-point bounds can miss it by ~1e-17 (a lower bound above 0 at k = 0), so they
    are clamped to it (plots draw rate - lo and hi - rate as error bars, which must not be negative)."""
    from statsmodels.stats.proportion import proportion_confint

    if n <= 0 or not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n and n > 0, got k={k}, n={n}")
    lo, hi = proportion_confint(int(k), int(n), alpha=alpha, method="wilson")
    rate = k / n
    return min(float(lo), rate), max(float(hi), rate)


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact McNemar p-value from the discordant counts b and c (binomial test, p = 1/2)."""
    from scipy.stats import binomtest

    if b < 0 or c < 0:
        raise ValueError(f"discordant counts must be >= 0, got {b}, {c}")
    if b + c == 0:
        return 1.0
    return float(binomtest(int(b), int(b + c), 0.5, alternative="two-sided").pvalue)


def fisher_exact(k1: int, n1: int, k2: int, n2: int) -> float:
    """Two-sided Fisher exact p-value of successes k1/n1 against k2/n2 (unpaired)."""
    from scipy.stats import fisher_exact as _fisher

    if not (0 <= k1 <= n1 and 0 <= k2 <= n2):
        raise ValueError(f"need 0 <= k <= n, got {k1}/{n1} and {k2}/{n2}")
    return float(_fisher([[k1, n1 - k1], [k2, n2 - k2]], alternative="two-sided").pvalue)


def paired_bootstrap_ci(x, y, n_boot: int = 10000, seed: int = 0, alpha: float = 0.05) -> tuple[float, float]:
    """Percentile bootstrap interval of mean(x - y), resampling paired units with replacement."""
    d = np.asarray(x, np.float64) - np.asarray(y, np.float64)
    if d.ndim != 1 or len(d) == 0:
        raise ValueError("x and y must be equal-length, non-empty 1-d sequences")
    rng = np.random.default_rng(seed)
    means = np.empty(n_boot)
    for lo in range(0, n_boot, 1000):  # bounded memory for many units
        idx = rng.integers(0, len(d), size=(min(1000, n_boot - lo), len(d)))
        means[lo : lo + len(idx)] = d[idx].mean(axis=1)
    return float(np.quantile(means, alpha / 2)), float(np.quantile(means, 1 - alpha / 2))
