"""wmr_jax.simulation.summary's intervals against closed forms: Student's t with 1 and 2 degrees of
freedom (a Cauchy quantile and a square root), exact binomial order statistics (counted
by hand from (1/2)^n and 0.95^n) and Wilson's score interval written out."""

import math

import numpy as np
import pytest

from wmr_jax.simulation import summary as S
from wmr_jax.simulation.status import NONFINITE, OK


def test_mean_interval_at_n2_is_the_cauchy_quantile():
    # t with 1 dof is Cauchy: t_{0.975} = tan(pi (0.975 - 1/2)) = 12.706...
    t1 = math.tan(math.pi * 0.475)
    lo, hi = S.mean_ci([1.0, 3.0])  # mean 2, sd sqrt(2), se = 1
    assert (lo, hi) == pytest.approx((2.0 - t1, 2.0 + t1), rel=1e-12)
    assert hi - 2.0 == pytest.approx(12.7062047, rel=1e-8)
    # 6.48x the normal interval the summary used to give (+-1.96 se)
    assert (hi - 2.0) / S.Z95 == pytest.approx(6.4829, rel=1e-4)


def test_mean_interval_at_n3_is_the_two_dof_closed_form():
    p = 0.975  # t with 2 dof: t_p = (2p - 1) sqrt(2 / (4 p (1 - p)))
    t2 = (2 * p - 1) * math.sqrt(2.0 / (4 * p * (1 - p)))
    lo, hi = S.mean_ci([0.0, 1.0, 2.0])  # mean 1, sd 1, se 1/sqrt(3)
    assert (lo, hi) == pytest.approx((1 - t2 / math.sqrt(3), 1 + t2 / math.sqrt(3)), rel=1e-12)
    assert S.mean_ci([5.0]) is None and S.mean_ci([]) is None


def test_median_interval_n10_is_x2_x9():
    # B ~ Bin(10, 1/2): P(B <= 1) = 11/1024 <= 2.5 % < P(B <= 2) = 56/1024, so l = 2, and
    # by symmetry u = 9: the textbook [x_(2), x_(9)] with coverage 1 - 22/1024
    v = np.arange(1.0, 11.0)
    assert S.quantile_ci(v, 0.5) == (2.0, 9.0)


def test_p95_upper_end_is_unbounded_below_n72():
    # P(all n samples below the 95th percentile) = 0.95^n: 0.02487 at n = 72 (<= 2.5 %, the
    # maximum bounds it), 0.02618 at n = 71 (nothing does)
    assert 0.95**72 <= 0.025 < 0.95**71
    v72, v71 = np.arange(72.0), np.arange(71.0)
    assert S.quantile_ci(v72, 0.95)[1] == 71.0
    assert S.quantile_ci(v71, 0.95)[1] == math.inf
    lo32, hi32 = S.quantile_ci(np.arange(32.0), 0.95)
    assert hi32 == math.inf and math.isfinite(lo32)
    # the lower end: largest l with P(B <= l - 1) <= 2.5 %, B ~ Bin(72, 0.95), by summation
    cdf = np.cumsum([math.comb(72, j) * 0.95**j * 0.05 ** (72 - j) for j in range(73)])
    assert S.quantile_ci(v72, 0.95)[0] == float(np.nonzero(cdf[:72] <= 0.025)[0][-1])
    # a small-q quantile at small n: its lower end is unbounded instead
    assert S.quantile_ci(np.arange(10.0), 0.05)[0] == -math.inf
    assert S.quantile_ci(np.zeros(0), 0.95) is None


def test_wilson_against_the_formula():
    z = 1.959963984540054
    assert S.wilson(0, 10) == pytest.approx((0.0, z * z / (10 + z * z)), abs=1e-12)
    k, n = 3, 20
    p = k / n
    mid = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    assert S.wilson(k, n) == pytest.approx((mid - half, mid + half), rel=1e-12)
    assert S.wilson(0, 0) is None


def test_summarize_reports_the_library_intervals_and_unbounded_ends():
    status = np.full(32, OK)
    status[0] = NONFINITE  # one scenario that did not finish
    v = np.linspace(1.0, 4.0, 32)
    s = S.summarize({"avg_path_err_mm": v}, status, ("avg_path_err_mm",))
    a = s["avg_path_err_mm"]
    assert a["mean_ci95"] == pytest.approx(S.mean_ci(v[1:]))
    assert a["p95_ci95"][1] == math.inf  # 31 finished scenarios cannot bound the p95
    assert s["divergence_rate_ci95"] == pytest.approx(S.wilson(1, 32))
    from wmr_jax import io

    assert io.jsonable(a)["p95_ci95"][1] == "inf"  # what summary.json holds


def test_ratio_interval_covers_the_true_ratio():
    """The paired bootstrap interval of mean(before) / mean(after) (the tune report's and
    montecarlo --baseline's): on 30 paired scenarios whose difficulty is common to both
    sets of gains (lognormal) and a true ratio of 3, it covers 3 in 90 % of 200 seeded
    studies (measured; nominal 95 %: the bootstrap undercovers at small n, documented in
    ``ratio_ci``), and is much narrower than for unpaired scenarios of the same spread
    (the common difficulty cancels)."""
    rng = np.random.default_rng(7)
    hits, widths = 0, []
    for _ in range(200):
        hard = rng.lognormal(0.0, 0.5, 30)  # the scenario's difficulty, shared
        after = hard * rng.lognormal(0.0, 0.3, 30)
        before = 3.0 * hard * rng.lognormal(0.0, 0.3, 30)
        lo, hi = S.ratio_ci(before, after)
        hits += lo <= 3.0 <= hi
        widths.append(hi - lo)
    assert 0.85 <= hits / 200 <= 0.99
    wide = []
    for _ in range(20):
        after = rng.lognormal(0.0, 0.5, 30) * rng.lognormal(0.0, 0.3, 30)
        before = 3.0 * rng.lognormal(0.0, 0.5, 30) * rng.lognormal(0.0, 0.3, 30)
        lo, hi = S.ratio_ci(before, after)
        wide.append(hi - lo)
    assert np.median(wide) > 1.5 * np.median(widths)
    assert S.ratio_ci([1.0, 2.0], [1.0, 1.0]) is None  # below 3 pairs


def test_z95_is_the_normal_quantile():
    """Z95 is written out (scipy.stats is imported on first use, not at import)."""
    from scipy import stats

    assert S.Z95 == float(stats.norm.ppf(0.975))
