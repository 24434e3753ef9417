"""Recorded paths: smoothing noisy samples (a smoothing spline whose residual equals the
stated noise), telling whether refused samples look noisy, checking a recorded yaw."""

from __future__ import annotations

import math

import numpy as np

from wmr_jax.paths._checks import _first

YAW_TOL_DEG = 10.0  # a recorded yaw may differ this much from the model's heading


def smooth_positions(t, v, noise: float):
    """Values at ``t`` of the cubic smoothing spline of samples ``v`` (scipy's
    ``make_smoothing_spline``) whose residual RMS equals ``noise`` (the discrepancy
    principle: the spline removes as much as the stated noise, no more). The residual
    grows with the penalty lam, so lam is found by bracketing in log10(lam); when even a
    straight line is within the noise, the straightest spline tried is used."""
    from scipy.interpolate import make_smoothing_spline
    from scipy.optimize import brentq

    t, v = np.asarray(t, float), np.asarray(v, float)
    span, h = float(t[-1] - t[0]), float(np.min(np.diff(t)))
    fits = {}

    def resid(loglam):
        fit = make_smoothing_spline(t, v, lam=10.0**loglam)(t)
        fits[loglam] = fit
        return math.log(max(float(np.sqrt(np.mean((fit - v) ** 2))), 1e-300) / noise)

    lo, hi = math.log10(h**3) - 6.0, math.log10(span**3) + 6.0  # lam is in s^3
    if resid(hi) <= 0:
        return fits[hi]
    if resid(lo) >= 0:
        return fits[lo]
    x = brentq(resid, lo, hi, xtol=1e-3)
    return fits[x] if x in fits else make_smoothing_spline(t, v, lam=10.0**x)(t)


def _gcv_noise(t, x, y) -> tuple[float, float]:
    """(RMS, lag-1 autocorrelation) of the residual of scipy's smoothing spline with its
    GCV penalty (which needs no noise level), for the coordinate with the larger
    residual. Noise leaves a large residual that is uncorrelated from sample to sample;
    a clean path with sharp features leaves a smooth one (autocorrelation near 1)."""
    from scipy.interpolate import make_smoothing_spline

    best = (0.0, 1.0)
    for v in (x, y):
        r = make_smoothing_spline(t, v)(t) - v
        rms = float(np.sqrt(np.mean(r**2)))
        if rms > best[0]:
            best = (rms, float(np.sum(r[1:] * r[:-1]) / max(np.sum(r**2), 1e-300)))
    return best


def noise_hint(t, x, y, retry) -> str:
    """What to say about noise when unsmoothed samples are refused: whether they look
    noisy (``_gcv_noise``: a residual of 1 um or more, lag-1 autocorrelation below 0.5)
    and whether smoothing at that level (``retry(noise)``) is accepted."""
    if t.size < 5:
        return ""
    sigma, rho = _gcv_noise(t, x, y)
    sigma = float(f"{sigma:.2g}")
    if sigma < 1e-6 or rho > 0.5:
        return (
            "; the positions do not look noisy, so --smooth will not help: the path itself "
            "breaks this rule for this robot"
        )
    try:
        retry(sigma)
    except ValueError:
        return (
            f"; the positions look noisy (a smoothing spline leaves {sigma:.2g} m RMS), but "
            f"smoothing by that much (--smooth {sigma:.2g}) is refused too"
        )
    return (
        f"; the positions look noisy (a smoothing spline leaves {sigma:.2g} m RMS): smooth "
        f"them with --smooth {sigma:.2g} (smooth={sigma:.2g} in from_csv / from_waypoints), "
        "which is accepted"
    )


def check_yaw(yaw, heading, t, label_row):
    """A recorded heading [rad] against the heading the model gives the path (which the
    reference uses: in this model the heading follows from the tracked point's path)."""
    diff = np.angle(np.exp(1j * (np.asarray(yaw, float) - heading)))
    k = _first(np.abs(diff) > math.radians(YAW_TOL_DEG))
    if k is None:
        return
    unit = " (the values look like degrees)" if np.max(np.abs(yaw)) > 2 * math.pi + 0.1 else ""
    raise ValueError(
        f"path at {label_row(k)} (t = {t[k]:.4g} s): yaw {yaw[k]:.4g} rad differs by "
        f"{math.degrees(abs(diff[k])):.0f} degrees (more than {YAW_TOL_DEG:g}) from the "
        f"heading {heading[k]:.4g} rad that the path gives this robot{unit}: yaw must be the "
        "robot's forward direction in radians and x, y the tracked point (offset d ahead of "
        "the axle), not the axle midpoint"
    )
