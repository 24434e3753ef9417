"""The one summary of per-scenario results: diverged scenarios are excluded and counted.

Every report of the project (``wmr tune``'s table, Monte-Carlo studies, the stress report)
summarises with ``summarize``; statistics are over the scenarios whose status is OK, and
the counts say how many did not run to the end. Intervals are 95 %, from ``scipy.stats``:

- mean: Student's t, mean +- t_{0.975, m-1} s / sqrt(m) (m >= 2 finished scenarios; at
  m = 2 the factor is 12.71, not the normal 1.96);
- quantiles (p95): exact and distribution-free, the order statistics (x_(l), x_(u)) with
  P(B < l) <= 2.5 % and P(B >= u) <= 2.5 % for B ~ Binomial(m, q); an end no order
  statistic can bound is infinite (the p95's upper end needs m >= 72: below that even the
  sample maximum lies under the 95th percentile with probability 0.95^m > 2.5 %);
- divergence rate and the fraction of each failure status (``status_fractions``: tipped,
  traction, diverged = non-finite + error bound, unsimulated, and all of them): Wilson
  score interval (right for rates near 0 or 1, unlike the normal approximation);
- improvement factor (ratio of means over paired scenarios): the paired BCa bootstrap
  (``ratio_ci``).
An interval is None where it is undefined (no sample; one sample for the mean); an
unbounded end is +-inf (written "inf" / "-inf" in JSON by ``io.jsonable``).
CVaR_alpha is the mean of the worst ceil(alpha m) finished scenarios.
"""

from __future__ import annotations

import math

import numpy as np

from wmr_jax.simulation.metrics import SUMMARY_KEYS
from wmr_jax.simulation.status import (
    ERROR_BOUND,
    NONFINITE,
    OK,
    TIPPED,
    TRACTION,
    UNSIMULATED,
    status_counts,
)

LEVEL = 0.95


def _st():
    """scipy.stats, imported on first use (not in every command's start)."""
    from scipy import stats

    return stats


Z95 = 1.959963984540054  # scipy.stats.norm.ppf(0.975) (tests/test_statistics.py)


def _level(level: float) -> float:
    level = float(level)
    if not 0.0 < level < 1.0:
        raise ValueError(f"confidence level must lie in (0, 1), got {level!r}")
    return level


def wilson(k: int, n: int, level: float = LEVEL) -> tuple[float, float] | None:
    """Wilson score interval of a binomial rate k / n (scipy.stats.binomtest); None when
    n = 0."""
    if n <= 0:
        return None
    ci = _st().binomtest(int(k), int(n)).proportion_ci(_level(level), method="wilson")
    return (max(0.0, float(ci.low)), min(1.0, float(ci.high)))


def mean_ci(v, level: float = LEVEL) -> tuple[float, float] | None:
    """Student's t interval of the mean of the samples ``v``; None when fewer than 2."""
    v = np.asarray(v, dtype=np.float64).ravel()
    m = v.size
    if m < 2:
        return None
    mean, se = float(np.mean(v)), float(np.std(v, ddof=1)) / math.sqrt(m)
    half = float(_st().t.ppf(0.5 + 0.5 * _level(level), m - 1)) * se
    return (mean - half, mean + half)


def quantile_ci(v_sorted, q: float, level: float = LEVEL) -> tuple[float, float] | None:
    """Exact distribution-free interval of the q-quantile from sorted samples: order
    statistics x_(l) <= x_(u) (1-based) with P(B <= l - 1) <= (1 - level) / 2 and
    P(B >= u) <= (1 - level) / 2, B ~ Binomial(n, q) the number of samples below the
    quantile, so the coverage is at least ``level``. An end that no order statistic
    satisfies is -inf / +inf (unbounded: n too small). None when n = 0."""
    v_sorted = np.asarray(v_sorted, dtype=np.float64).ravel()
    n = v_sorted.size
    if n == 0:
        return None
    if not 0.0 < q < 1.0:
        raise ValueError(f"quantile must lie in (0, 1), got {q!r}")
    tail = 0.5 * (1.0 - _level(level))
    j = np.arange(n + 1)
    cdf, sf = _st().binom.cdf(j, n, q), _st().binom.sf(j, n, q)  # P(B <= j), P(B > j)
    low_ok = np.nonzero(cdf[:n] <= tail)[0]  # l - 1 = j: P(B <= l - 1) <= tail
    high_ok = np.nonzero(sf[:n] <= tail)[0]  # u - 1 = j: P(B >= u) <= tail
    lo = float(v_sorted[low_ok[-1]]) if low_ok.size else -math.inf  # x_(l), 0-based l - 1
    hi = float(v_sorted[high_ok[0]]) if high_ok.size else math.inf  # x_(u), 0-based u - 1
    return (lo, hi)


def stats(v, *, alpha: float = 0.2) -> dict:
    """Statistics of one metric over finished scenarios (float64); None where undefined."""
    v = np.sort(np.asarray(v, dtype=np.float64).ravel())
    m = v.size
    if m == 0:
        keys = ("mean", "mean_ci95", "median", "p95", "p95_ci95", "p99", "max", "cvar")
        return dict.fromkeys(keys)
    k = max(1, int(math.ceil(alpha * m)))
    return {
        "mean": float(np.mean(v)),
        "mean_ci95": mean_ci(v),
        "median": float(np.median(v)),
        "p95": float(np.percentile(v, 95)),
        "p95_ci95": quantile_ci(v, 0.95),
        "p99": float(np.percentile(v, 99)),
        "max": float(v[-1]),
        "cvar": float(np.mean(v[-k:])),
    }


DEFAULT_KEYS = SUMMARY_KEYS

# the failure statuses a report gives a fraction of, grouped (written against the Status
# enum: TIPPED ends a run like a divergence; TRACTION runs to the end, its metrics valid,
# but counts as failed here)
FAILURES = (
    ("tipped", (TIPPED,)),
    ("traction", (TRACTION,)),
    ("diverged", (NONFINITE, ERROR_BOUND)),
    ("unsimulated", (UNSIMULATED,)),
)


def status_fractions(status, level: float = LEVEL) -> dict:
    """The fraction of the scenarios in each failure group of ``FAILURES`` and of all of
    them ("failed": every status but OK), each {"count", "fraction", "ci95"} (the Wilson
    interval at ``level``); fraction and ci95 None when there is no scenario."""
    a = np.asarray(status).ravel()
    n = int(a.size)
    counts = {name: int(np.sum(np.isin(a, codes))) for name, codes in FAILURES}
    counts["failed"] = int(np.sum(a != OK))
    return {
        name: {"count": k, "fraction": k / n if n else None, "ci95": wilson(k, n, level)}
        for name, k in counts.items()
    }


def summarize(metrics: dict, status, keys=DEFAULT_KEYS, *, alpha: float = 0.2) -> dict:
    """Counts and per-metric statistics over the scenarios that finished (status OK).

    metrics: name -> (S,) per-scenario values; status: (S,) codes of ``wmr_jax.simulation.status``.
    Returns {"n", "ok", "diverged" (every scenario not OK), "nonfinite", "error_bound",
    "tipped", "traction", "divergence_rate", "divergence_rate_ci95", "status_counts"
    ({message: count}), "status_fractions" (``status_fractions``), "cvar_alpha",
    name: stats(...) for each key in ``keys``}."""
    status = np.asarray(status).ravel()
    ok = status == OK
    n, n_ok = int(status.size), int(np.sum(ok))
    out: dict = {
        "n": n,
        "ok": n_ok,
        "diverged": n - n_ok,
        "nonfinite": int(np.sum(status == NONFINITE)),
        "error_bound": int(np.sum(status == ERROR_BOUND)),
        "tipped": int(np.sum(status == TIPPED)),
        "traction": int(np.sum(status == TRACTION)),
        "divergence_rate": (n - n_ok) / n if n else None,
        "divergence_rate_ci95": wilson(n - n_ok, n),
        "status_counts": status_counts(status),
        "status_fractions": status_fractions(status),
        "cvar_alpha": alpha,
    }
    for k in keys:
        if k in metrics:
            out[k] = stats(np.asarray(metrics[k]).ravel()[ok], alpha=alpha)
    return out


def improvement(before: tuple, after: tuple, key: str = "avg_path_err_mm") -> dict:
    """Ratio of mean ``key`` before / after over the scenarios where BOTH runs finished,
    with its paired bootstrap interval ``factor_ci95`` (``ratio_ci``).

    before, after: (metrics, status) pairs over the same scenarios. The factor is None
    (undefined) when no scenario finished in both, or the after-mean is 0."""
    (mb, sb), (ma, sa) = before, after
    both = (np.asarray(sb) == OK) & (np.asarray(sa) == OK)
    n_both = int(np.sum(both))
    out = {
        "key": key,
        "n_both": n_both,
        "n": int(both.size),
        "before_mean": None,
        "after_mean": None,
        "factor": None,
    }
    if n_both:
        vb = np.asarray(mb[key], np.float64)[both]
        va = np.asarray(ma[key], np.float64)[both]
        b, a = float(np.mean(vb)), float(np.mean(va))
        out.update(before_mean=b, after_mean=a, factor=(b / a) if a > 0 else None)
        if out["factor"] is not None:
            out["factor_ci95"] = ratio_ci(vb, va)
    return out


def ratio_ci(before, after, level: float = LEVEL) -> tuple[float, float] | None:
    """Interval of mean(before) / mean(after) over paired scenarios: the paired BCa
    bootstrap (scipy.stats.bootstrap, 2,000 resamples, seeded: the same scenarios resampled
    for both, so their common difficulty cancels); None below 3 pairs or when every pair
    is the same (no spread to resample). Like every bootstrap it undercovers at small n
    (its coverage: tests/test_statistics.py, docs/performance.md)."""
    vb, va = np.asarray(before, np.float64), np.asarray(after, np.float64)
    if vb.size < 3 or (np.ptp(vb) == 0 and np.ptp(va) == 0):
        return None
    stats = _st()
    with np.errstate(all="ignore"):
        ci = stats.bootstrap(
            (vb, va),
            lambda x, y, axis=-1: np.mean(x, axis=axis) / np.mean(y, axis=axis),
            paired=True,
            vectorized=True,
            confidence_level=_level(level),
            n_resamples=2000,
            random_state=np.random.default_rng(0),
        ).confidence_interval
    lo, hi = float(ci.low), float(ci.high)
    return None if not (math.isfinite(lo) and math.isfinite(hi)) else (lo, hi)
