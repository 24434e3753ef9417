"""User paths from waypoints or a CSV file: a C^2 cubic spline of the tracked point,
made constraint-consistent (docs/model.md §6). Public names: ``paths.from_waypoints``,
``paths.from_csv``.

The spline is clamped, with end slopes from the polynomial through the first/last five
points (four when there are only four), so its errors are those of the clamped cubic
spline (Hall & Meyer 1976): |f - s| <= 5/384 h^4 |f''''|, |f' - s'| <= h^3/24 |f''''|,
|f'' - s''| <= 3/8 h^2 |f''''|, plus the end-slope error. Velocities and accelerations
come from the spline's derivatives (exact for the spline), never from differences of
noisy samples.

Refused, with the place (line/waypoint and time): fewer than 4 points, non-finite
values, non-increasing t, a speed below ``min_speed`` (heading undefined: a stop or a
cusp) or above ``v_max``, a tangent turning by more than 90 degrees between two dense
samples (a cusp), a turn radius not above the tracked point's offset d, and (d > 0) a
heading that would make the axle move backward or (with ``wheel_rate_max``) a wheel rate
above the limit.
"""

from __future__ import annotations

import bisect
import dataclasses
import math

import jax.numpy as jnp
import numpy as np

from wmr_jax._files import read_text
from wmr_jax._util import float_dtype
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
def _fail(what: str, tk: float, label) -> None:
    raise ValueError(f"path {label(tk)}: {what}")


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


def _check_motion(tt, vel, acc, p: RobotParams, v_max, min_speed, wheel_rate_max, label):
    speed = np.hypot(vel[:, 0], vel[:, 1])
    k = int(np.argmin(speed))
    if speed[k] < min_speed:
        _fail(
            f"speed {speed[k]:.3g} m/s is below min_speed = {min_speed} m/s: the heading is "
            "undefined (a stop or a cusp)",
            tt[k],
            label,
        )
    k = int(np.argmax(speed))
    if speed[k] > v_max:
        _fail(f"speed {speed[k]:.4g} m/s is above v_max = {v_max} m/s", tt[k], label)
    ang = np.arctan2(vel[:, 1], vel[:, 0])
    turn = np.abs(np.angle(np.exp(1j * np.diff(ang))))
    k = int(np.argmax(turn))
    if turn[k] > 0.5 * math.pi:
        _fail(
            f"the direction of travel reverses ({math.degrees(turn[k]):.0f} degrees between "
            "two close samples): a cusp",
            tt[k],
            label,
        )
    kappa = (vel[:, 0] * acc[:, 1] - vel[:, 1] * acc[:, 0]) / speed**3
    d = float(np.asarray(p.d))
    k = int(np.argmax(np.abs(kappa)))
    if d > 0 and abs(kappa[k]) * d >= 1.0:
        _fail(
            f"turn radius {1 / abs(kappa[k]):.3g} m is not above the tracked point's offset "
            f"d = {d} m: the robot cannot make it",
            tt[k],
            label,
        )
    if d == 0 and wheel_rate_max is not None:  # heading = tangent: v = speed, w = kappa speed
        b, r = float(np.asarray(p.b)), float(np.asarray(p.r))
        wr = (speed + 0.5 * b * np.abs(kappa) * speed) / r
        k = int(np.argmax(wr))
        if wr[k] > wheel_rate_max:
            _fail(
                f"wheel rate {wr[k]:.4g} rad/s is above wheel_rate_max = {wheel_rate_max}",
                tt[k],
                label,
            )
    return kappa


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


def _check_heading(knots, coef, tt, kappa0, p: RobotParams, wheel_rate_max, label):
    """Integrate the heading of (6) on the dense grid; the axle must move forward."""
    d, b, r = (float(np.asarray(v)) for v in (p.d, p.b, p.r))
    vel = _velocity(knots, coef)

    v0 = vel(tt[0])
    phi = math.atan2(v0[1], v0[0]) - math.asin(max(-1.0, min(1.0, d * kappa0)))
    for k in range(tt.size):
        vk = vel(tt[k])
        s, c = math.sin(phi), math.cos(phi)
        v_ax = vk[0] * c + vk[1] * s
        w = (-vk[0] * s + vk[1] * c) / d
        if v_ax <= 0:
            _fail(
                f"the axle would have to move backward (forward speed {v_ax:.3g} m/s): "
                "the tracked point turns too sharply for this robot",
                tt[k],
                label,
            )
        if wheel_rate_max is not None:
            wr = max(abs(v_ax + 0.5 * b * w), abs(v_ax - 0.5 * b * w)) / r
            if wr > wheel_rate_max:
                _fail(
                    f"wheel rate {wr:.4g} rad/s is above wheel_rate_max = {wheel_rate_max}",
                    tt[k],
                    label,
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
    _label_row=None,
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
    Positions are in the frame of the first waypoint (``origin``: its map-frame x, y).
    Returns a ``Path``; heading from (6) (the tangent direction when d = 0), wheel rates
    (v +- b w / 2) / r, q-dot and q-double-dot from the spline's derivatives.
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
    _check_shape(t, x, y, label_row)
    t = t - t[0]
    origin = (float(x[0]), float(y[0]))
    x, y = x - origin[0], y - origin[1]  # exact in float64 for map coordinates
    params = RobotParams.drishti() if params is None else params
    coef = [spline_coefficients(t, x), spline_coefficients(t, y)]

    def label(tk):
        i = int(np.clip(np.searchsorted(t, tk, side="right") - 1, 0, t.size - 2))
        return f"near t = {tk:.4g} s (between {label_row(i)} and {label_row(i + 1)})"

    u = np.linspace(0.0, 1.0, _DENSE, endpoint=False)
    tt = np.concatenate([(t[:-1, None] + u * np.diff(t)[:, None]).ravel(), t[-1:]])
    ex, ey = _eval(np, t, coef[0], tt), _eval(np, t, coef[1], tt)
    vel, acc = np.stack([ex[1], ey[1]], 1), np.stack([ex[2], ey[2]], 1)
    kappa = _check_motion(tt, vel, acc, params, v_max, min_speed, wheel_rate_max, label)
    if float(np.asarray(params.d)) > 0:
        _check_heading(t, coef, tt, kappa[0], params, wheel_rate_max, label)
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
):
    """A reference from a CSV file with a header naming the columns t, x, y (any order;
    s, m, m of the tracked point). Blank lines and lines starting with '#' are skipped.
    Errors name the file and the line. The rest as ``from_waypoints``."""
    import os

    fname = os.fspath(file)
    header, rows, lines = _read_csv(fname)
    a = np.asarray(rows, dtype=float).reshape(-1, 3)
    col = {h: a[:, i] for i, h in enumerate(header)}
    base = os.path.splitext(os.path.basename(fname))[0]
    try:
        return from_waypoints(
            np.stack([col["x"], col["y"]], 1),
            col["t"],
            params=params,
            v_max=v_max,
            min_speed=min_speed,
            wheel_rate_max=wheel_rate_max,
            name=name or base,
            size_m=size_m,
            _label_row=lambda i: f"line {lines[int(i)]}",
        )
    except ValueError as e:
        raise ValueError(f"path file {fname!r}: {str(e).removeprefix('path ')}") from None


def _read_csv(fname: str):
    """(header, the rows of numbers, the file's line number of each row) of a path CSV;
    errors name the file and the line."""
    text = read_text(fname, "path file", encoding="utf-8-sig")
    rows, lines = [], []
    header = None
    for ln, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        cells = [c.strip() for c in s.split(",")]
        if header is None:
            header = [c.lower() for c in cells]
            if sorted(header) != ["t", "x", "y"]:
                raise ValueError(
                    f"path file {fname!r} line {ln}: the header must name the "
                    f"columns t, x, y (s, m, m), got {', '.join(cells)}"
                )
            continue
        if len(cells) != 3:
            raise ValueError(
                f"path file {fname!r} line {ln}: expected 3 values (t, x, y), got {len(cells)}"
            )
        vals = []
        for col, c in zip(header, cells, strict=False):
            try:
                vals.append(float(c))
            except ValueError:
                raise ValueError(
                    f"path file {fname!r} line {ln}, column {col}: {c!r} is not a number"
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
    return header, rows, lines
