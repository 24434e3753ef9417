"""The feasibility checks of a waypoint path (``_waypoints.from_waypoints``): each returns
the first dense sample that breaks a rule, so a refusal names the first place the robot
cannot follow the path."""

from __future__ import annotations

import bisect
import math

import numpy as np

from wmr_jax._util import clean_float
from wmr_jax.model.params import RobotParams

_DENSE = 8  # check points per spline interval


def _num(v) -> str:
    """A number for a message, as the user wrote it (float32 values without their
    float32 digits: 0.15, not 0.15000000596046448)."""
    return repr(clean_float(v))


def check_shape(t, x, y, label_row):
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


def motion_problem(tt, vel, acc, p: RobotParams, v_max, min_speed, wheel_rate_max):
    """(kappa, (index, message) of the earliest dense sample breaking a rule, or None).
    The earliest, not the worst: the first place the robot cannot follow the path."""
    speed = np.hypot(vel[:, 0], vel[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = (vel[:, 0] * acc[:, 1] - vel[:, 1] * acc[:, 0]) / speed**3
    found = []  # (index, rule order, message)

    if (k := _first(speed < min_speed)) is not None:
        found.append(
            (
                k,
                0,
                f"speed {speed[k]:.3g} m/s is below min_speed = {_num(min_speed)} m/s: the "
                "heading is undefined (a stop or a cusp)",
            )
        )
    if (k := _first(speed > v_max)) is not None:
        found.append((k, 1, f"speed {speed[k]:.4g} m/s is above v_max = {_num(v_max)} m/s"))
    ang = np.arctan2(vel[:, 1], vel[:, 0])
    turn = np.abs(np.angle(np.exp(1j * np.diff(ang))))
    if (k := _first(turn > 0.5 * math.pi)) is not None:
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


def heading(knots, coef, tt, kappa0, p: RobotParams, wheel_rate_max):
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
