"""The controller interface and the gains pytree.

A controller is a pair of pure functions (optax style):
    state = init(obs0)
    tau, state = step(state, obs, ref, gains)
called every t_d with zero-order hold in between. ``obs`` is what the robot measures,
``ref`` the reference sample (q^d, qd^d, qdd^d) at the same instant.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from wmr_jax._util import _fmt, as_float, by_name, float_dtype, is_concrete
from wmr_jax.xla._trig import wrap_angle


class Gains(NamedTuple):
    """Per-coordinate gains over (x_c, y_c, phi, theta_r, theta_l), each shape (5,).

    lam  Lambda of the sliding surface s = ed + Lambda e (20) [1/s]
    psi  switching gain: psi of SMC-TD (37), G of SMC (24), both at acceleration level
         (SMC's force-level gain is M_hat G) [m/s^2 or rad/s^2]
    eps  boundary-layer width of sat(s / eps) [m/s or rad/s]
    w    torque-allocation weights (docs/model.md §5) [-]
    """

    lam: jax.Array
    psi: jax.Array
    eps: jax.Array
    w: jax.Array


DEFAULT_W = (1.0, 1.0, 0.01, 0.01, 0.01)


def gains(lam=2.0, psi=0.5, eps=0.5, w=DEFAULT_W) -> Gains:
    """Build and validate gains; scalars broadcast to all five coordinates.

    Defaults follow the paper's simulation (Lambda = 2 everywhere); psi = eps = 0.5 and
    the allocation weights (1, 1, 0.01, 0.01, 0.01) are our choices (docs/model.md §5).
    """
    dt = float_dtype()
    out = []
    for name, v in (("lam", lam), ("psi", psi), ("eps", eps), ("w", w)):
        a = as_float(v, f"gains.{name}")
        if a.ndim == 0:
            # concrete: filled on the host (no eager program); traced: jnp
            a = jnp.asarray(np.full((5,), a, dt)) if is_concrete(a) else jnp.full((5,), a, dt)
        out.append(a)
    return validate_gains(Gains(*out))


def validate_gains(g: Gains) -> Gains:
    """Eager checks: shapes (..., 5), finite, lam > 0, eps > 0, psi >= 0, w >= 0."""
    for name in Gains._fields:
        v = getattr(g, name)
        if not hasattr(v, "shape") or v.ndim not in (1, 2) or v.shape[-1] != 5:
            raise ValueError(
                f"gains.{name} must have shape (5,) (or (batch, 5)), got "
                f"{getattr(v, 'shape', type(v).__name__)}"
            )
    if not all(is_concrete(getattr(g, f)) for f in Gains._fields):
        return g
    for name in Gains._fields:
        a = np.asarray(getattr(g, name), dtype=float)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"gains.{name} must be finite, got {_fmt(a)}")
        if name in ("lam", "eps") and np.any(a <= 0):
            raise ValueError(f"gains.{name} must be positive, got {_fmt(a)}")
        if name in ("psi", "w") and np.any(a < 0):
            raise ValueError(f"gains.{name} must be non-negative, got {_fmt(a)}")
    wa = np.asarray(g.w, dtype=float)
    if np.any(wa[..., 0] + wa[..., 1] <= 0):
        raise ValueError("gains.w: the x and y weights must not both be zero")
    return g


class Obs(NamedTuple):
    q: jax.Array  # (5,) measured coordinates
    qd: jax.Array  # (5,) measured velocities
    tau_prev: jax.Array  # (2,) torque applied over the last interval


class RefSample(NamedTuple):
    q: jax.Array
    qd: jax.Array
    qdd: jax.Array


class Controller(NamedTuple):
    name: str
    init: Callable[[Obs], Any]
    step: Callable[[Any, Obs, RefSample, Gains], tuple]


@dataclasses.dataclass(frozen=True)
class Saturation:
    """The saturation of the boundary layer, sat(s / eps) in (24) and (37) (docs/model.md §4).

    A small hashable object (usable in static configuration) that is called like a function.
    Built-ins: ``SMOOTH`` (tanh, differentiable, for tuning) and ``HARD`` (clip to [-1, 1],
    the paper's sat). Both have slope 1 at 0 and limits +-1.
    """

    name: str
    fn: Callable = dataclasses.field(repr=False)

    def __call__(self, x):
        return self.fn(x)


def _clip1(x):
    return jnp.clip(x, -1.0, 1.0)


SMOOTH = Saturation("smooth", jnp.tanh)
HARD = Saturation("hard", _clip1)
SATURATIONS = {"smooth": SMOOTH, "hard": HARD}


def saturation(kind) -> Saturation:
    """A ``Saturation`` from itself or its name 'smooth' | 'hard' (converted once, eagerly)."""
    return by_name(kind, SATURATIONS, Saturation, "sat")


def sat_fn(kind) -> Saturation:
    """Alias of ``saturation`` (the object is callable)."""
    return saturation(kind)


def sliding_target(obs: Obs, ref: RefSample, g: Gains, sat, switch_gain):
    """Desired acceleration a* = qdd^d - Lambda ed - k sat(s / eps), s = ed + Lambda e (20).

    e = q - q^d throughout (the paper's (29) silently flips this sign)."""
    e = obs.q - ref.q
    # wrap the heading error so a full turn is not an error
    e = e.at[2].set(wrap_angle(e[2]))
    ed = obs.qd - ref.qd
    s = ed + g.lam * e
    return ref.qdd - g.lam * ed - switch_gain * sat(s / g.eps), s
