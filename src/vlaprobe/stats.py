"""Statistics of online success and of the probe's ranking: Wilson intervals, exact McNemar and its power,
Fisher exact, Holm, the (cluster) bootstrap and the within-replan permutation test of an AUC.

Wilson comes from statsmodels, the exact tests from scipy; the bootstraps and the permutation test resample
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
    return cluster_bootstrap_ci(d, None, n_boot, seed, alpha)


def cluster_bootstrap_ci(
    values, clusters=None, n_boot: int = 10000, seed: int = 0, alpha: float = 0.05
) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``values``, resampling whole clusters (``clusters``: a
    label per value, e.g. the episode a replan belongs to) with replacement, so that values that share a
    cluster move together; each unit its own cluster where ``clusters`` is None (the ordinary bootstrap)."""
    v = np.asarray(values, np.float64)
    if v.ndim != 1 or len(v) == 0:
        raise ValueError("values must be a non-empty 1-d sequence")
    if clusters is None:
        sums, counts = v, None
    else:
        labels = np.asarray(clusters)
        if labels.shape != v.shape:
            raise ValueError(f"{len(labels)} cluster labels for {len(v)} values")
        _, inverse = np.unique(labels, return_inverse=True)
        sums, counts = np.bincount(inverse, v), np.bincount(inverse).astype(np.float64)
    rng = np.random.default_rng(seed)
    means = np.empty(n_boot)
    for lo in range(0, n_boot, 1000):  # bounded memory for many units
        idx = rng.integers(0, len(sums), size=(min(1000, n_boot - lo), len(sums)))
        means[lo : lo + len(idx)] = (
            sums[idx].mean(axis=1) if counts is None else sums[idx].sum(axis=1) / counts[idx].sum(axis=1)
        )
    return float(np.quantile(means, alpha / 2)), float(np.quantile(means, 1 - alpha / 2))


def _midranks(s: np.ndarray) -> np.ndarray:
    """Ranks 1..n of ``s``, ties sharing their mean rank (as Mann-Whitney's U counts a tie half)."""
    from scipy.stats import rankdata

    return rankdata(s)


def auc(outcomes, scores) -> float:
    """The AUC of ``scores`` against boolean ``outcomes``: the share of (success, failure) pairs the score
    orders right, ties counting half (Mann-Whitney U / n1 n0); needs both outcomes present."""
    y, s = np.asarray(outcomes, bool), np.asarray(scores, np.float64)
    n1, n0 = int(y.sum()), int((~y).sum())
    if y.shape != s.shape or not (n1 and n0):
        raise ValueError("auc needs equal-length outcomes and scores with both outcomes present")
    return float((_midranks(s)[y].sum() - n1 * (n1 + 1) / 2) / (n1 * n0))


def auc_permutation_test(groups, n_perm: int = 10000, seed: int = 0) -> float:
    """Two-sided p-value that the mean AUC over ``groups`` (pairs of outcomes and scores, e.g. one per
    replan, each with both outcomes present) differs from 0.5, by permuting the scores within each group:
    the null that the score carries nothing about which of a group's candidates succeed. Monte Carlo with
    ``n_perm`` permutations, counting the observed one ((1 + hits) / (1 + n_perm))."""
    groups = [(np.asarray(y, bool), np.asarray(s, np.float64)) for y, s in groups]
    if not groups:
        raise ValueError("auc_permutation_test needs at least one group")
    rng = np.random.default_rng(seed)
    observed = np.mean([auc(y, s) for y, s in groups])
    null = np.zeros(n_perm)
    for y, s in groups:
        ranks, n1, n0 = _midranks(s), int(y.sum()), int((~y).sum())
        # a random n1-subset of the ranks as the successes, n_perm times: the permuted U of this group
        picks = rng.permuted(np.tile(ranks, (n_perm, 1)), axis=1)[:, :n1].sum(axis=1)
        null += (picks - n1 * (n1 + 1) / 2) / (n1 * n0)
    null /= len(groups)
    hits = int(np.sum(np.abs(null - 0.5) >= abs(observed - 0.5) - 1e-12))
    return (1 + hits) / (1 + n_perm)


def _mcnemar_regions(n: int, alpha: float) -> np.ndarray:
    """For every number of discordant units d = 0..n, the largest smaller count b with the exact two-sided
    McNemar test of (b, d - b) significant at ``alpha`` (-1 where none is): the test rejects exactly where
    min(b, d - b) <= it (binomial test at p = 1/2, whose two-sided p of the smaller count is 2 cdf)."""
    from scipy.stats import binom

    d = np.arange(n + 1)
    k = binom.ppf(alpha / 2, d, 0.5)  # the smallest b with cdf(b) >= alpha / 2
    k = np.where(np.nan_to_num(k, nan=0.0) < 0, 0, np.nan_to_num(k, nan=0.0))
    ok = 2 * binom.cdf(k, d, 0.5) <= alpha * (1 + 1e-12)
    k = np.where(ok, k, k - 1)
    k[0] = -1
    return np.minimum(k, d // 2).astype(np.int64)


def mcnemar_power(n: int, p10: float, p01: float, alpha: float = 0.05) -> float:
    """The exact power of the two-sided exact McNemar test at ``alpha`` on ``n`` paired units where a unit is
    discordant one way with probability ``p10`` and the other way ``p01``: the binomial mixture over the number
    of discordant units D ~ Bin(n, p10 + p01), each split b ~ Bin(D, p10 / (p10 + p01)); no normal
    approximation."""
    from scipy.stats import binom

    q = p10 + p01
    if n < 1 or p10 < 0 or p01 < 0 or q > 1 + 1e-12:
        raise ValueError(f"need n >= 1 and p10, p01 >= 0 with p10 + p01 <= 1; got {n}, {p10}, {p01}")
    if q <= 0:
        return 0.0
    d = np.arange(n + 1)
    k = _mcnemar_regions(n, alpha)
    share = p10 / q
    # b <= k (the p01 side wins) or b >= d - k (the p10 side wins); disjoint since k < d / 2 where k >= 0
    reject = np.where(k >= 0, binom.cdf(k, d, share) + binom.sf(d - k - 1, d, share), 0.0)
    return float(np.sum(binom.pmf(d, n, min(q, 1.0)) * np.minimum(reject, 1.0)))


def mcnemar_mde(n: int, discordance: float, power: float = 0.8, alpha: float = 0.05) -> float | None:
    """The minimal detectable effect of a paired design: the smallest difference d of success rates (a
    proportion) that the exact McNemar test detects with ``power`` on ``n`` units whose total discordance
    (the share of units where the two arms differ) is ``discordance`` = q, the effect splitting it as
    p10 = (q + d) / 2, p01 = (q - d) / 2. None where even d = q (every discordant unit one way) falls short."""
    q = float(discordance)
    if not 0 <= q <= 1:
        raise ValueError(f"discordance must be in [0, 1], got {discordance}")
    if q == 0 or mcnemar_power(n, q, 0.0, alpha) < power:
        return None
    lo, hi = 0.0, q
    for _ in range(40):  # power rises with d: bisection to well below a point
        mid = (lo + hi) / 2
        if mcnemar_power(n, (q + mid) / 2, (q - mid) / 2, alpha) >= power:
            hi = mid
        else:
            lo = mid
    return hi


def binomial_mde(n: int, p0: float = 0.5, power: float = 0.8, alpha: float = 0.05) -> float | None:
    """The smallest success rate above ``p0`` that the exact two-sided binomial test of ``n`` independent
    trials against ``p0`` detects with ``power`` (a pair accuracy against chance, say); None where even a rate
    of 1 falls short. Exact: the test's rejection region at ``alpha``, summed under the alternative."""
    from scipy.stats import binom, binomtest

    if n < 1 or not 0 < p0 < 1:
        raise ValueError(f"need n >= 1 and 0 < p0 < 1, got {n}, {p0}")
    ks = np.arange(n + 1)
    reject = np.array([binomtest(int(k), n, p0).pvalue <= alpha * (1 + 1e-12) for k in ks])
    upper = ks[(ks > n * p0) & reject]
    if not len(upper):
        return None

    def hit(p: float) -> float:
        return float(binom.pmf(upper, n, p).sum())

    if hit(1.0) < power:
        return None
    lo, hi = p0, 1.0
    for _ in range(40):
        mid = (lo + hi) / 2
        lo, hi = (lo, mid) if hit(mid) >= power else (mid, hi)
    return hi


def holm(pvalues) -> np.ndarray:
    """Holm's step-down adjusted p-values of a family of tests (the same as statsmodels'
    ``multipletests(method="holm")``): the i-th smallest times (m - i), made monotone, capped at 1."""
    p = np.asarray(pvalues, np.float64)
    if p.ndim != 1:
        raise ValueError("holm takes a 1-d sequence of p-values")
    m = len(p)
    order = np.argsort(p, kind="stable")
    stepped = np.maximum.accumulate((m - np.arange(m)) * p[order])
    out = np.empty(m)
    out[order] = np.minimum(stepped, 1.0)
    return out


def mcnemar_exact_greater(b: int, c: int) -> float:
    """One-sided exact McNemar p-value that the first arm is better: b (its discordant wins) against c."""
    from scipy.stats import binomtest

    if b < 0 or c < 0:
        raise ValueError(f"discordant counts must be >= 0, got {b}, {c}")
    if b + c == 0:
        return 1.0
    return float(binomtest(int(b), int(b + c), 0.5, alternative="greater").pvalue)
