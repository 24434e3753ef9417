"""The one summary of per-scenario results: diverged scenarios are excluded and counted.

Every report of the project (``wmr tune``'s table, Monte-Carlo studies, the stress report)
summarises with ``summarize``; statistics are over the scenarios whose status is OK, and
the counts say how many did not run to the end. Intervals are 95 %:

- mean: normal approximation, mean +- 1.96 s / sqrt(m) (m >= 2 finished scenarios);
- p95: distribution-free, from the order statistics whose binomial coverage brackets
  the 95th percentile;
- divergence rate: Wilson score interval (right for rates near 0 or 1, unlike the
  normal approximation).
CVaR_alpha is the mean of the worst ceil(alpha m) finished scenarios.
"""

from __future__ import annotations

import math

import numpy as np

from wmr_jax.simulation.metrics import SUMMARY_KEYS
from wmr_jax.simulation.status import ERROR_BOUND, NONFINITE, OK

Z95 = 1.959963984540054


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float] | None:
    """Wilson score interval of a binomial rate k / n; None when n = 0."""
    if n <= 0:
        return None
    p = k / n
    den = 1.0 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, mid - half), min(1.0, mid + half))


def quantile_ci(v_sorted: np.ndarray, q: float, z: float = Z95) -> tuple[float, float] | None:
    """A distribution-free ~95 % interval of the q-quantile from sorted samples: the
    order statistics (l, u) around n q whose binomial coverage is >= 95 % (normal
    approximation of the ranks for large n). None when n < 2."""
    n = v_sorted.size
    if n < 2:
        return None
    half = z * math.sqrt(n * q * (1 - q))
    lo = int(math.floor(n * q - half))
    hi = int(math.ceil(n * q + half))
    return (float(v_sorted[max(lo, 0)]), float(v_sorted[min(hi, n - 1)]))


def stats(v, *, alpha: float = 0.2) -> dict:
    """Statistics of one metric over finished scenarios (float64); None where undefined."""
    v = np.sort(np.asarray(v, dtype=np.float64).ravel())
    m = v.size
    if m == 0:
        keys = ("mean", "mean_ci95", "median", "p95", "p95_ci95", "p99", "max", "cvar")
        return dict.fromkeys(keys)
    mean = float(np.mean(v))
    sd = float(np.std(v, ddof=1)) if m > 1 else math.nan
    k = max(1, int(math.ceil(alpha * m)))
    return {
        "mean": mean,
        "mean_ci95": None
        if m < 2
        else (mean - Z95 * sd / math.sqrt(m), mean + Z95 * sd / math.sqrt(m)),
        "median": float(np.median(v)),
        "p95": float(np.percentile(v, 95)),
        "p95_ci95": quantile_ci(v, 0.95),
        "p99": float(np.percentile(v, 99)),
        "max": float(v[-1]),
        "cvar": float(np.mean(v[-k:])),
    }


DEFAULT_KEYS = SUMMARY_KEYS


def summarize(metrics: dict, status, keys=DEFAULT_KEYS, *, alpha: float = 0.2) -> dict:
    """Counts and per-metric statistics over the scenarios that finished (status OK).

    metrics: name -> (S,) per-scenario values; status: (S,) codes of ``wmr_jax.simulation.status``.
    Returns {"n", "ok", "diverged", "nonfinite", "error_bound", "divergence_rate",
    "divergence_rate_ci95", "cvar_alpha", name: stats(...) for each key in ``keys``}."""
    status = np.asarray(status).ravel()
    ok = status == OK
    n, n_ok = int(status.size), int(np.sum(ok))
    out: dict = {
        "n": n,
        "ok": n_ok,
        "diverged": n - n_ok,
        "nonfinite": int(np.sum(status == NONFINITE)),
        "error_bound": int(np.sum(status == ERROR_BOUND)),
        "divergence_rate": (n - n_ok) / n if n else None,
        "divergence_rate_ci95": wilson(n - n_ok, n),
        "cvar_alpha": alpha,
    }
    for k in keys:
        if k in metrics:
            out[k] = stats(np.asarray(metrics[k]).ravel()[ok], alpha=alpha)
    return out


def improvement(before: tuple, after: tuple, key: str = "avg_path_err_mm") -> dict:
    """Ratio of mean ``key`` before / after over the scenarios where BOTH runs finished.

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
        b = float(np.mean(np.asarray(mb[key], np.float64)[both]))
        a = float(np.mean(np.asarray(ma[key], np.float64)[both]))
        out.update(before_mean=b, after_mean=a, factor=(b / a) if a > 0 else None)
    return out
