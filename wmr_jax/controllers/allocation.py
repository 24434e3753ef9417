"""Allocating the 5-vector control law onto the two wheel torques (docs/model.md §5).

With q' = S(q) eta, the nominal input-to-acceleration map is G(q) = S(q) H^-1 (5x2),
H = S^T M_hat S (S^T B = I). ``weighted`` solves min_tau sum_i w_i (G tau - a)_i^2 in
closed form (a 2x2 normal equation written out); ``literal`` takes rows 4-5 of
u = M_hat a, i.e. tau = Iw_hat a[3:5], which sees wheel-angle errors only.
"""
from __future__ import annotations

import jax.numpy as jnp

from ..dynamics import reduced_inertia
from ..params import RobotParams


def input_map(p: RobotParams, phi):
    """Columns (g1, g2) of G(q) = S(q) H^-1, each (5,)."""
    h11, h12, h22 = reduced_inertia(p)
    det = h11 * h22 - h12 * h12
    i11, i12, i22 = h22 / det, -h12 / det, h11 / det
    s, c = jnp.sin(phi), jnp.cos(phi)
    k = p.d / p.b
    S1 = jnp.stack([p.r * (0.5 * c - k * s), p.r * (0.5 * s + k * c), p.r / p.b + 0 * s, 1 + 0 * s, 0 * s])
    S2 = jnp.stack([p.r * (0.5 * c + k * s), p.r * (0.5 * s - k * c), -p.r / p.b + 0 * s, 0 * s, 1 + 0 * s])
    return S1 * i11 + S2 * i12, S1 * i12 + S2 * i22


def weighted(p: RobotParams, phi, a, w):
    """tau = argmin sum_i w_i ((G tau)_i - a_i)^2."""
    g1, g2 = input_map(p, phi)
    a11 = jnp.sum(w * g1 * g1)
    a12 = jnp.sum(w * g1 * g2)
    a22 = jnp.sum(w * g2 * g2)
    b1 = jnp.sum(w * g1 * a)
    b2 = jnp.sum(w * g2 * a)
    det = a11 * a22 - a12 * a12
    return jnp.stack([(a22 * b1 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det])


def literal(p: RobotParams, phi, a, w):
    """Rows 4-5 of u = M_hat a (block-diagonal M_hat of (9)): tau = Iw a_wheels."""
    del phi, w
    return p.Iw * a[3:5]


ALLOCATIONS = {"weighted": weighted, "literal": literal}


def get(name: str):
    if name not in ALLOCATIONS:
        raise ValueError(f"unknown allocation {name!r}; choose from {sorted(ALLOCATIONS)}")
    return ALLOCATIONS[name]
