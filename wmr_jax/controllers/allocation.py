"""Allocating the 5-vector control law onto the two wheel torques (docs/model.md §5).

With q' = S(q) eta, the nominal input-to-acceleration map is G(q) = S(q) H^-1 (5x2),
H = S^T M_hat S (S^T B = I). ``WEIGHTED`` solves min_tau sum_i w_i (G tau - a)_i^2 in
closed form (a 2x2 normal equation written out); ``LITERAL`` takes rows 4-5 of
u = M_hat a, i.e. tau = Iw_hat a[3:5], which sees wheel-angle errors only.

An ``Allocation`` is a small hashable object (static configuration); the string names
'weighted' and 'literal' are accepted at the public API and converted once by ``get``.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax.numpy as jnp

from wmr_jax._util import by_name
from wmr_jax.model.dynamics import Contact, qddot, reduced_inertia, wheel_accel
from wmr_jax.model.params import RobotParams


def _rows(p: RobotParams, phi):
    """S(q)'s two columns as tuples of 5 values (the constant rows as Python numbers) and
    the entries (i11, i12, i22) of H^-1: the pieces of G(q) = S(q) H^-1."""
    h11, h12, h22 = reduced_inertia(p)
    det = h11 * h22 - h12 * h12
    s, c = jnp.sin(phi), jnp.cos(phi)
    k = p.d / p.b
    S1 = (p.r * (0.5 * c - k * s), p.r * (0.5 * s + k * c), p.r / p.b, 1.0, 0.0)
    S2 = (p.r * (0.5 * c + k * s), p.r * (0.5 * s - k * c), -p.r / p.b, 0.0, 1.0)
    return S1, S2, (h22 / det, -h12 / det, h11 / det)


def input_map(p: RobotParams, phi):
    """Columns (g1, g2) of G(q) = S(q) H^-1, each (5,) (each (5, n) for n headings)."""
    S1, S2, (i11, i12, i22) = _rows(p, phi)
    z = 0.0 * S1[0]  # the constant rows take phi's shape (and a non-finite heading)
    S1, S2 = (jnp.stack([x + z for x in S]) for S in (S1, S2))
    return S1 * i11 + S2 * i12, S1 * i12 + S2 * i22


def _columns(p: RobotParams, phi):
    """``input_map``'s columns as tuples of 5 values: under vmap each is a batch vector,
    so the 2x2 normal equation of ``weighted`` is elementwise code, not a stacked
    (batch, 5) array transposed and reduced over its short
    axis (docs/performance_log.md#per-kernel-profiles-2026-12-15)."""
    S1, S2, (i11, i12, i22) = _rows(p, phi)
    g1 = tuple(u * i11 + v * i12 for u, v in zip(S1, S2, strict=True))
    g2 = tuple(u * i12 + v * i22 for u, v in zip(S1, S2, strict=True))
    return g1, g2


def weighted(p: RobotParams, phi, a, w):
    """tau = argmin sum_i w_i ((G tau)_i - a_i)^2 = (G^T W G)^-1 G^T W a."""
    g1, g2 = _columns(p, phi)
    wi, ai = [w[i] for i in range(5)], [a[i] for i in range(5)]

    def dot(u, v):  # sum_i w_i u_i v_i, left to right
        out = wi[0] * u[0] * v[0]
        for i in range(1, 5):
            out = out + wi[i] * u[i] * v[i]
        return out

    a11, a12, a22 = dot(g1, g1), dot(g1, g2), dot(g2, g2)
    b1, b2 = dot(g1, ai), dot(g2, ai)
    det = a11 * a22 - a12 * a12
    return jnp.stack([(a22 * b1 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det])


def literal(p: RobotParams, phi, a, w):
    """Rows 4-5 of u = M_hat a (block-diagonal M_hat of (9)): tau = Iw a_wheels."""
    del phi, w
    return p.Iw * a[3:5]


def reduced_drift(p: RobotParams, q, qd):
    """f_hat of (15) for the reduced nominal model: qdd at zero torque, measured wheel rates."""
    eta = qd[3:5]
    c = Contact.ideal(p.r)
    etad0 = wheel_accel(p, c, eta, jnp.zeros_like(eta))
    return qddot(p, c, q, eta, etad0)


def no_drift(p: RobotParams, q, qd):
    """The wheel rows of M_hat^-1 V_hat for the block-diagonal M_hat of (9) are zero."""
    del p, qd
    return jnp.zeros_like(q)


def _h_reduced(p: RobotParams):
    h11, h12, h22 = reduced_inertia(p)
    return jnp.array([[h11, h12], [h12, h22]])


def _h_literal(p: RobotParams):
    z = jnp.zeros_like(p.Iw)
    return jnp.array([[p.Iw, z], [z, p.Iw]])


def _g_tau_reduced(p: RobotParams, phi, tau):
    g1, g2 = input_map(p, phi)
    return g1 * tau[..., :1] + g2 * tau[..., 1:]


def _g_tau_literal(p: RobotParams, phi, tau):
    z = jnp.zeros(tau.shape[:-1] + (3,), tau.dtype)
    return jnp.concatenate([z, tau / p.Iw], axis=-1)


@dataclasses.dataclass(frozen=True)
class Allocation:
    """How a 5-vector acceleration target becomes two wheel torques, with its nominal model.

    solve(p, phi, a, w) -> tau (2,)    the allocation of the target a (5,)
    drift(p, q, qd) -> (5,)           the nominal zero-torque acceleration f_hat (SMC, (24))
    h_hat(p) -> (2, 2)                the nominal wheel-space inertia it implies
    g_tau(p, phi, tau) -> (..., 5)    the nominal acceleration G tau produced by tau
    """

    name: str
    solve: Callable = dataclasses.field(repr=False)
    drift: Callable = dataclasses.field(repr=False)
    h_hat: Callable = dataclasses.field(repr=False)
    g_tau: Callable = dataclasses.field(repr=False)

    def apply(self, p: RobotParams, phi, a, w):
        """tau for the acceleration target ``a`` (5,) with weights ``w`` (5,)."""
        return self.solve(p, phi, a, w)

    __call__ = apply


WEIGHTED = Allocation("weighted", weighted, reduced_drift, _h_reduced, _g_tau_reduced)
LITERAL = Allocation("literal", literal, no_drift, _h_literal, _g_tau_literal)
ALLOCATIONS = {"weighted": WEIGHTED, "literal": LITERAL}


def get(name) -> Allocation:
    """An ``Allocation`` from itself or its name 'weighted' | 'literal'."""
    return by_name(name, ALLOCATIONS, Allocation, "allocation")
