"""Unmodelled effects: wheel friction, slip/skid events, torque limits, sensing.

Each is a small pytree; all are off at their defaults. Events use the smooth polynomial
bump 16 u^2 (1 - u)^2, u = (t - t0)/dur on [0, 1] (C^1, peak 1 at mid-event, no
transcendental functions on the hot path) so that the plant stays differentiable.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from wmr_jax._util import float_dtype
from wmr_jax.model.dynamics import Contact

N_EVENTS = 4  # fixed number of slip and skid event slots


class Friction(NamedTuple):
    """Wheel/gearbox friction torque tau_f = viscous * thd + coulomb * tanh(thd / omega_c)."""

    viscous: jax.Array  # (2,) N m s/rad, (right, left)
    coulomb: jax.Array  # (2,) N m
    omega_c: jax.Array  # () rad/s, smoothing of the Coulomb term

    @classmethod
    def off(cls):
        dt = float_dtype()
        return cls(jnp.zeros(2, dt), jnp.zeros(2, dt), jnp.asarray(0.05, dt))

    @classmethod
    def typical(cls):
        """A plausible geared drive: 0.5 N m s/rad viscous, 0.6 N m Coulomb at the wheel."""
        dt = float_dtype()
        return cls(jnp.full(2, 0.5, dt), jnp.full(2, 0.6, dt), jnp.asarray(0.05, dt))


def friction_torque(fr: Friction, eta):
    return fr.viscous * eta + fr.coulomb * jnp.tanh(eta / fr.omega_c)


class Slip(NamedTuple):
    """Longitudinal slip events: the effective rolling radius drops to r (1 - kappa bump).

    The wheel turns (and its encoder counts) while the robot moves less: the
    'positional information stays the same' seen in the paper's experiment.
    r_err is a constant relative wheel-radius error (right, left) of the true plant.
    """

    t0: jax.Array  # (N_EVENTS,) s
    dur: jax.Array  # (N_EVENTS,) s
    kappa_r: jax.Array  # (N_EVENTS,) slip ratio of the right wheel at the peak, in [0, 1)
    kappa_l: jax.Array  # (N_EVENTS,)
    r_err: jax.Array  # (2,)

    @classmethod
    def off(cls):
        dt = float_dtype()
        z = jnp.zeros(N_EVENTS, dt)
        return cls(z, jnp.ones(N_EVENTS, dt), z, z, jnp.zeros(2, dt))


class Skid(NamedTuple):
    """Lateral skid events: a lateral velocity of the reference point (peak v, m/s)."""

    t0: jax.Array  # (N_EVENTS,)
    dur: jax.Array  # (N_EVENTS,)
    v: jax.Array  # (N_EVENTS,) m/s

    @classmethod
    def off(cls):
        dt = float_dtype()
        z = jnp.zeros(N_EVENTS, dt)
        return cls(z, jnp.ones(N_EVENTS, dt), z)


class Sensing(NamedTuple):
    """Measurement model: q_meas = quantise(q + noise), qd_meas = qd + noise."""

    noise_q: jax.Array  # (5,) std of position noise [m, m, rad, rad, rad]
    noise_qd: jax.Array  # (5,) std of velocity noise
    quant_q: jax.Array  # (5,) quantisation step (0: none); encoders on the wheel angles

    @classmethod
    def ideal(cls):
        z = jnp.zeros(5, float_dtype())
        return cls(z, z, z)

    @classmethod
    def drishti(cls):
        """Incremental encoders, 500 lines x4 through 91:1 -> 2 pi / 182000 rad at the wheel;
        1 mm / 1 mrad pose noise, 0.01 rad/s wheel-rate noise."""
        dt = float_dtype()
        enc = 2.0 * jnp.pi / (500 * 4 * 91)
        return cls(
            jnp.asarray([1e-3, 1e-3, 1e-3, 0.0, 0.0], dt),
            jnp.asarray([2e-3, 2e-3, 2e-3, 1e-2, 1e-2], dt),
            jnp.asarray([0.0, 0.0, 0.0, enc, enc], dt),
        )


def measure(sn: Sensing, key, q, qd, k, noise: bool = True):
    """The controller's measurement at control step k: q, qd plus Gaussian noise (drawn
    from fold_in(key, k)) and q quantised by ``quant_q``. ``noise=False`` (a static flag:
    the sensing path is off) returns q, qd as they are, without PRNG work or
    quantisation: the same values for sensing whose noise_q, noise_qd and quant_q are
    all zero (``has_noise`` False)."""
    if not noise:
        return q, qd
    kq, kd = jax.random.split(jax.random.fold_in(key, k))
    q = q + sn.noise_q * jax.random.normal(kq, (5,), jnp.float32).astype(q.dtype)
    qd = qd + sn.noise_qd * jax.random.normal(kd, (5,), jnp.float32).astype(q.dtype)
    step = jnp.where(sn.quant_q > 0, sn.quant_q, 1.0)
    q = jnp.where(sn.quant_q > 0, jnp.round(q / step) * step, q)
    return q, qd


def has_noise(sn: Sensing) -> bool:
    """Whether concrete sensing values alter the measurement: any noise std or
    quantisation step non-zero (over a batch). False: ``measure(..., noise=False)``."""
    return bool(
        np.any(np.asarray(sn.noise_q) != 0)
        or np.any(np.asarray(sn.noise_qd) != 0)
        or np.any(np.asarray(sn.quant_q) != 0)
    )


def contact_at(r, slip: Slip, skid: Skid, t) -> Contact:
    """The wheel-ground contact at time t for true wheel radius r.

    One expression of the contact: ``contact_coefficients`` once, then ``contact_from``
    for each time (the closed loop keeps the coefficients for the whole run)."""
    return contact_from(contact_coefficients(r, slip, skid), t)


def random_slip(key, t_final: float, n: int = 3, kappa=(0.2, 0.6), dur=(0.3, 1.0)) -> Slip:
    """n random slip events on random wheels, kappa and duration uniform in the ranges."""
    if n > N_EVENTS:
        raise ValueError(f"slip: at most {N_EVENTS} events, got {n}")
    dt = float_dtype()
    k1, k2, k3, k4 = jax.random.split(key, 4)
    t0 = jax.random.uniform(k1, (n,), jnp.float32, 0.1 * t_final, 0.9 * t_final).astype(dt)
    d = jax.random.uniform(k2, (n,), jnp.float32, *dur).astype(dt)
    kap = jax.random.uniform(k3, (n,), jnp.float32, *kappa).astype(dt)
    right = jax.random.bernoulli(k4, jnp.float32(0.5), (n,))

    def pad(a, v):
        return jnp.concatenate([a, jnp.full(N_EVENTS - n, v, dt)])

    return Slip(
        pad(t0, 0.0),
        pad(d, 1.0),
        pad(jnp.where(right, kap, 0.0), 0.0),
        pad(jnp.where(right, 0.0, kap), 0.0),
        jnp.zeros(2, dt),
    )


class ContactCoeffs(NamedTuple):
    """The time-independent part of the contact (tuples of scalars; see payload.Coeffs
    for why)."""

    r_r: jax.Array
    r_l: jax.Array
    slip_t0: tuple
    slip_inv_dur: tuple
    kappa_r: tuple
    kappa_l: tuple
    skid_t0: tuple
    skid_inv_dur: tuple
    skid_v: tuple


def contact_coefficients(
    r, slip: Slip, skid: Skid, n_slip: int = N_EVENTS, n_skid: int = N_EVENTS
) -> ContactCoeffs:
    """The coefficients of the first ``n_slip`` slip and ``n_skid`` skid event slots
    (``Spec.slots``: the slots after them are off, and their terms, exact zeros, are left
    out of the hot path)."""

    def split(a, n):
        return tuple(a[i] for i in range(n))

    return ContactCoeffs(
        r * (1.0 + slip.r_err[0]),
        r * (1.0 + slip.r_err[1]),
        split(slip.t0, n_slip),
        split(1.0 / slip.dur, n_slip),
        split(slip.kappa_r, n_slip),
        split(slip.kappa_l, n_slip),
        split(skid.t0, n_skid),
        split(1.0 / skid.dur, n_skid),
        split(skid.v, n_skid),
    )


def contact_from(co: ContactCoeffs, t) -> Contact:
    """The contact at time t from ``contact_coefficients``: each event the polynomial
    bump 16 u^2 (1 - u)^2 of u = (t - t0) / dur on [0, 1] and its time derivative."""

    def bump(t0, inv):
        u = jnp.clip((t - t0) * inv, 0.0, 1.0)
        v = u * (1.0 - u)
        return 16.0 * v * v, 32.0 * v * (1.0 - 2.0 * u) * inv

    fr = fl = dfr = dfl = vs = dvs = 0.0
    for i in range(len(co.slip_t0)):
        b, db = bump(co.slip_t0[i], co.slip_inv_dur[i])
        fr, dfr = fr + co.kappa_r[i] * b, dfr + co.kappa_r[i] * db
        fl, dfl = fl + co.kappa_l[i] * b, dfl + co.kappa_l[i] * db
    for i in range(len(co.skid_t0)):
        b, db = bump(co.skid_t0[i], co.skid_inv_dur[i])
        vs, dvs = vs + co.skid_v[i] * b, dvs + co.skid_v[i] * db
    return Contact(
        a_r=co.r_r * (1.0 - fr),
        a_l=co.r_l * (1.0 - fl),
        a_r_dot=-co.r_r * dfr,
        a_l_dot=-co.r_l * dfl,
        v_sk=vs,
        v_sk_dot=dvs,
    )
