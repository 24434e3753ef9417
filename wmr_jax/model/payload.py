"""Payload profiles: how mass, COM and inertia change over time (a pytree).

A payload is a set of point masses carried on the body, each present during
[t_on, t_off), plus an optional |sin| mass profile (section IV of the paper).
Positions (px, py) are in the body frame relative to the axle midpoint (forward, left);
heights (pz) above the floor, for the support check only.

Time variation is quasi-static: the parameters change, the wheel rates (the generalized
velocities eta) are continuous across a change; momentum is not re-balanced.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from wmr_jax._util import float_dtype
from wmr_jax.model.params import RobotParams
from wmr_jax.xla import _trig

N_ITEMS = 8  # fixed number of payload slots so that scenarios stack into a batch


class Payload(NamedTuple):
    mass: jax.Array  # (N_ITEMS,) kg
    px: jax.Array  # (N_ITEMS,) m, ahead of the axle midpoint
    py: jax.Array  # (N_ITEMS,) m, left of the axle midpoint
    t_on: jax.Array  # (N_ITEMS,) s
    t_off: jax.Array  # (N_ITEMS,) s
    sin_amp: jax.Array  # () kg, amplitude of the |sin| profile
    sin_freq: jax.Array  # () Hz, m_p(t) = sin_amp |sin(2 pi sin_freq t)|
    sin_px: jax.Array  # () m
    sin_py: jax.Array  # () m
    # heights above the floor [m]: the planar dynamics never read them; the support check
    # does (tip-over: wmr_jax.model.support). None (a Payload built positionally without
    # them): the support check refuses the payload
    pz: jax.Array | None = None  # (N_ITEMS,)
    sin_pz: jax.Array | None = None  # ()


def none() -> Payload:
    """No payload at all."""
    z = jnp.zeros(N_ITEMS, float_dtype())
    s = jnp.zeros((), float_dtype())
    return Payload(z, z, z, z, z, s, s, s, s, z, s)


def sinusoid(
    amp: float = 10.0, freq: float = 0.05, px: float = -0.05, py: float = 0.0, pz: float = 0.0
) -> Payload:
    """Section IV: |sin| payload variation on top of the 35 kg nominal robot.

    The paper's Fig. 2 is missing from the text; we choose amplitude 10 kg (0 to 29 % of the
    nominal mass) and a |sin| period of 1/(2 freq) = 10 s, placed at the chassis COM
    (0.05 m behind the axle) so that mass and inertia change but the COM barely moves;
    ``pz`` its height above the floor [m] (the support check only; 0: on the floor).
    """
    dt = float_dtype()
    return none()._replace(
        sin_amp=jnp.asarray(amp, dt),
        sin_freq=jnp.asarray(freq, dt),
        sin_px=jnp.asarray(px, dt),
        sin_py=jnp.asarray(py, dt),
        sin_pz=jnp.asarray(pz, dt),
    )


def items(mass, px, py, t_on, t_off, pz=0.0) -> Payload:
    """Point masses present during [t_on, t_off), at heights ``pz`` above the floor [m]
    (the support check only; a scalar for all); pads to N_ITEMS slots."""
    dt = float_dtype()
    arrs = [jnp.asarray(a, dt).reshape(-1) for a in (mass, px, py, t_on, t_off)]
    n = arrs[0].shape[0]
    if n > N_ITEMS:
        raise ValueError(f"payload: at most {N_ITEMS} items, got {n}")
    if any(a.shape[0] != n for a in arrs):
        raise ValueError("payload: mass, px, py, t_on, t_off must have the same length")

    def pad(a):
        return jnp.concatenate([a, jnp.zeros(N_ITEMS - n, dt)])

    z = jnp.broadcast_to(jnp.asarray(pz, dt).reshape(-1), (n,))
    return none()._replace(
        mass=pad(arrs[0]), px=pad(arrs[1]), py=pad(arrs[2]), t_on=pad(arrs[3]), t_off=pad(arrs[4]),
        pz=pad(z),
    )  # fmt: skip


def experiment(
    key, t_final: float = 50.0, n_steps: int = 6, lrf_mass: float = 6.0, step_mass: float = 3.0
) -> Payload:
    """Section V: a 6 kg laser range finder plus 3 kg added/removed at random places/times.

    The LRF sits 0.15 m ahead of the axle. ``n_steps`` 3 kg masses are each put on at a
    random time at a random place on the deck (px in [-0.30, 0.20] m, py in [-0.15, 0.15]
    m) and taken off again 2-10 s later.
    """
    k1, k2, k3, k4 = jax.random.split(key, 4)
    dt = float_dtype()
    n = n_steps
    t_on = jax.random.uniform(k1, (n,), jnp.float32, 0.05 * t_final, 0.85 * t_final).astype(dt)
    hold = jax.random.uniform(k2, (n,), jnp.float32, 2.0, 10.0).astype(dt)
    px = jax.random.uniform(k3, (n,), jnp.float32, -0.30, 0.20).astype(dt)
    py = jax.random.uniform(k4, (n,), jnp.float32, -0.15, 0.15).astype(dt)
    mass = jnp.concatenate([jnp.asarray([lrf_mass], dt), jnp.full((n,), step_mass, dt)])
    return items(
        mass,
        jnp.concatenate([jnp.asarray([0.15], dt), px]),
        jnp.concatenate([jnp.zeros(1, dt), py]),
        jnp.concatenate([jnp.zeros(1, dt), t_on]),
        jnp.concatenate([jnp.full((1,), jnp.inf, dt), t_on + hold]),
    )


def total_mass(pl: Payload, t):
    """The payload's mass present at time t [kg]."""
    co = _coefficients(0.0, pl, N_ITEMS)
    return _sums(co, t, sin_mass(co, t))[0]


def apply(p: RobotParams, pl: Payload, t) -> RobotParams:
    """Robot parameters with the payload present at time t (point masses, parallel axis).

    One expression of the payload: ``coefficients`` once, then ``at`` for each time
    (the closed loop keeps the coefficients for the whole run)."""
    return at(p, coefficients(p, pl), t)


class Coeffs(NamedTuple):
    """The time-independent part of the payload: each item's contribution to (m, K, I,
    K_y), as tuples of scalars so that under vmap every entry is a batch vector.

    The closed loop evaluates the payload at every RK4 stage time, so it computes these
    once per run (``coefficients``) and the time-dependent part with ``at``."""

    t_on: tuple
    t_off: tuple
    dm: tuple  # mass
    dK: tuple  # -mass * gx   (gx = px - d)
    dI: tuple  # mass * (gx^2 + gy^2)
    dKy: tuple  # -mass * gy
    sin_amp: jax.Array
    sin_w: jax.Array  # 2 pi sin_freq
    sin_dK: jax.Array  # per kg of |sin| mass
    sin_dI: jax.Array
    sin_dKy: jax.Array


def coefficients(p: RobotParams, pl: Payload, n: int = N_ITEMS) -> Coeffs:
    """The coefficients of the first ``n`` item slots (``Spec.slots``: the slots after
    them hold no mass, and their terms, exact zeros, are left out of the hot path)."""
    return _coefficients(p.d, pl, n)


def _coefficients(d, pl: Payload, n: int) -> Coeffs:
    gx, gy = pl.px - d, pl.py
    sgx, sgy = pl.sin_px - d, pl.sin_py

    def split(a):
        return tuple(a[i] for i in range(n))

    return Coeffs(
        split(pl.t_on),
        split(pl.t_off),
        split(pl.mass),
        split(-pl.mass * gx),
        split(pl.mass * (gx * gx + gy * gy)),
        split(-pl.mass * gy),
        pl.sin_amp,
        2.0 * jnp.pi * pl.sin_freq,
        -sgx,
        sgx * sgx + sgy * sgy,
        -sgy,
    )


def sin_mass(co: Coeffs, t):
    """The |sin| profile's mass at time t."""
    return co.sin_amp * jnp.abs(_trig.sin(co.sin_w * t))


def at(p: RobotParams, co: Coeffs, t, m_sin=None) -> RobotParams:
    """Robot parameters with the payload of ``co`` present at time t.

    ``m_sin``: ``sin_mass(co, t)`` when the caller has it (the closed loop computes it
    once, as it is read by four fields)."""
    m_sin = sin_mass(co, t) if m_sin is None else m_sin
    dm, dK, dI, dKy = _sums(co, t, m_sin)
    m, K, I, Ky = p.m + dm, p.K + dK, p.I + dI, p.K_y + dKy
    return jax.tree_util.tree_unflatten(
        jax.tree_util.tree_structure(p), [m, K, I, p.Iw, p.d, p.b, p.r, Ky]
    )


def _sums(co: Coeffs, t, m_sin):
    """The payload's (m, K, I, K_y) contributions at time t, elementwise sums over the
    item slots (no minor-axis reductions)."""
    m, K, I, Ky = m_sin, m_sin * co.sin_dK, m_sin * co.sin_dI, m_sin * co.sin_dKy
    for i in range(len(co.dm)):
        on = (t >= co.t_on[i]) & (t < co.t_off[i])
        m = m + jnp.where(on, co.dm[i], 0.0)
        K = K + jnp.where(on, co.dK[i], 0.0)
        I = I + jnp.where(on, co.dI[i], 0.0)
        Ky = Ky + jnp.where(on, co.dKy[i], 0.0)
    return m, K, I, Ky
