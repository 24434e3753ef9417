"""Fixed-step classical RK4 over pytree states."""
from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax


def _axpy(a, x, y):
    return jax.tree_util.tree_map(lambda xi, yi: yi + a * xi, x, y)


def rk4_step(f, t, y, h):
    """One RK4 step of dy/dt = f(t, y) for a pytree y."""
    k1 = f(t, y)
    k2 = f(t + 0.5 * h, _axpy(0.5 * h, k1, y))
    k3 = f(t + 0.5 * h, _axpy(0.5 * h, k2, y))
    k4 = f(t + h, _axpy(h, k3, y))
    return jax.tree_util.tree_map(
        lambda yi, a, b, c, d: yi + (h / 6.0) * (a + 2.0 * b + 2.0 * c + d), y, k1, k2, k3, k4
    )


def rk4_substeps(f, t0, y0, h, substeps: int):
    """``substeps`` RK4 steps of size h from (t0, y0); returns y(t0 + substeps h)."""

    def body(i, y):
        return rk4_step(f, t0 + i * h, y, h)

    return lax.fori_loop(0, substeps, body, y0)


def rk4_trajectory(f, t0, y0, h, n: int):
    """n RK4 steps; returns the stacked states at t0, t0 + h, ..., t0 + n h."""

    def body(y, i):
        y1 = rk4_step(f, t0 + i * h, y, h)
        return y1, y1

    _, ys = lax.scan(body, y0, jnp.arange(n))
    return jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a[None], b]), y0, ys)
