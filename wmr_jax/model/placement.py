"""Payload placements that keep the loaded robot standing (issue 36, part 3): the loaded
robot's centre of mass at rest stays inside the support polygon with a margin.

The payload of a scenario (``distributions._build``): the carried mass (up to
``payload_mass[1]``) at (px, py), the step mass (up to ``step_mass[1]`` when
``step_prob`` > 0) at (px, -py), and with ``base = 'paper'`` the |sin| mass of
``payload.sinusoid`` (up to its amplitude) at its own point, on the robot of mass m with
its centre of mass at (x_G, y_G). At rest the loaded centre of mass is the mass-weighted
mean of these points; with the polygon convex its margin is least at a corner of the
placement box (px, py at an end of their ranges) with each mass at 0 or its largest value
(``corners``). ``shrunk`` narrows the placement ranges until every corner keeps
``margin``; ``check`` refuses a distribution that leaves the polygon, naming the corner.
"""

from __future__ import annotations

import dataclasses
import itertools

from wmr_jax.model import payload as _payload
from wmr_jax.model._robot_file import support_margin, support_polygon

REST_MARGIN = 0.02  # m at Drishti's scale (its caster 0.374 m behind), times the length scale
_ITERS = 40  # bisection steps of a range end (2^-40 of its length)


def _robot(robot):
    """(m, x_G, y_G, support polygon) of a ``robot.Robot`` (None without casters)."""
    p = robot.params.to_dict()
    poly = support_polygon(p["b"], robot.casters)
    return p["m"], p["d"] - p["K"] / p["m"], -p["K_y"] / p["m"], poly


def _masses(dist):
    """The (carried, step, |sin|) masses [kg] at their largest, and the |sin| point."""
    sin = _payload.sinusoid()
    amp = float(dist.sin_mass) if dist.base == "paper" else 0.0
    step = dist.step_mass[1] if dist.step_prob > 0 else 0.0
    return (dist.payload_mass[1], step, amp), (float(sin.sin_px), float(sin.sin_py))


def corners(dist, robot, px=None, py=None):
    """[(margin [m], corner)] of the loaded centre of mass at rest at every corner: each
    placement (px, py) at an end of its range and each mass at 0 or its largest; ``px``,
    ``py`` replace the distribution's ranges. A corner is a dict of the masses [kg], the
    placement and the loaded centre of mass (x, y) [m]."""
    m, xg, yg, poly = _robot(robot)
    (mp, ms, msin), (sx, sy) = _masses(dist)
    px = dist.payload_px if px is None else px
    py = dist.payload_py if py is None else py
    out = []
    for x, y, a, b, c in itertools.product(px, py, (0.0, mp), (0.0, ms), (0.0, msin)):
        tot = m + a + b + c
        cx = (m * xg + (a + b) * x + c * sx) / tot
        cy = (m * yg + (a - b) * y + c * sy) / tot
        corner = {"payload_mass": a, "step_mass": b, "sin_mass": c, "px": x, "py": y,
                  "com": (cx, cy)}  # fmt: skip
        out.append((support_margin(poly, cx, cy), corner))
    return out


def margin_for(robot, length_scale: float) -> float:
    """The stated margin [m] of ``robot``: ``REST_MARGIN`` times ``length_scale`` (the
    casters' depth over Drishti's 0.374 m: ``robot.scale_factors``), at most half the
    unloaded robot's own margin."""
    m, xg, yg, poly = _robot(robot)
    return min(REST_MARGIN * length_scale, 0.5 * support_margin(poly, xg, yg))


def _worst(dist, robot, px, py) -> float:
    return min(mg for mg, _ in corners(dist, robot, px, py))


def _end(dist, robot, px, py, i: int, target: float, margin: float) -> tuple:
    """px with its end i moved toward ``target`` as far as needed (bisection)."""
    if _worst(dist, robot, px, py) >= margin:
        return px
    good, bad = target, px[i]
    for _ in range(_ITERS):
        mid = 0.5 * (good + bad)
        trial = (mid, px[1]) if i == 0 else (px[0], mid)
        good, bad = (mid, bad) if _worst(dist, robot, trial, py) >= margin else (good, mid)
    return (good, px[1]) if i == 0 else (px[0], good)


def shrunk(dist, robot, margin: float):
    """``dist`` with ``payload_px`` (then, if that is not enough, ``payload_py``) narrowed
    until every corner keeps ``margin`` [m] (``margin_for``); ``dist`` itself when it
    already does, the robot has no casters or would tip unloaded."""
    m, xg, yg, poly = _robot(robot)
    if poly is None or not support_margin(poly, xg, yg) > 0:
        return dist  # no polygon, or the robot alone would tip (its file is refused)
    margin = float(margin)
    px, py = tuple(dist.payload_px), tuple(dist.payload_py)
    if _worst(dist, robot, px, py) >= margin:
        return dist
    x0 = min(max(xg, px[0]), px[1])  # the ranges shrink toward the robot's own COM
    if _worst(dist, robot, (x0, x0), py) < margin:  # too wide sideways: shrink py first
        y0 = min(max(yg, py[0]), py[1])
        lo, hi = 0.0, 1.0
        for _ in range(_ITERS):
            k = 0.5 * (lo + hi)
            trial = (y0 + k * (py[0] - y0), y0 + k * (py[1] - y0))
            lo, hi = (k, hi) if _worst(dist, robot, (x0, x0), trial) >= margin else (lo, k)
        py = (y0 + lo * (py[0] - y0), y0 + lo * (py[1] - y0))
    for i in (1, 0):
        px = _end(dist, robot, px, py, i, x0, margin)
    return dataclasses.replace(dist, payload_px=px, payload_py=py)


def check(dist, robot, where: str) -> None:
    """ValueError naming the corner (masses, placement, loaded centre of mass) where the
    loaded robot of ``dist`` leaves the support polygon of ``robot`` at rest."""
    if _robot(robot)[3] is None:
        return
    mg, c = min(corners(dist, robot), key=lambda t: t[0])
    if mg >= 0:
        return
    raise ValueError(
        f"{where}: payload_px = {list(dist.payload_px)}, payload_py = "
        f"{list(dist.payload_py)} tip the robot over at rest: {c['payload_mass']:g} kg "
        f"carried at ({c['px']:g}, {c['py']:g}) m, {c['step_mass']:g} kg step at "
        f"({c['px']:g}, {-c['py']:g}) m and {c['sin_mass']:g} kg |sin| mass put the "
        f"centre of mass at ({c['com'][0]:.4f}, {c['com'][1]:.4f}) m, {-mg:.4f} m outside "
        "the support polygon"
    )
