"""Fixed-step classical RK4 over pytree states."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax

from wmr_jax._util import identity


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


def rk4_step_tv(f, y, h, a0, am, a1, store=identity):
    """RK4 step of dy/dt = f(y, a(t)) with the time-varying arguments a precomputed at the
    step's start, midpoint and end (a is exogenous: it does not depend on y). ``store``
    (``_util.store_for``): applied to the stages k1..k3, each read by the next stage and
    by the update."""
    k1 = store(f(y, a0))
    k2 = store(f(_axpy(0.5 * h, k1, y), am))
    k3 = store(f(_axpy(0.5 * h, k2, y), am))
    k4 = f(_axpy(h, k3, y), a1)
    return jax.tree_util.tree_map(
        lambda yi, a, b, c, d: yi + (h / 6.0) * (a + 2.0 * b + 2.0 * c + d), y, k1, k2, k3, k4
    )


def rk4_substeps_exo(f, a_of, y0, t0, h, substeps: int, a0=None, unroll: int = 1, store=identity):
    """``substeps`` RK4 steps of dy/dt = f(y, a(t)) where a = a_of(t, store) depends on
    time only.

    a is evaluated once at each of the 2 substeps + 1 half-step times t0 + j h/2 (the
    start value ``a0`` may be passed in when the caller has it); the end of one substep is
    carried as the start of the next, so nothing is stacked or sliced in the hot loop and,
    under vmap, every leaf stays a contiguous batch vector. ``unroll``: of the substep
    loop. ``store``: see ``rk4_step_tv``."""
    half = 0.5 * h
    dt = jnp.result_type(t0)
    a0 = a_of(t0, store) if a0 is None else a0

    def body(carry, i):
        y, a_start = carry
        j = (2 * i).astype(dt)
        am = a_of(t0 + half * (j + 1.0), store)
        a1 = a_of(t0 + half * (j + 2.0), store)
        return (rk4_step_tv(f, y, h, a_start, am, a1, store), a1), None

    (y, _), _ = lax.scan(body, (y0, a0), jnp.arange(substeps), unroll=unroll)
    return y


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


def rk4_split_exo(f, a_of, u_of, y0, t0, h, substeps: int, split, a0=None, store=identity):
    """``substeps`` RK4 steps of size h of dy/dt = f(y, (a(t), u)) over [t0, t0 + substeps
    h], with the step that contains t0 + split (0 <= split <= substeps h) divided into two
    at that point: substeps + 1 steps, one of them possibly of length 0 (the identity).

    a = a_of(t, store) is continuous in time (evaluated once per stage time, the end of
    one step carried as the start of the next). u = u_of(after, s) is piecewise smooth in
    the time s since t0 and may jump at the split: ``after`` is False on steps before it,
    True after. The split point is a step boundary, so the result is smooth in ``split``.
    ``store``: see ``rk4_step_tv``."""
    dt = jnp.result_type(t0)
    j = jnp.clip(jnp.floor(split / h), 0.0, substeps - 1.0)  # the step holding the split
    a0 = a_of(t0, store) if a0 is None else a0

    def bound(i):
        return jnp.where(i <= j, i * h, jnp.where(i == j + 1.0, split, (i - 1.0) * h))

    def body(carry, i):
        y, a_start = carry
        i = i.astype(dt)
        s0, s1 = bound(i), bound(i + 1.0)
        hi = s1 - s0
        sm = s0 + 0.5 * hi
        after = i > j
        am, a1 = a_of(t0 + sm, store), a_of(t0 + s1, store)
        y = rk4_step_tv(
            f,
            y,
            hi,
            (a_start, u_of(after, s0)),
            (am, u_of(after, sm)),
            (a1, u_of(after, s1)),
            store,
        )
        return (y, a1), None

    (y, _), _ = lax.scan(body, (y0, a0), jnp.arange(substeps + 1))
    return y
