"""A reference path and its samples at the controller instants (docs/model.md §6).

``Path`` holds the closed form or the ODE of a path; ``Path.sample`` gives the
``Reference`` (t, q, qd, qdd) on the control grid. The built-in paths live in ``paths``,
user paths from waypoints or a CSV file in ``_waypoints``; both build ``Path`` objects.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from wmr_jax._util import float_dtype
from wmr_jax.model.integrate import rk4_trajectory
from wmr_jax.model.params import RobotParams

MAX_STEPS = 10_000_000  # controller samples one reference may hold (10^7 x 5 x 3 floats)


class Reference(NamedTuple):
    """A path sampled at the controller instants t_0 .. t_N (``Path.sample``).

    Attributes:
        t: (N+1,) the instants [s].
        q: (N+1, 5) the desired configuration (x_c, y_c, phi, theta_r, theta_l).
        qd: (N+1, 5) its time derivative.
        qdd: (N+1, 5) its second time derivative.
    """

    t: jax.Array
    q: jax.Array
    qd: jax.Array
    qdd: jax.Array


@dataclasses.dataclass(frozen=True)
class Path:
    """A reference path. Exactly one of ``fn`` (closed form t -> q) or ``rates`` (ODE)."""

    name: str
    size_m: float  # reference size for % errors (circle: diameter)
    t_final: float  # default duration [s]
    fn: Callable | None = None  # fn(params, t) -> (5,)
    rates: Callable | None = None  # rates(params, t, z) -> (5,)
    z0: Callable | None = None  # z0(params) -> (5,)
    xy: Callable | None = None  # optional exact planar positions xy(params, t) -> (2,)
    refine: int = 10  # RK4 steps per controller sample for ODE paths

    def sample(self, params: RobotParams, t_final: float, td: float) -> Reference:
        """The reference at the controller instants 0, td, ..., round(t_final/td) td.

        Compiled once per (path, number of samples, td, dtype) and cached. Refuses more
        than ``MAX_STEPS`` samples (a t_final / td that cannot be meant)."""
        ratio = float(t_final) / float(td)
        if not (math.isfinite(ratio) and ratio <= MAX_STEPS):
            raise ValueError(
                f"t_final / td = {ratio:.3g} control steps is more than "
                f"{MAX_STEPS:.0e} (t_final = {t_final!r} s, td = {td!r} s)"
            )
        n = int(round(ratio))
        return _sampler(self, n, float(td), jax.config.jax_enable_x64)(params)

    def _sample(self, params: RobotParams, n: int, td: float) -> Reference:
        dt = float_dtype()
        t = jnp.arange(n + 1, dtype=dt) * jnp.asarray(td, dt)
        if self.fn is not None:

            def f(s):
                return self.fn(params, s)

            def d1(s):
                return jax.jvp(f, (s,), (jnp.ones_like(s),))[1]

            def d2(s):
                return jax.jvp(d1, (s,), (jnp.ones_like(s),))[1]

            return Reference(t, jax.vmap(f)(t), jax.vmap(d1)(t), jax.vmap(d2)(t))
        h = jnp.asarray(td / self.refine, dt)

        def g(s, z):
            return self.rates(params, s, z)

        z_fine = rk4_trajectory(
            g, jnp.zeros((), dt), jnp.asarray(self.z0(params), dt), h, n * self.refine
        )
        z = z_fine[:: self.refine]
        if self.xy is not None:
            z = z.at[:, :2].set(jax.vmap(lambda s: self.xy(params, s))(t))
        zd = jax.vmap(g)(t, z)
        zdd = jax.vmap(lambda s, zz, vv: jax.jvp(g, (s, zz), (jnp.ones_like(s), vv))[1])(t, z, zd)
        return Reference(t, z, zd, zdd)


@functools.lru_cache(maxsize=128)
def _sampler(path: Path, n: int, td: float, x64: bool):
    return jax.jit(lambda params: path._sample(params, n, td))
