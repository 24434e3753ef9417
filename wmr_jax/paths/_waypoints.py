"""User paths from waypoints or a CSV file: a C^2 cubic spline of the tracked point,
made constraint-consistent (docs/model.md §6). Public names: ``paths.from_waypoints``,
``paths.from_csv``.

The spline is clamped, with end slopes from the polynomial through the first/last five
points (four when there are only four), so its errors are those of the clamped cubic
spline (Hall & Meyer 1976): |f - s| <= 5/384 h^4 |f''''|, |f' - s'| <= h^3/24 |f''''|,
|f'' - s''| <= 3/8 h^2 |f''''|, plus the end-slope error. Velocities and accelerations
come from the spline's derivatives (exact for the spline), never from differences of
noisy samples.

Recorded (noisy) samples can be smoothed first (``smooth=NOISE_M``): x and y are
replaced by the values of a cubic smoothing spline (scipy's ``make_smoothing_spline``)
whose penalty lam is chosen so that the residual RMS equals the stated noise (the
discrepancy principle), and the clamped spline is built through those.

Refused, with the place (line/waypoint and time) of the **first** sample that breaks a
rule: fewer than 4 points, non-finite values, non-increasing t, a speed below
``min_speed`` (heading undefined: a stop or a cusp) or above ``v_max``, a tangent turning
by more than 90 degrees between two dense samples (a cusp), a turn radius not above the
tracked point's offset d, and (d > 0) a heading that would make the axle move backward or
(with ``wheel_rate_max``) a wheel rate above the limit. When unsmoothed samples are
refused, the message says whether they look noisy (the residual of a GCV smoothing
spline: large and uncorrelated from sample to sample) and whether ``--smooth`` /
``smooth=`` at that level is accepted. A recorded yaw is checked against the heading the
path gives the robot, not used.
"""

from __future__ import annotations

import bisect
import dataclasses
import math

import jax.numpy as jnp
import numpy as np

from wmr_jax._files import read_text
from wmr_jax._util import clean_float, float_dtype
from wmr_jax.model.params import RobotParams
from wmr_jax.paths.reference import Path

_DENSE = 8  # check points per spline interval
MAX_ROWS = 100_000  # waypoints of a path file (a 0.1 s grid for 2.8 hours)


# ----------------------------------------------------------------------------- spline
def _end_slope(t, y):
    """Derivative at t[0] of the interpolating polynomial through the given points."""
    c = np.polyfit(t - t[0], y, len(t) - 1)
    return float(c[-2])


def spline_coefficients(t, y):
    """Clamped cubic spline through (t_i, y_i): per-interval (c0, c1, c2, c3), (n-1, 4)."""
    t, y = np.asarray(t, float), np.asarray(y, float)
    n = t.size
    k = min(5, n)
    s0 = _end_slope(t[:k], y[:k])
    s1 = -_end_slope(-t[::-1][:k], y[::-1][:k])
    h = np.diff(t)
    dl = np.diff(y) / h
    m = np.empty(n)
    m[0], m[-1] = s0, s1
    if n > 2:  # tridiagonal system for the interior slopes (C^2 at the knots), Thomas
        a = h[1:]  # sub-diagonal coefficient of m_{i-1}
        b = 2.0 * (h[:-1] + h[1:])
        c = h[:-1].copy()  # super-diagonal coefficient of m_{i+1}
        rhs = 3.0 * (h[1:] * dl[:-1] + h[:-1] * dl[1:])
        rhs[0] -= a[0] * s0
        rhs[-1] -= c[-1] * s1
        for i in range(1, n - 2):
            w = a[i] / b[i - 1]
            b[i] -= w * c[i - 1]
            rhs[i] -= w * rhs[i - 1]
        x = np.empty(n - 2)
        x[-1] = rhs[-1] / b[-1]
        for i in range(n - 4, -1, -1):
            x[i] = (rhs[i] - c[i] * x[i + 1]) / b[i]
        m[1:-1] = x
    c2 = (3.0 * dl - 2.0 * m[:-1] - m[1:]) / h
    c3 = (m[:-1] + m[1:] - 2.0 * dl) / h**2
    return np.stack([y[:-1], m[:-1], c2, c3], axis=1)


def _eval(xp, knots, coef, t):
    """Value, first and second derivative of the spline at t (NumPy or jax.numpy)."""
    i = xp.clip(xp.searchsorted(knots, t, side="right") - 1, 0, knots.shape[0] - 2)
    u = t - knots[i]
    c0, c1, c2, c3 = (coef[i, j] for j in range(4))
    return (c0 + u * (c1 + u * (c2 + u * c3)), c1 + u * (2 * c2 + 3 * u * c3), 2 * c2 + 6 * u * c3)


# ------------------------------------------------------------------------------ checks
def _num(v) -> str:
    """A number for a message, as the user wrote it (float32 values without their
    float32 digits: 0.15, not 0.15000000596046448)."""
    return repr(clean_float(v))


def _check_shape(t, x, y, label_row):
    n = t.size
    if n < 4:
        raise ValueError(f"path: need at least 4 waypoints for a smooth reference, got {n}")
    for name, a in (("t", t), ("x", x), ("y", y)):
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise ValueError(f"path at {label_row(bad[0])}: {name} is not finite ({a[bad[0]]!r})")
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        i = bad[0] + 1
        raise ValueError(
            f"path at {label_row(i)}: t must increase, got t = {t[i]!r} after {t[i - 1]!r}"
        )


def _first(mask):
    k = np.flatnonzero(mask)
    return int(k[0]) if k.size else None


def _motion_problem(tt, vel, acc, p: RobotParams, v_max, min_speed, wheel_rate_max):
    """(kappa, (index, message) of the earliest dense sample breaking a rule, or None).
    The earliest, not the worst: the first place the robot cannot follow the path."""
    speed = np.hypot(vel[:, 0], vel[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = (vel[:, 0] * acc[:, 1] - vel[:, 1] * acc[:, 0]) / speed**3
    found = []  # (index, rule order, message)

    k = _first(speed < min_speed)
    if k is not None:
        found.append(
            (
                k,
                0,
                f"speed {speed[k]:.3g} m/s is below min_speed = {_num(min_speed)} m/s: the "
                "heading is undefined (a stop or a cusp)",
            )
        )
    k = _first(speed > v_max)
    if k is not None:
        found.append((k, 1, f"speed {speed[k]:.4g} m/s is above v_max = {_num(v_max)} m/s"))
    ang = np.arctan2(vel[:, 1], vel[:, 0])
    turn = np.abs(np.angle(np.exp(1j * np.diff(ang))))
    k = _first(turn > 0.5 * math.pi)
    if k is not None:
        found.append(
            (
                k,
                2,
                f"the direction of travel reverses ({math.degrees(turn[k]):.0f} degrees "
                "between two close samples): a cusp",
            )
        )
    d = float(np.asarray(p.d))
    if d > 0:
        k = _first(np.abs(kappa) * d >= 1.0)
        if k is not None:
            found.append(
                (
                    k,
                    3,
                    f"turn radius {1 / abs(kappa[k]):.3g} m is not above the tracked point's "
                    f"offset d = {_num(p.d)} m: the robot cannot make it",
                )
            )
    if d == 0 and wheel_rate_max is not None:  # heading = tangent: v = speed, w = kappa speed
        b, r = float(np.asarray(p.b)), float(np.asarray(p.r))
        wr = (speed + 0.5 * b * np.abs(kappa) * speed) / r
        k = _first(wr > wheel_rate_max)
        if k is not None:
            found.append(
                (
                    k,
                    4,
                    f"wheel rate {wr[k]:.4g} rad/s is above wheel_rate_max = "
                    f"{_num(wheel_rate_max)} rad/s",
                )
            )
    if not found:
        return kappa, None
    k, _, msg = min(found)
    return kappa, (k, msg)


def _velocity(knots, coef):
    """(x', y') at a scalar t: ``_eval``'s formula in plain floats (fast for long paths)."""
    kn, cx, cy = knots.tolist(), coef[0].tolist(), coef[1].tolist()
    last = len(kn) - 2

    def vel(t):
        i = min(max(bisect.bisect_right(kn, t) - 1, 0), last)
        u = t - kn[i]
        a, c = cx[i], cy[i]
        return (a[1] + u * (2 * a[2] + 3 * u * a[3]), c[1] + u * (2 * c[2] + 3 * u * c[3]))

    return vel


def _heading(knots, coef, tt, kappa0, p: RobotParams, wheel_rate_max):
    """Integrate the heading of (6) on the dense grid ``tt`` (d > 0): (phi at each sample
    reached, (index, message) of the first sample where the axle would move backward or
    a wheel rate passes ``wheel_rate_max``, or None)."""
    d, b, r = (float(np.asarray(v)) for v in (p.d, p.b, p.r))
    vel = _velocity(knots, coef)

    v0 = vel(tt[0])
    phi = math.atan2(v0[1], v0[0]) - math.asin(max(-1.0, min(1.0, d * kappa0)))
    out = np.empty(tt.size)
    for k in range(tt.size):
        out[k] = phi
        vk = vel(tt[k])
        s, c = math.sin(phi), math.cos(phi)
        v_ax = vk[0] * c + vk[1] * s
        w = (-vk[0] * s + vk[1] * c) / d
        if v_ax <= 0:
            return out[: k + 1], (
                k,
                f"the axle would have to move backward (forward speed {v_ax:.3g} m/s): "
                "the tracked point turns too sharply for this robot",
            )
        if wheel_rate_max is not None:
            wr = max(abs(v_ax + 0.5 * b * w), abs(v_ax - 0.5 * b * w)) / r
            if wr > wheel_rate_max:
                return out[: k + 1], (
                    k,
                    f"wheel rate {wr:.4g} rad/s is above wheel_rate_max = "
                    f"{_num(wheel_rate_max)} rad/s",
                )
        if k + 1 == tt.size:
            break
        h = tt[k + 1] - tt[k]
        n = max(1, math.ceil(h * math.hypot(*vk) / (0.5 * d)))  # RK4 stable steps

        def f(sx, ph):
            vx, vy = vel(sx)
            return (-vx * math.sin(ph) + vy * math.cos(ph)) / d

        for j in range(n):
            t0, hh = tt[k] + j * h / n, h / n
            k1 = f(t0, phi)
            k2 = f(t0 + hh / 2, phi + hh / 2 * k1)
            k3 = f(t0 + hh / 2, phi + hh / 2 * k2)
            k4 = f(t0 + hh, phi + hh * k3)
            phi += hh / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return out, None


# -------------------------------------------------------------------------------- path
def _make_path(knots, coef, name, size_m, t_final, origin=(0.0, 0.0)):

    @dataclasses.dataclass(frozen=True)
    class WaypointPath(Path):
        """A spline path in the local frame of its first waypoint (``origin``: that
        point's map-frame position, to add back to a reported or plotted position);
        refuses to be sampled past its last waypoint."""

        origin: tuple = (0.0, 0.0)

        def sample(self, params, t_final, td):
            if t_final > self.t_final * (1 + 1e-9) + 1e-12:
                raise ValueError(
                    f"t_final = {t_final} s is past the end of path "
                    f"{self.name!r} ({self.t_final} s)"
                )
            return Path.sample(self, params, t_final, td)

    def xy_all(s):
        dt = float_dtype()
        kn = jnp.asarray(knots, dt)
        return [_eval(jnp, kn, jnp.asarray(c, dt), s) for c in coef]

    def xy(p, s):
        return jnp.stack([v[0] for v in xy_all(s)])

    def rates(p, s, z):
        (_, xd, xdd), (_, yd, ydd) = xy_all(s)
        sn, cs = jnp.sin(z[2]), jnp.cos(z[2])
        dpos = p.d > 0
        w_d = (-xd * sn + yd * cs) / jnp.where(dpos, p.d, 1.0)  # (6)
        w_0 = (xd * ydd - yd * xdd) / (xd * xd + yd * yd)  # tangent's turn rate
        w = jnp.where(dpos, w_d, w_0)
        v = xd * cs + yd * sn
        return jnp.stack([xd, yd, w, (v + 0.5 * p.b * w) / p.r, (v - 0.5 * p.b * w) / p.r])

    def z0(p):
        s = jnp.zeros((), float_dtype())
        (x0, xd, xdd), (y0, yd, ydd) = xy_all(s)
        kappa = (xd * ydd - yd * xdd) / (xd * xd + yd * yd) ** 1.5
        ph = jnp.arctan2(yd, xd) - jnp.arcsin(jnp.clip(p.d * kappa, -1.0, 1.0))
        return jnp.stack([x0, y0, ph, 0.0 * ph, 0.0 * ph])

    return WaypointPath(name, size_m, t_final, rates=rates, z0=z0, xy=xy, origin=origin)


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


def _noise_hint(t, x, y, retry) -> str:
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


def _check_yaw(yaw, heading, t, label_row):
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


def from_waypoints(
    points,
    t=None,
    *,
    speed: float | None = None,
    params: RobotParams | None = None,
    v_max: float = 2.0,
    min_speed: float = 1e-3,
    wheel_rate_max: float | None = None,
    name: str = "waypoints",
    size_m: float | None = None,
    smooth: float | None = None,
    yaw=None,
    _label_row=None,
    _hint: bool = True,
):
    """A smooth, constraint-consistent reference through waypoints of the tracked point.

    points  (N, 2) positions (x, y) [m] of the tracked point P, N >= 4
    t       (N,) times [s], strictly increasing (shifted to start at 0); or None with
            ``speed`` [m/s]: times from the chord lengths at that speed
    params  the robot the checks use (default Drishti): its d decides the turn-radius and
            backward-axle checks. The reference itself is built for the robot it is
            sampled with (``Path.sample(params, ...)``).
    v_max, min_speed [m/s], wheel_rate_max [rad/s] (None: unchecked): stated limits.
    size_m  size for % errors (default: the larger side of the bounding box).
    smooth  the position noise [m] (standard deviation per coordinate) of recorded
            samples: x and y are replaced by a cubic smoothing spline's values whose
            residual RMS equals it (``smooth_positions``), N >= 5; None: interpolated.
    yaw     (N,) recorded heading [rad] of the robot, or None: checked against the
            heading the path gives the robot (within YAW_TOL_DEG), not used, since in
            this model the heading follows from the tracked point's path.
    Positions are in the frame of the first waypoint (``origin``: its map-frame x, y).
    Returns a ``Path``; heading from (6) (the tangent direction when d = 0), wheel rates
    (v +- b w / 2) / r, q-dot and q-double-dot from the spline's derivatives.
    A refusal names the first time the robot cannot follow the path and, for samples
    not smoothed, whether they look noisy and whether ``smooth`` helps.
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"path: points must have shape (N, 2), got {pts.shape}")
    label_row = _label_row or (lambda i: f"waypoint {int(i)}")
    x, y = pts[:, 0], pts[:, 1]
    if t is None:
        if speed is None or isinstance(speed, bool) or not (float(speed) > 0):
            raise ValueError(f"path: give t or a positive speed, got t=None, speed={speed!r}")
        t = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))]) / float(speed)
    t = np.asarray(t, dtype=float)
    if t.shape != x.shape:
        raise ValueError(f"path: t has shape {t.shape}, points have {x.shape[0]} rows")
    if smooth is not None and (isinstance(smooth, bool) or not (0 < float(smooth) < math.inf)):
        raise ValueError(f"path: smooth must be a positive noise level in m, got {smooth!r}")
    if yaw is not None:
        yaw = np.asarray(yaw, dtype=float)
        if yaw.shape != x.shape:
            raise ValueError(f"path: yaw has shape {yaw.shape}, points have {x.shape[0]} rows")
        bad = np.flatnonzero(~np.isfinite(yaw))
        if bad.size:
            raise ValueError(f"path at {label_row(bad[0])}: yaw is not finite ({yaw[bad[0]]!r})")
    _check_shape(t, x, y, label_row)
    t = t - t[0]
    origin = (float(x[0]), float(y[0]))
    x, y = x - origin[0], y - origin[1]  # exact in float64 for map coordinates
    if smooth is not None:
        if t.size < 5:
            raise ValueError(f"path: smoothing needs at least 5 waypoints, got {t.size}")
        x, y = smooth_positions(t, x, float(smooth)), smooth_positions(t, y, float(smooth))
    params = RobotParams.drishti() if params is None else params
    coef = [spline_coefficients(t, x), spline_coefficients(t, y)]

    def label(tk):
        i = int(np.clip(np.searchsorted(t, tk, side="right") - 1, 0, t.size - 2))
        return f"near t = {tk:.4g} s (between {label_row(i)} and {label_row(i + 1)})"

    u = np.linspace(0.0, 1.0, _DENSE, endpoint=False)
    tt = np.concatenate([(t[:-1, None] + u * np.diff(t)[:, None]).ravel(), t[-1:]])
    ex, ey = _eval(np, t, coef[0], tt), _eval(np, t, coef[1], tt)
    vel, acc = np.stack([ex[1], ey[1]], 1), np.stack([ex[2], ey[2]], 1)
    kappa, problem = _motion_problem(tt, vel, acc, params, v_max, min_speed, wheel_rate_max)
    if float(np.asarray(params.d)) > 0:  # up to the first motion problem: the earlier one
        stop = tt.size if problem is None else problem[0] + 1
        heading, early = _heading(t, coef, tt[:stop], kappa[0], params, wheel_rate_max)
        problem = early or problem
    else:
        heading = np.arctan2(vel[:, 1], vel[:, 0])
    if problem is not None:
        k, msg = problem
        hint = ""
        if smooth is None and _hint:
            pts0 = np.stack([x + origin[0], y + origin[1]], 1)
            hint = _noise_hint(
                t,
                x,
                y,
                lambda s: from_waypoints(
                    pts0,
                    t,
                    params=params,
                    v_max=v_max,
                    min_speed=min_speed,
                    wheel_rate_max=wheel_rate_max,
                    smooth=s,
                    _hint=False,
                ),
            )
        raise ValueError(f"path {label(tt[k])}: {msg}{hint}")
    if yaw is not None:
        _check_yaw(yaw, heading[::_DENSE], t, label_row)
    if size_m is None:
        size_m = float(max(np.ptp(x), np.ptp(y))) or 1.0
    return _make_path(t, coef, name, float(size_m), float(t[-1]), origin)


# --------------------------------------------------------------------------------- CSV
def from_csv(
    file,
    *,
    params: RobotParams | None = None,
    v_max: float = 2.0,
    min_speed: float = 1e-3,
    wheel_rate_max: float | None = None,
    name: str | None = None,
    size_m: float | None = None,
    smooth: float | None = None,
):
    """A reference from a CSV file with a header naming the columns t (or time), x, y in
    any order (s, m, m of the tracked point); a column yaw (or phi, heading) [rad] is
    checked against the path's heading (``from_waypoints``' ``yaw``), any other column
    is ignored. Blank lines and lines starting with '#' are skipped. Errors name the file
    and the line. ``smooth``: the position noise [m] of a recorded path (a smoothing
    spline, ``from_waypoints``). The rest as ``from_waypoints``."""
    import os

    fname = os.fspath(file)
    cols, lines = _read_csv(fname)
    base = os.path.splitext(os.path.basename(fname))[0]
    try:
        return from_waypoints(
            np.stack([cols["x"], cols["y"]], 1),
            cols["t"],
            params=params,
            v_max=v_max,
            min_speed=min_speed,
            wheel_rate_max=wheel_rate_max,
            name=name or base,
            size_m=size_m,
            smooth=smooth,
            yaw=cols.get("yaw"),
            _label_row=lambda i: f"line {lines[int(i)]}",
        )
    except ValueError as e:
        raise ValueError(f"path file {fname!r}: {str(e).removeprefix('path ')}") from None


COLUMNS = {"t": ("t", "time"), "x": ("x",), "y": ("y",), "yaw": ("yaw", "phi", "heading")}


def _columns(fname: str, ln: int, cells: list) -> dict:
    """{column: its index} of a CSV header: t (or time), x, y required, yaw (or phi,
    heading) optional, any other column ignored; a column named twice is refused."""
    names = [c.lower() for c in cells]
    where = {}
    for key, aliases in COLUMNS.items():
        hits = [i for i, n in enumerate(names) if n in aliases]
        if len(hits) > 1:
            raise ValueError(
                f"path file {fname!r} line {ln}: the header names {key} twice "
                f"({', '.join(cells[i] for i in hits)})"
            )
        if hits:
            where[key] = hits[0]
    missing = [k for k in ("t", "x", "y") if k not in where]
    if missing:
        raise ValueError(
            f"path file {fname!r} line {ln}: the header must name the columns t (or time), "
            f"x, y (s, m, m), got {', '.join(cells)}"
        )
    return where


def _read_csv(fname: str):
    """({column: values} of the used columns, the file's line number of each row) of a
    path CSV; errors name the file and the line."""
    text = read_text(fname, "path file", encoding="utf-8-sig")
    rows, lines = [], []
    header = where = None
    for ln, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        cells = [c.strip() for c in s.split(",")]
        if header is None:
            header, where = cells, _columns(fname, ln, cells)
            continue
        if len(cells) != len(header):
            raise ValueError(
                f"path file {fname!r} line {ln}: expected {len(header)} values "
                f"({', '.join(header)}), got {len(cells)}"
            )
        vals = []
        for i in where.values():
            try:
                vals.append(float(cells[i]))
            except ValueError:
                raise ValueError(
                    f"path file {fname!r} line {ln}, column {header[i]}: {cells[i]!r} is not "
                    "a number"
                ) from None
        rows.append(vals)
        lines.append(ln)
        if len(rows) > MAX_ROWS:
            raise ValueError(
                f"path file {fname!r} line {ln}: more than {MAX_ROWS:,} waypoints; "
                "resample the path more coarsely (the spline needs far fewer)"
            )
    if header is None:
        raise ValueError(f"path file {fname!r} is empty (no header t,x,y)")
    a = np.asarray(rows, dtype=float).reshape(-1, len(where))
    return {key: a[:, j] for j, key in enumerate(where)}, lines
