"""Dynamics of eq. (9) with constraints (6)-(8), in two independent formulations.

1. Matrix (constrained Lagrangian) form, as in the paper:
       M(q) qdd + V(q, qd) = B tau - A(q)^T lam,   A(q) qd = a(t)
   solved as a KKT system for (qdd, lam). Used as the reference and for the multipliers.
2. Reduced form used for integration: qd = S(q) eta + n(q) v_skid with eta = (thd_r, thd_l),
   A S = 0. Projecting (9) on S removes lam (S^T A^T = 0). Written out in the body frame
   about the axle midpoint Q, it needs no matrix algebra and no trigonometry:
       F_f = m vd + K_y wd - m x_G w^2 - m w v_sk          (forward force)
       N_Q = J wd + K_y vd + m x_G (w v + vd_sk) - K_y w v_sk   (yaw moment about Q)
       (a_i / 2) F_f +- (a_i / b) N_Q + Iw thdd_i = tau_i - tau_f,i     i = r, l
   with v = (a_r thd_r + a_l thd_l)/2, w = (a_r thd_r - a_l thd_l)/b, J = I + m d^2 - 2 K d
   and m x_G = m d - K. a_r, a_l are the effective rolling radii (r without slip).

Corrections to the printed paper (docs/model.md): (5) uses lam_3 (not lam_2) for the
left wheel; A(q) has rows (6) (-s, c, -d, 0, 0), (7) (-c, -s, -b/2, r, 0),
(8) (-c, -s, b/2, 0, r); the multipliers are computed from the constrained system, never
from (10)-(12).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from wmr_jax.model.params import RobotParams
from wmr_jax.xla._trig import sincos


class Contact(NamedTuple):
    """Wheel-ground contact at one instant; the ideal contact is ``Contact.ideal(r)``.

    a_r, a_l        effective rolling radii [m] (r when there is no slip)
    a_r_dot, a_l_dot their time derivatives [m/s]
    v_sk, v_sk_dot  lateral skid velocity of the reference point [m/s] and its rate [m/s^2]
    """

    a_r: jax.Array
    a_l: jax.Array
    a_r_dot: jax.Array
    a_l_dot: jax.Array
    v_sk: jax.Array
    v_sk_dot: jax.Array

    @classmethod
    def ideal(cls, r):
        z = jnp.zeros_like(r)
        return cls(r, r, z, z, z, z)


# ----------------------------------------------------------------------------------------
# Reduced, body-frame form (the integrator's right-hand side)
# ----------------------------------------------------------------------------------------
def body_velocity(p: RobotParams, c: Contact, eta):
    """(v, w): forward speed of the axle midpoint and yaw rate, from wheel rates (13)."""
    v = 0.5 * (c.a_r * eta[0] + c.a_l * eta[1])
    w = (c.a_r * eta[0] - c.a_l * eta[1]) / p.b
    return v, w


class Reduced(NamedTuple):
    """The state-independent coefficients of the reduced dynamics at one instant.

    They depend on the parameters and the contact only (on time, not on the state), so
    the integrator can evaluate them once per RK4 stage time instead of in every
    right-hand side. With eta = (thd_r, thd_l):
        v = al . eta, w = be . eta,  v0 = ald . eta, w0 = bed . eta  (the vd, wd parts
        not multiplied by etad), and Hinv = H^-1 = (S^T M S)^-1 as (i11, i12, i22).
    """

    al_r: jax.Array
    al_l: jax.Array
    be_r: jax.Array
    be_l: jax.Array
    ald_r: jax.Array
    ald_l: jax.Array
    bed_r: jax.Array
    bed_l: jax.Array
    m: jax.Array
    mx: jax.Array
    K_y: jax.Array
    J: jax.Array
    d: jax.Array
    v_sk: jax.Array
    v_sk_dot: jax.Array
    i11: jax.Array
    i12: jax.Array
    i22: jax.Array


def reduced(p: RobotParams, c: Contact) -> Reduced:
    inv_b = 1.0 / p.b
    al_r, al_l = 0.5 * c.a_r, 0.5 * c.a_l
    be_r, be_l = c.a_r * inv_b, -c.a_l * inv_b
    J, Ky = p.J, p.K_y
    # H_ij = m al_i al_j + Ky (al_i be_j + be_i al_j) + J be_i be_j + Iw delta_ij
    h11 = p.m * al_r * al_r + 2.0 * Ky * al_r * be_r + J * be_r * be_r + p.Iw
    h22 = p.m * al_l * al_l + 2.0 * Ky * al_l * be_l + J * be_l * be_l + p.Iw
    h12 = p.m * al_r * al_l + Ky * (al_r * be_l + be_r * al_l) + J * be_r * be_l
    inv_det = 1.0 / (h11 * h22 - h12 * h12)
    return Reduced(
        al_r,
        al_l,
        be_r,
        be_l,
        0.5 * c.a_r_dot,
        0.5 * c.a_l_dot,
        c.a_r_dot * inv_b,
        -c.a_l_dot * inv_b,
        p.m,
        p.mx,
        Ky,
        J,
        p.d,
        c.v_sk,
        c.v_sk_dot,
        h22 * inv_det,
        -h12 * inv_det,
        h11 * inv_det,
    )


def qdot(p: RobotParams, c: Contact, q, eta):
    """qd = S(q) eta + n(q) v_sk: generalized velocity satisfying A(q) qd = a exactly."""
    return jnp.stack(reduced_qdot(reduced(p, c), q, eta))


def reduced_qdot(R: Reduced, q, eta, heading=None):
    """``qdot`` from the coefficients ``reduced(p, c)`` (a tuple of five components).

    With q, eta tuples of scalars, every component is a contiguous batch vector under
    vmap: the form the integrator's hot path wants (no stack, no strided slices).
    ``heading``: (sin, cos) of q[2] when the caller has them."""
    v = R.al_r * eta[0] + R.al_l * eta[1]
    w = R.be_r * eta[0] + R.be_l * eta[1]
    s, co = sincos(q[2]) if heading is None else heading
    lat = R.d * w + R.v_sk
    return (v * co - lat * s, v * s + lat * co, w, eta[0], eta[1])


def wheel_accel(p: RobotParams, c: Contact, eta, tau_net):
    """eta_dot = (thdd_r, thdd_l) of the reduced dynamics; tau_net = tau - friction (2,).

    Independent of (x, y, phi): the robot's dynamics are invariant under planar motions.
    """
    return jnp.stack(reduced_wheel_accel(reduced(p, c), eta, tau_net))


def reduced_wheel_accel(R: Reduced, eta, tau_net):
    """``wheel_accel`` from the coefficients ``reduced(p, c)``: etad = H^-1 (tau_net - S^T
    (M c + V)), written out in the body frame (module docstring)."""
    v = R.al_r * eta[0] + R.al_l * eta[1]
    w = R.be_r * eta[0] + R.be_l * eta[1]
    # vd = al . etad + v0,  wd = be . etad + w0
    v0 = R.ald_r * eta[0] + R.ald_l * eta[1]
    w0 = R.bed_r * eta[0] + R.bed_l * eta[1]
    f0 = -R.mx * w * w - R.m * w * R.v_sk
    n0 = R.mx * (w * v + R.v_sk_dot) - R.K_y * w * R.v_sk
    Ff0 = R.m * v0 + R.K_y * w0 + f0
    Nq0 = R.J * w0 + R.K_y * v0 + n0
    r1 = tau_net[0] - R.al_r * Ff0 - R.be_r * Nq0
    r2 = tau_net[1] - R.al_l * Ff0 - R.be_l * Nq0
    return (R.i11 * r1 + R.i12 * r2, R.i12 * r1 + R.i22 * r2)


def reduced_inertia(p: RobotParams, a_r=None, a_l=None):
    """H = S^T M S (2x2, configuration independent) as (h11, h12, h22)."""
    a_r = p.r if a_r is None else a_r
    a_l = p.r if a_l is None else a_l
    al_r, al_l, be_r, be_l = 0.5 * a_r, 0.5 * a_l, a_r / p.b, -a_l / p.b
    h11 = p.m * al_r**2 + 2.0 * p.K_y * al_r * be_r + p.J * be_r**2 + p.Iw
    h22 = p.m * al_l**2 + 2.0 * p.K_y * al_l * be_l + p.J * be_l**2 + p.Iw
    h12 = p.m * al_r * al_l + p.K_y * (al_r * be_l + be_r * al_l) + p.J * be_r * be_l
    return h11, h12, h22


def wheel_bias(p: RobotParams, eta):
    """Velocity-product term h(eta) with H etad + h = tau_net (ideal contact)."""
    zero = jnp.zeros_like(eta[0])
    etad0 = wheel_accel(p, Contact.ideal(p.r), eta, jnp.stack([zero, zero]))
    h11, h12, h22 = reduced_inertia(p)
    return -jnp.stack([h11 * etad0[0] + h12 * etad0[1], h12 * etad0[0] + h22 * etad0[1]])


def qddot(p: RobotParams, c: Contact, q, eta, etad):
    """qdd = d/dt [S(q,t) eta + n v_sk], written out (used for the reduced-form qdd)."""
    v, w = body_velocity(p, c, eta)
    vd = 0.5 * (c.a_r * etad[0] + c.a_l * etad[1]) + 0.5 * (c.a_r_dot * eta[0] + c.a_l_dot * eta[1])
    wd = (c.a_r * etad[0] - c.a_l * etad[1] + c.a_r_dot * eta[0] - c.a_l_dot * eta[1]) / p.b
    s, co = jnp.sin(q[2]), jnp.cos(q[2])
    lat = p.d * w + c.v_sk
    latd = p.d * wd + c.v_sk_dot
    # body-frame acceleration of P: (vd - w lat, latd + w v), rotated to the world frame
    af, al = vd - w * lat, latd + w * v
    return jnp.stack([af * co - al * s, af * s + al * co, wd, etad[0], etad[1]])


# ----------------------------------------------------------------------------------------
# Matrix form of eq. (9) (reference formulation; multipliers)
# ----------------------------------------------------------------------------------------
def mass_matrix(p: RobotParams, q):
    """M(q) of eq. (9) (with the K_y generalisation; K_y = 0 gives the printed matrix)."""
    s, c = jnp.sin(q[2]), jnp.cos(q[2])
    m13 = p.K * s + p.K_y * c
    m23 = -p.K * c + p.K_y * s
    z = jnp.zeros_like(s)
    m = p.m + z
    return jnp.array(
        [
            [m, z, m13, z, z],
            [z, m, m23, z, z],
            [m13, m23, p.I + z, z, z],
            [z, z, z, p.Iw + z, z],
            [z, z, z, z, p.Iw + z],
        ]
    )


def coriolis(p: RobotParams, q, qd):
    """V(q, qd) of eq. (9)."""
    s, c = jnp.sin(q[2]), jnp.cos(q[2])
    w2 = qd[2] ** 2
    z = jnp.zeros_like(s)
    return jnp.stack([w2 * (p.K * c - p.K_y * s), w2 * (p.K * s + p.K_y * c), z, z, z])


def input_matrix(dtype=None):
    """B of eq. (9): the wheel torques act on theta_r, theta_l."""
    return jnp.array([[0, 0], [0, 0], [0, 0], [1, 0], [0, 1]], dtype=dtype)


def constraint_matrix(p: RobotParams, q, a_r=None, a_l=None):
    """A(q) of constraints (6)-(8), corrected rows (docs/model.md)."""
    a_r = p.r if a_r is None else a_r
    a_l = p.r if a_l is None else a_l
    s, c = jnp.sin(q[2]), jnp.cos(q[2])
    z = jnp.zeros_like(s)
    hb = 0.5 * p.b + z
    return jnp.array(
        [
            [-s, c, -p.d + z, z, z],
            [-c, -s, -hb, a_r + z, z],
            [-c, -s, hb, z, a_l + z],
        ]
    )


def null_space(p: RobotParams, q, a_r=None, a_l=None):
    """S(q) (5x2) with A(q) S(q) = 0 and rows 4-5 equal to the identity."""
    a_r = p.r if a_r is None else a_r
    a_l = p.r if a_l is None else a_l
    s, c = jnp.sin(q[2]), jnp.cos(q[2])
    z = jnp.zeros_like(s)
    o = z + 1.0
    return jnp.array(
        [
            [0.5 * a_r * c - p.d * a_r / p.b * s, 0.5 * a_l * c + p.d * a_l / p.b * s],
            [0.5 * a_r * s + p.d * a_r / p.b * c, 0.5 * a_l * s - p.d * a_l / p.b * c],
            [a_r / p.b + z, -a_l / p.b + z],
            [o, z],
            [z, o],
        ]
    )


def constrained_accel(p: RobotParams, q, qd, tau_net, contact: Contact | None = None):
    """Solve eq. (9) with A qdd + Adot qd = da/dt as a KKT system: returns (qdd, lam).

    lam = (A M^-1 A^T)^-1 (A M^-1 (B tau - V) + Adot qd - adot)  (the same solution).
    Uses dense linear algebra: a reference, not the integrator's hot path.
    """
    if contact is None:
        contact = Contact.ideal(p.r)
    M = mass_matrix(p, q)
    V = coriolis(p, q, qd)
    B = input_matrix(M.dtype)

    def A_of(phi, ar, al):
        return constraint_matrix(p, q.at[2].set(phi), ar, al)

    A, Adot = jax.jvp(
        A_of, (q[2], contact.a_r, contact.a_l), (qd[2], contact.a_r_dot, contact.a_l_dot)
    )
    adot = jnp.stack([contact.v_sk_dot, jnp.zeros_like(q[2]), jnp.zeros_like(q[2])])
    n = 5
    kkt = jnp.zeros((8, 8), M.dtype).at[:n, :n].set(M).at[:n, n:].set(A.T).at[n:, :n].set(A)
    rhs = jnp.concatenate([B @ tau_net - V, adot - Adot @ qd])
    sol = jnp.linalg.solve(kkt, rhs)
    return sol[:n], sol[n:]


def reduced_accel_matrix(p: RobotParams, q, eta, tau_net, contact: Contact | None = None):
    """Reduced form from the matrices: S^T M S etad = S^T (B tau - V - M c), c = dS/dt eta.

    A second implementation of ``wheel_accel`` (used by the tests)."""
    if contact is None:
        contact = Contact.ideal(p.r)

    def vel(phi, ar, al, vsk):
        S = null_space(p, q.at[2].set(phi), ar, al)
        n = jnp.stack([-jnp.sin(phi), jnp.cos(phi), 0.0 * phi, 0.0 * phi, 0.0 * phi])
        return S @ eta + n * vsk

    qd = vel(q[2], contact.a_r, contact.a_l, contact.v_sk)
    _, cvec = jax.jvp(
        vel,
        (q[2], contact.a_r, contact.a_l, contact.v_sk),
        (qd[2], contact.a_r_dot, contact.a_l_dot, contact.v_sk_dot),
    )
    S = null_space(p, q, contact.a_r, contact.a_l)
    M = mass_matrix(p, q)
    H = S.T @ M @ S
    rhs = S.T @ (input_matrix(M.dtype) @ tau_net - coriolis(p, q, qd) - M @ cvec)
    return jnp.linalg.solve(H, rhs)


def kinetic_energy(p: RobotParams, q, qd):
    """T = 1/2 qd^T M(q) qd."""
    return 0.5 * qd @ (mass_matrix(p, q) @ qd)
