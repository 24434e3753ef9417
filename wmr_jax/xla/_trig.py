"""sin and cos for the hot path, as polynomials XLA vectorises on the CPU.

XLA's CPU ``sin``/``cos`` call a scalar routine for each element; the closed loop takes
6 sines and 4 cosines per RK4 substep (the heading in the kinematics at each stage, the
|sin| payload at each stage time). Here: Cody-Waite reduction by pi/2 in three parts with
the rounding carried as a tail, and the Cephes minimax polynomials on [-pi/4, pi/4]
(float32: the double set's first terms, degree 9/10; float64: degree 13/14), elementwise
code that XLA fuses and vectorises. Accuracy against float64 ``numpy``
(tests/test_trig.py): within 2 ulp of 1 for |x| <= 1e4 in float32 (0.8 ulp of the result
on [-4, 4]) and for |x| <= 1e6 in float64; inf and nan give nan, like ``jnp.sin``.
Derivatives are exact formulas (a ``custom_jvp``: d sin = cos dx).

Use it where the result is stored once (``_util.materialize``): XLA's fusion copies cheap
elementwise producers into every consumer, and the polynomial with them, so the
allocation, whose sin/cos of the heading feed ~15 values, keeps ``jnp.sin``. The costs
per element: docs/performance.md, "Measurements formerly in docstrings".
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

_TWO_OVER_PI = 2.0 / math.pi
# pi/2 = P1 + P2 + P3; P1 and P2 have few significant bits so that j * P1 and j * P2 are
# exact for the quadrant counts j of the documented range
_P32 = (1.5703125, 4.837512969970703125e-4, 7.54978995489188216e-8)
_P64 = (1.57079625129699707031e0, 7.54978941586159635335e-8, 5.39030252995776476554e-15)
_SIN64 = (
    -1.66666666666666307295e-1,
    8.33333333332211858878e-3,
    -1.98412698295895385996e-4,
    2.75573136213857245213e-6,
    -2.50507477628578072866e-8,
    1.58962301576546568060e-10,
)
_COS64 = (
    4.16666666666665929218e-2,
    -1.38888888888730564116e-3,
    2.48015872888517045348e-5,
    -2.75573141792967388112e-7,
    2.08757008419747316778e-9,
    -1.13585365213876817300e-11,
)


def _poly(z, coeffs):
    out = coeffs[-1]
    for c in coeffs[-2::-1]:
        out = c + z * out
    return out


def _sincos(x):
    wide = jnp.dtype(x.dtype) == jnp.float64
    p1, p2, p3 = _P64 if wide else _P32
    j = jnp.round(x * _TWO_OVER_PI)
    # x - j pi/2 as r + lo: j p1 and j p2 are exact, the roundings are carried in lo
    # (without lo, float32 lost up to 1.4 ulp where |r| ~ 0.5 and sin r just below it)
    a = x - j * p1
    b = j * p2
    r1 = a - b
    e1 = (a - r1) - b
    t = j * p3
    r = r1 - t
    lo = ((r1 - r) - t) + e1
    z = r * r
    n = 6 if wide else 4  # float32: the first 4 terms (the Cephes float set: 1.2 ulp)
    s = r + (lo + r * z * _poly(z, _SIN64[:n]))
    # cos = 1 - z/2 + z^2 P(z) - r lo, the rounding of 1 - z/2 carried (fdlibm's kernel)
    hz = 0.5 * z
    w = 1.0 - hz
    c = w + ((((1.0 - w) - hz) + z * z * _poly(z, _COS64[:n])) - r * lo)
    q = j - 4.0 * jnp.floor(0.25 * j)  # the quadrant, 0..3 (a float: no integer overflow)
    odd = (q == 1.0) | (q == 3.0)
    sin = jnp.where(odd, c, s)
    cos = jnp.where(odd, s, c)
    return jnp.where(q >= 2.0, -sin, sin), jnp.where((q == 1.0) | (q == 2.0), -cos, cos)


@jax.custom_jvp
def sincos(x):
    """(sin x, cos x) of a float array, one shared argument reduction (module docstring)."""
    return _sincos(x)


@sincos.defjvp
def _sincos_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    s, c = _sincos(x)
    return (s, c), (c * dx, -s * dx)


def sin(x):
    """sin x (``sincos``; XLA drops the unused cosine)."""
    return sincos(x)[0]


def wrap_angle(x):
    """x wrapped to [-pi, pi]: x - 2 pi round(x / 2 pi), the same angle as
    atan2(sin x, cos x) without three transcendentals (exact for |x| <= pi)."""
    return x - (2.0 * math.pi) * jnp.round(x * (0.5 / math.pi))
