"""vlaprobe.stats against statsmodels and scipy on randomized inputs."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import binomtest
from scipy.stats import fisher_exact as scipy_fisher
from statsmodels.stats.contingency_tables import mcnemar as sm_mcnemar
from statsmodels.stats.proportion import proportion_confint

from vlaprobe.stats import fisher_exact, mcnemar_exact, paired_bootstrap_ci, wilson_interval

pytestmark = pytest.mark.unit  # the module's tier: no simulator, no Snakemake run

RNG = np.random.default_rng(0)


@pytest.mark.parametrize(
    "k,n",
    [(int(k), int(n)) for n in RNG.integers(1, 400, 8) for k in [0, RNG.integers(0, n + 1), n]] + [(0, 18)],
)
def test_wilson_matches_statsmodels(k, n):
    assert np.allclose(wilson_interval(k, n), proportion_confint(k, n, method="wilson"))
    lo, hi = wilson_interval(k, n)
    assert lo <= k / n <= hi  # exactly, although statsmodels puts 0/18's lower bound at 1.4e-17
    from scipy.stats import norm

    for alpha in (0.01, 0.1, 0.32):  # Wilson's closed form: centre (k + z^2/2)/(n + z^2), half-width below
        z, p = norm.ppf(1 - alpha / 2), k / n
        centre = (k + z * z / 2) / (n + z * z)
        half = z / (n + z * z) * np.sqrt(n * p * (1 - p) + z * z / 4)
        assert np.allclose(wilson_interval(k, n, alpha=alpha), (min(centre - half, p), max(centre + half, p)))


@pytest.mark.parametrize(
    "b,c", [(int(b), int(c)) for b, c in RNG.integers(0, 60, (10, 2))] + [(0, 0), (0, 7)]
)
def test_mcnemar_is_the_exact_binomial_test_on_discordant_pairs(b, c):
    want = 1.0 if b + c == 0 else binomtest(b, b + c, 0.5).pvalue
    assert np.isclose(mcnemar_exact(b, c), want)
    table = [[5, b], [c, 9]]
    assert np.isclose(mcnemar_exact(b, c), sm_mcnemar(table, exact=True).pvalue)


@pytest.mark.parametrize("seed", range(8))
def test_fisher_matches_scipy(seed):
    rng = np.random.default_rng(seed)
    n1, n2 = rng.integers(1, 300, 2)
    k1, k2 = rng.integers(0, n1 + 1), rng.integers(0, n2 + 1)
    assert np.isclose(fisher_exact(k1, n1, k2, n2), scipy_fisher([[k1, n1 - k1], [k2, n2 - k2]]).pvalue)


def test_paired_bootstrap_is_seeded_and_covers_the_mean_difference():
    rng = np.random.default_rng(3)
    x, y = rng.random(300) < 0.45, rng.random(300) < 0.33
    lo, hi = paired_bootstrap_ci(x, y, n_boot=4000, seed=1)
    assert lo < x.mean() - y.mean() < hi
    assert (lo, hi) == paired_bootstrap_ci(x, y, n_boot=4000, seed=1)
    # the percentile interval of resampled means, computed the direct way
    d = x.astype(float) - y.astype(float)
    idx = np.random.default_rng(1).integers(0, 300, size=(1000, 300))
    direct = d[idx].mean(1)
    lo2, hi2 = paired_bootstrap_ci(x, y, n_boot=1000, seed=1)
    assert np.isclose(lo2, np.quantile(direct, 0.025)) and np.isclose(hi2, np.quantile(direct, 0.975))
    with pytest.raises(ValueError):
        wilson_interval(5, 3)


@pytest.mark.parametrize("seed", range(3))
def test_paired_bootstrap_matches_scipy_within_monte_carlo_error(seed):
    """The percentile interval of mean(x - y) over resampled paired units, against scipy.stats.bootstrap
    (paired, percentile) with its own resampling: endpoints agree within 1 point at 20,000 resamples."""
    from scipy.stats import bootstrap

    rng = np.random.default_rng(seed)
    n = int(rng.integers(40, 200))
    x, y = rng.random(n) < 0.45, rng.random(n) < 0.35
    for alpha in (0.05, 0.1):
        lo, hi = paired_bootstrap_ci(x, y, n_boot=20000, seed=seed, alpha=alpha)
        ref = bootstrap(
            (x.astype(float), y.astype(float)),
            lambda a, b: np.mean(a - b),
            paired=True,
            vectorized=False,
            n_resamples=20000,
            method="percentile",
            confidence_level=1 - alpha,
            random_state=seed + 100,
        ).confidence_interval
        assert abs(lo - ref.low) < 0.01 and abs(hi - ref.high) < 0.01


def test_mcnemar_power_by_hand_and_against_a_simulation():
    """n = 3 units by hand: the exact test at alpha = 0.25 is significant only when all 3 units are
    discordant one way (p = 2 * 0.5**3 = 0.25); power = P(b = 3) + P(c = 3) = p10**3 + p01**3."""
    from vlaprobe.stats import mcnemar_power

    assert mcnemar_power(3, 0.5, 0.2, alpha=0.25) == pytest.approx(0.5**3 + 0.2**3, abs=1e-12)
    assert mcnemar_power(3, 0.5, 0.2, alpha=0.05) == 0.0  # no split of 3 reaches p <= 0.05
    rng = np.random.default_rng(0)
    n, p10, p01, sims = 40, 0.25, 0.05, 20000
    draws = rng.multinomial(n, [p10, p01, 1 - p10 - p01], size=sims)
    pvalues = {}
    hits = 0
    for b, c, _ in draws:
        key = (int(b), int(c))
        if key not in pvalues:
            pvalues[key] = mcnemar_exact(*key)
        hits += pvalues[key] <= 0.05
    assert mcnemar_power(n, p10, p01) == pytest.approx(hits / sims, abs=0.015)


def test_minimal_detectable_effects_are_where_the_power_crosses():
    from vlaprobe.stats import binomial_mde, mcnemar_mde, mcnemar_power

    mde = mcnemar_mde(60, 0.4)
    assert 0 < mde < 0.4
    assert mcnemar_power(60, (0.4 + mde) / 2, (0.4 - mde) / 2) >= 0.8
    below = mde - 0.01
    assert mcnemar_power(60, (0.4 + below) / 2, (0.4 - below) / 2) < 0.8
    assert mcnemar_mde(6, 0.4) is None  # 6 paired units: no effect within the discordance reaches 80%
    acc = binomial_mde(100)
    from scipy.stats import binom, binomtest

    upper = [k for k in range(101) if k > 50 and binomtest(k, 100, 0.5).pvalue <= 0.05]
    assert binom.pmf(upper, 100, acc).sum() >= 0.8 > binom.pmf(upper, 100, acc - 0.005).sum()


def test_holm_equals_statsmodels_multipletests():
    from statsmodels.stats.multitest import multipletests

    from vlaprobe.stats import holm

    rng = np.random.default_rng(3)
    for m in (1, 2, 5, 12):
        p = rng.uniform(0, 0.2, m) ** 2
        p[0] = p[-1] if m > 1 else p[0]  # a tie
        assert np.allclose(holm(p), multipletests(p, method="holm")[1], rtol=0, atol=1e-15)


def test_one_sided_mcnemar_is_the_one_sided_binomial_test():
    from scipy.stats import binomtest

    from vlaprobe.stats import mcnemar_exact_greater

    assert mcnemar_exact_greater(7, 2) == pytest.approx(binomtest(7, 9, 0.5, alternative="greater").pvalue)
    assert mcnemar_exact_greater(0, 0) == 1.0 and mcnemar_exact_greater(2, 7) > 0.9


def test_cluster_bootstrap_moves_a_clusters_values_together():
    """Clusters of m copies of one value resample exactly as the ordinary bootstrap of the cluster values
    (same seed, same draws, to rounding); a cluster label per unit is the ordinary bootstrap itself; the interval over
    correlated units is wider than the one that treats them as independent."""
    from vlaprobe.stats import cluster_bootstrap_ci

    rng = np.random.default_rng(5)
    v = rng.random(40)
    copies = np.repeat(v, 3)
    assert cluster_bootstrap_ci(copies, np.repeat(np.arange(40), 3), 3000, seed=2) == pytest.approx(
        cluster_bootstrap_ci(v, None, 3000, seed=2), rel=1e-12
    )
    assert cluster_bootstrap_ci(v, [f"u{i:02d}" for i in range(40)], 3000, 2) == cluster_bootstrap_ci(
        v, None, 3000, 2
    )
    lo_c, hi_c = cluster_bootstrap_ci(copies, np.repeat(np.arange(40), 3), 3000, seed=2)
    lo_u, hi_u = cluster_bootstrap_ci(copies, None, 3000, seed=2)
    assert hi_c - lo_c > 1.4 * (hi_u - lo_u)  # sqrt(3) wider in expectation
    with pytest.raises(ValueError, match="3 cluster labels for 4 values"):
        cluster_bootstrap_ci([1.0, 2, 3, 4], [0, 0, 1])


@pytest.mark.parametrize("seed", range(3))
def test_auc_permutation_test_is_mann_whitneys_exact_test_on_one_replan(seed):
    """On one replan without ties, permuting scores is the Mann-Whitney null: the Monte Carlo p-value equals
    scipy's exact two-sided p within its error at 20,000 permutations; the AUC is scikit-learn's."""
    from scipy.stats import mannwhitneyu
    from sklearn.metrics import roc_auc_score

    from vlaprobe.stats import auc, auc_permutation_test

    rng = np.random.default_rng(seed)
    y = np.zeros(9, bool)
    y[: rng.integers(2, 7)] = True
    rng.shuffle(y)
    s = rng.normal(size=9) + 1.2 * y
    assert auc(y, s) == pytest.approx(roc_auc_score(y, s))
    exact = mannwhitneyu(s[y], s[~y], method="exact").pvalue
    assert abs(auc_permutation_test([(y, s)], 20000, seed) - exact) < 0.015


def test_auc_permutation_test_holds_its_level_and_finds_a_real_ranking():
    """Pooled over replans of mixed outcomes: uninformative scores (ties included) reject at 5% about 5% of
    the time; scores that lean towards the successes are found."""
    from vlaprobe.stats import auc_permutation_test

    rng = np.random.default_rng(11)

    def replans(lean: float, n: int = 12):
        out = []
        for _ in range(n):
            y = np.zeros(8, bool)
            y[: rng.integers(1, 8)] = True
            out.append((y, np.round(rng.normal(size=8) + lean * y, 1)))
        return out

    rejections = [auc_permutation_test(replans(0.0), 499, seed=i) <= 0.05 for i in range(400)]
    assert 0.02 <= np.mean(rejections) <= 0.09
    assert auc_permutation_test(replans(1.0, 30), 2000, seed=0) < 0.01
    with pytest.raises(ValueError, match="both outcomes"):
        auc_permutation_test([(np.ones(4, bool), np.arange(4.0))])
