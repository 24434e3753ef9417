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

import dataclasses
import math

import jax.numpy as jnp
import numpy as np

from wmr_jax._files import read_text
from wmr_jax._util import float_dtype
from wmr_jax.model.params import RobotParams
from wmr_jax.paths._checks import _DENSE, check_shape, heading, motion_problem
from wmr_jax.paths._recorded import check_yaw, noise_hint, smooth_positions
from wmr_jax.paths.reference import Path

MAX_ROWS = 100_000  # waypoints of a path file (a 0.1 s grid for 2.8 hours)


# ----------------------------------------------------------------------------- spline
def _end_slope(t, y):
    """Derivative at t[0] of the interpolating polynomial through the given points."""
    c = np.polyfit(t - t[0], y, len(t) - 1)
    return float(c[-2])


def spline_coefficients(t, y):
    """Clamped cubic spline through (t_i, y_i): per-interval (c0, c1, c2, c3), (n-1, 4),
    the value c0 + c1 u + c2 u^2 + c3 u^3 at u = t - t_i. The end slopes are those of the
    interpolating polynomial through the first (last) five points; the interior slopes
    (C^2 at the knots) are scipy's ``CubicSpline`` with those first-derivative ends."""
    from scipy.interpolate import CubicSpline

    t, y = np.asarray(t, float), np.asarray(y, float)
    k = min(5, t.size)
    s0 = _end_slope(t[:k], y[:k])
    s1 = -_end_slope(-t[::-1][:k], y[::-1][:k])
    spline = CubicSpline(t, y, bc_type=((1, s0), (1, s1)))
    return np.ascontiguousarray(spline.c[::-1].T)


def _eval(xp, knots, coef, t):
    """Value, first and second derivative of the spline at t (NumPy or jax.numpy)."""
    i = xp.clip(xp.searchsorted(knots, t, side="right") - 1, 0, knots.shape[0] - 2)
    u = t - knots[i]
    c0, c1, c2, c3 = (coef[i, j] for j in range(4))
    return (c0 + u * (c1 + u * (c2 + u * c3)), c1 + u * (2 * c2 + 3 * u * c3), 2 * c2 + 6 * u * c3)


# -------------------------------------------------------------------------------- path
def _make_path(knots, coef, name, size_m, t_final, origin=(0.0, 0.0)):

    @dataclasses.dataclass(frozen=True)
    class WaypointPath(Path):
        """A spline path in the local frame of its first waypoint (``origin``: that
        point's map-frame position, to add back to a reported or plotted position);
        refuses to be sampled more than one sample (``td``) past its last waypoint (a
        horizon read back in float32, or rounded to the ``td`` grid, stays accepted)."""

        origin: tuple = (0.0, 0.0)

        def sample(self, params, t_final, td):
            if t_final > (self.t_final + float(td)) * (1 + 1e-9) + 1e-12:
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


def _inputs(points, t, speed, smooth, yaw, label_row):
    """(t, x, y, yaw) as float arrays, checked: the shapes, the speed when t is None,
    ``smooth`` and a finite yaw."""
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"path: points must have shape (N, 2), got {pts.shape}")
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
    return t, x, y, yaw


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
    not smoothed, whether they look noisy and whether ``smooth`` helps. Over 60 lines: the
    arguments' docs.
    """
    label_row = _label_row or (lambda i: f"waypoint {int(i)}")
    t, x, y, yaw = _inputs(points, t, speed, smooth, yaw, label_row)
    check_shape(t, x, y, label_row)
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
    kappa, problem = motion_problem(tt, vel, acc, params, v_max, min_speed, wheel_rate_max)
    if float(np.asarray(params.d)) > 0:  # up to the first motion problem: the earlier one
        stop = tt.size if problem is None else problem[0] + 1
        phi_ref, early = heading(t, coef, tt[:stop], kappa[0], params, wheel_rate_max)
        problem = early or problem
    else:
        phi_ref = np.arctan2(vel[:, 1], vel[:, 0])
    if problem is not None:
        k, msg = problem
        hint = ""
        if smooth is None and _hint:  # would --smooth at the noise level be accepted?
            pts0 = np.stack([x + origin[0], y + origin[1]], 1)
            lim = dict(params=params, v_max=v_max, min_speed=min_speed)
            hint = noise_hint(
                t,
                x,
                y,
                lambda s: from_waypoints(
                    pts0, t, **lim, wheel_rate_max=wheel_rate_max, smooth=s, _hint=False
                ),
            )
        raise ValueError(f"path {label(tt[k])}: {msg}{hint}")
    if yaw is not None:
        check_yaw(yaw, phi_ref[::_DENSE], t, label_row)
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
