"""Reference trajectories q^d, qd^d, qdd^d for all five coordinates.

A ``Path`` is sampled on the controller's time grid into a ``Reference`` (a pytree of
arrays) once per simulation; the closed loop only indexes it.

Constraint-consistent paths (the defaults) are generated as an ODE z' = rates(t, z) of
the five coordinates whose right-hand side satisfies A(z) rates = 0, so x, y, phi and the
wheel angles all come from one planar motion. qdd^d is the exact time derivative of the
rates along the solution (a JVP), not a finite difference.

Paper-literal paths (``literal=True``) are the printed closed forms (docs/model.md §7):
the literal circle faces +x while it leaves (1.5, 1.5) along +y, a motion no
nonholonomic robot can follow.
"""

from __future__ import annotations

import functools
import math
from typing import Callable

import jax
import jax.numpy as jnp

from wmr_jax._util import float_dtype
from wmr_jax.model.params import RobotParams
from wmr_jax.paths.reference import MAX_STEPS, Path, Reference  # noqa: F401 (the classes live there)


def _wheel_rates_to_q(p: RobotParams, phi, wr, wl):
    """qd = S(phi) (wr, wl): the constraint-consistent generalized velocity."""
    v = 0.5 * p.r * (wr + wl)
    w = p.r * (wr - wl) / p.b
    s, c = jnp.sin(phi), jnp.cos(phi)
    return jnp.stack([v * c - p.d * w * s, v * s + p.d * w * c, w, wr, wl])


# ---------------------------------------------------------------------------------- circle
@functools.lru_cache(maxsize=32)
def circle(R: float = 1.5, omega: float = 0.25, literal: bool = False) -> Path:
    """Section IV.A circle: radius R, rate omega, start (R, R), counter-clockwise.

    Consistent version: the reference point P rides the circle; the axle midpoint runs on
    radius sqrt(R^2 - d^2), heading phi = omega t + pi/2 - asin(d / R).
    Literal version: x = R cos(w t), y = R + R sin(w t), phi = w t, and the printed wheel
    'angles' w (R +- b/2) / r are used as the (constant) wheel rates.
    """
    size, T = 2.0 * R, 2.0 * math.pi / omega
    if literal:

        def fn(p, t):
            return jnp.stack(
                [
                    R * jnp.cos(omega * t),
                    R + R * jnp.sin(omega * t),
                    omega * t,
                    omega * (R + p.b / 2) / p.r * t,
                    omega * (R - p.b / 2) / p.r * t,
                ]
            )

        return Path("circle-literal", size, T, fn=fn)

    def rates(p, t, z):
        v = omega * jnp.sqrt(R**2 - p.d**2)
        wr = (v + 0.5 * p.b * omega) / p.r
        wl = (v - 0.5 * p.b * omega) / p.r
        return _wheel_rates_to_q(p, z[2], wr + 0 * t, wl + 0 * t)

    def z0(p):
        return jnp.stack(
            [
                jnp.asarray(R),
                jnp.asarray(R),
                jnp.pi / 2 - jnp.arcsin(p.d / R),
                jnp.asarray(0.0),
                jnp.asarray(0.0),
            ]
        )

    def xy(p, t):
        return jnp.stack([R * jnp.cos(omega * t), R + R * jnp.sin(omega * t)])

    return Path("circle", size, T, rates=rates, z0=z0, xy=xy)


# ------------------------------------------------------------------------------ lawn mower
def square_wave(t, a: float = 3.0, c: float = 1.6, T: float = 25.0, n_terms: int = 4):
    """Section IV.B Fourier square wave between c and a (rad/s), odd harmonics 1..2n-1."""
    w = (a + c) / 2.0
    for k in range(n_terms):
        n = 2 * k + 1
        amp = 2.0 * (a - c) / math.pi * math.sin(n * math.pi / 2) / n
        w = w + amp * jnp.cos(2 * n * math.pi / T * t)
    return w


@functools.lru_cache(maxsize=32)
def lawnmower(
    a: float = 3.0, c: float = 1.6, T: float = 25.0, n_terms: int = 4, literal: bool = False
) -> Path:
    """Section IV.B lawn mower: wheel rates are Fourier square waves, left delayed by T/2.

    Consistent version: integrate the unicycle kinematics of these wheel rates from q = 0
    (docs/model.md §7). Literal version: the printed x = 0.1 t + 0.3 sin(0.4 t),
    y = 1.2 + 1.2 cos(0.2 t - T), with phi and the wheel angles from the wheel rates.
    Percentages use the 2.4 m y-span of the printed closed form (Table II).
    """

    def wr(t):
        return square_wave(t, a, c, T, n_terms)

    def wl(t):
        return square_wave(t - T / 2, a, c, T, n_terms)

    if literal:
        # phi = (r/b) int (wr - wl) dt, wheel angles = int w dt, all by the same ODE
        def rates(p, t, z):
            xd = 0.1 + 0.12 * jnp.cos(0.4 * t)
            yd = -0.24 * jnp.sin(0.2 * t - T)
            return jnp.stack([xd, yd, p.r * (wr(t) - wl(t)) / p.b, wr(t), wl(t)])

        def xy(p, t):
            return jnp.stack([0.1 * t + 0.3 * jnp.sin(0.4 * t), 1.2 + 1.2 * jnp.cos(0.2 * t - T)])

        def z0(p):
            return jnp.stack(
                [
                    jnp.asarray(0.0),
                    1.2 + 1.2 * jnp.cos(-jnp.asarray(T)),
                    jnp.asarray(0.0),
                    jnp.asarray(0.0),
                    jnp.asarray(0.0),
                ]
            )

        return Path("lawnmower-literal", 2.4, 2 * T, rates=rates, z0=z0, xy=xy)

    def rates(p, t, z):
        return _wheel_rates_to_q(p, z[2], wr(t), wl(t))

    return Path("lawnmower", 2.4, 2 * T, rates=rates, z0=lambda p: jnp.zeros(5))


# ---------------------------------------------------------------------------- user paths
def planar(
    xy: Callable,
    *,
    name: str = "planar",
    size_m: float = 1.0,
    t_final: float = 30.0,
    phi0: float | None = None,
) -> Path:
    """A user planar path for the reference point P: ``xy(t) -> (x, y)`` in metres.

    The heading follows from the lateral constraint (6), d phid = -xd sin phi + yd cos phi,
    integrated from phi0 (default: the tangent direction at t = 0, corrected by the
    curvature so that a circle starts in steady state). Requires d > 0 and a path that
    moves forward. Wheel angles integrate (v +- b w / 2) / r.
    """

    def pd(t):
        return jax.jvp(lambda s: jnp.stack(xy(s)), (t,), (jnp.ones_like(t),))[1]

    def rates(p, t, z):
        vel = pd(t)
        s, c = jnp.sin(z[2]), jnp.cos(z[2])
        w = (-vel[0] * s + vel[1] * c) / p.d
        v = vel[0] * c + vel[1] * s
        return jnp.stack([vel[0], vel[1], w, (v + 0.5 * p.b * w) / p.r, (v - 0.5 * p.b * w) / p.r])

    def z0(p):
        t0 = jnp.asarray(0.0, float_dtype())
        vel = pd(t0)
        acc = jax.jvp(pd, (t0,), (jnp.ones_like(t0),))[1]
        speed = jnp.sqrt(vel[0] ** 2 + vel[1] ** 2)
        kappa = (vel[0] * acc[1] - vel[1] * acc[0]) / speed**3
        ph = jnp.arctan2(vel[1], vel[0]) - jnp.arcsin(jnp.clip(p.d * kappa, -1.0, 1.0))
        if phi0 is not None:
            ph = jnp.asarray(phi0, float_dtype())
        x0 = jnp.stack(xy(t0))
        return jnp.stack([x0[0], x0[1], ph, 0.0 * ph, 0.0 * ph])

    return Path(name, size_m, t_final, rates=rates, z0=z0, xy=lambda p, t: jnp.stack(xy(t)))


@functools.lru_cache(maxsize=32)
def figure8(A: float = 1.5, period: float = 40.0) -> Path:
    """Figure-eight (lemniscate of Gerono) through the origin: x = A sin(W t),
    y = (A/2) sin(2 W t), W = 2 pi / period; size 2A."""
    W = 2.0 * math.pi / period
    return planar(
        lambda t: (A * jnp.sin(W * t), 0.5 * A * jnp.sin(2 * W * t)),
        name="figure8",
        size_m=2.0 * A,
        t_final=period,
    )


def get(name: str, literal: bool = False) -> Path:
    """Built-in path by name: 'circle', 'lawnmower' or 'figure8'."""
    if name == "circle":
        return circle(literal=literal)
    if name == "lawnmower":
        return lawnmower(literal=literal)
    if name == "figure8":
        if literal:
            raise ValueError("figure8 has no paper-literal version (it is not in the paper)")
        return figure8()
    raise ValueError(f"unknown path {name!r}; choose from circle, lawnmower, figure8")


from wmr_jax.paths._waypoints import from_csv, from_waypoints  # noqa: E402,F401  (they build Path objects)
