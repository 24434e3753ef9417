"""Unconstrained coordinates z for the gains: positive, bounded and well scaled.

Each tuned gain g in [lo, hi] is written as
    log g = log lo + (log hi - log lo) * sigmoid(z)
so every z in R^D is a valid set of gains (Lambda, psi, eps > 0 and inside the user's
bounds), the map is smooth (no projection, so L-BFGS line searches and CMA-ES see one
smooth landscape), and a unit step in z is a relative change of the gain whatever its
magnitude (Lambda ~ 1/s and eps ~ m/s live on the same scale in z).

Layout of z: lam[5], psi[5] (not for TDC, whose law has no switching term), eps[5], and,
when the allocation weights are tuned (off by default), w[2:5]: the weighted least-squares
allocation is invariant to a common scale of w, so w_x = w_y = 1 stay fixed and only the
phi and wheel-angle weights relative to them are free.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import wmr_jax
from wmr_jax import Gains

COORDS = ("x", "y", "phi", "th_r", "th_l")


class Bounds(NamedTuple):
    """(lo, hi) per gain kind, lo > 0; the same for all five coordinates."""

    lam: tuple = (0.05, 50.0)  # 1/s
    psi: tuple = (1e-3, 50.0)  # m/s^2 (rad/s^2)
    eps: tuple = (1e-3, 5.0)  # m/s (rad/s)
    w: tuple = (1e-4, 10.0)  # relative to w_x = w_y = 1

    def validate(self) -> "Bounds":
        """Checked bounds with plain-float (hashable) pairs."""
        out = {}
        for name in self._fields:
            v = getattr(self, name)
            try:
                if any(isinstance(x, bool) for x in v):
                    raise TypeError
                lo, hi = (float(x) for x in v)
            except (TypeError, ValueError):
                raise ValueError(f"bounds.{name} must be a (lo, hi) pair, got {v!r}") from None
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
                raise ValueError(f"bounds.{name} must satisfy 0 < lo < hi (finite), got {v!r}")
            out[name] = (lo, hi)
        return Bounds(**out)


def parse_bounds(spec: str | None, base: Bounds | None = None) -> Bounds:
    """'lam=0.1:20,eps=0.001:1' -> Bounds (unnamed kinds keep their defaults)."""
    b = (base or Bounds())._asdict()
    if spec:
        for item in spec.split(","):
            item = item.strip()
            if not item:
                continue
            name, sep, rng = item.partition("=")
            name = name.strip()
            if not sep or name not in b:
                raise ValueError(
                    f"--bounds: expected NAME=LO:HI with NAME in {', '.join(b)}, got {item!r}"
                )
            lo, sep, hi = rng.partition(":")
            try:
                b[name] = (float(lo), float(hi))
            except ValueError:
                raise ValueError(
                    f"--bounds: {name} range must be LO:HI numbers, got {rng!r}"
                ) from None
    return Bounds(**b).validate()


class Layout(NamedTuple):
    """The static part of a ``Parameterization`` (a leafless pytree node,
    ``register_static``: part of the compilation key)."""

    controller: str = "smctd"
    tune_w: bool = False
    bounds: Bounds = Bounds()


jax.tree_util.register_static(Layout)
_BOUNDS = Bounds()


class _Fields(NamedTuple):
    layout: Layout
    base: Gains


class Parameterization(_Fields):
    """Which gains are tuned, their bounds, and the fixed values of the rest.

    ``base`` supplies every gain that is not tuned (TDC's psi, and w unless ``tune_w``).
    A NamedTuple pytree: ``base`` is data, ``layout`` (controller, tune_w, bounds) static.
    Built as ``Parameterization(controller, tune_w, bounds, base)``."""

    __slots__ = ()

    def __new__(cls, controller="smctd", tune_w=False, bounds=_BOUNDS, base=None):
        if isinstance(controller, Layout):  # cls(layout, base): JAX rebuilding the pytree
            return super().__new__(cls, controller, tune_w)
        if not isinstance(controller, str):
            raise ValueError(f"controller must be a name, got {controller!r}")
        if controller not in wmr_jax.controllers.CONTROLLERS:
            raise ValueError(
                f"unknown controller {controller!r}; choose from "
                f"{sorted(wmr_jax.controllers.CONTROLLERS)}"
            )
        layout = Layout(controller, tune_w, Bounds(*bounds).validate())
        return super().__new__(cls, layout, wmr_jax.gains() if base is None else base)

    @property
    def controller(self) -> str:
        return self.layout.controller

    @property
    def tune_w(self) -> bool:
        return self.layout.tune_w

    @property
    def bounds(self) -> Bounds:
        return self.layout.bounds

    # -- layout
    @property
    def kinds(self) -> tuple:
        k = ("lam",) + (() if self.controller == "tdc" else ("psi",)) + ("eps",)
        return k + (("w",) if self.tune_w else ())

    def _slots(self):
        """(kind, coordinate index) for each entry of z."""
        out = []
        for k in self.kinds:
            idx = range(2, 5) if k == "w" else range(5)
            out += [(k, i) for i in idx]
        return out

    @property
    def dim(self) -> int:
        return len(self._slots())

    @property
    def names(self) -> list:
        return [f"{k}_{COORDS[i]}" for k, i in self._slots()]

    def _base(self) -> Gains:
        return self.base

    def _lohi(self):
        lo = np.array([math.log(getattr(self.bounds, k)[0]) for k, _ in self._slots()])
        hi = np.array([math.log(getattr(self.bounds, k)[1]) for k, _ in self._slots()])
        return lo, hi

    # -- maps
    def to_gains(self, z) -> Gains:
        """z (..., D) -> Gains with leaves (..., 5). Traceable; a concrete z runs one
        compiled program (eagerly, each of the ~15 operations compiles its own)."""
        if wmr_jax._util.is_concrete(z):
            return _to_gains(self, jnp.asarray(z))
        return self._to_gains(z)

    def _to_gains(self, z) -> Gains:
        z = jnp.asarray(z)
        lo, hi = self._lohi()
        lo, hi = jnp.asarray(lo, z.dtype), jnp.asarray(hi, z.dtype)
        g = jnp.exp(lo + (hi - lo) * jax.nn.sigmoid(z))
        base = self._base()
        out = {}
        j = 0
        for k in Gains._fields:
            b = jnp.broadcast_to(jnp.asarray(getattr(base, k), z.dtype), z.shape[:-1] + (5,))
            if k in self.kinds:
                idx = [2, 3, 4] if k == "w" else [0, 1, 2, 3, 4]
                b = b.at[..., jnp.asarray(idx)].set(g[..., j : j + len(idx)])
                j += len(idx)
            out[k] = b
        return Gains(**out)

    def from_gains(self, g: Gains, dtype=None) -> jax.Array:
        """Gains -> z (values are clipped just inside the bounds first)."""
        lo, hi = self._lohi()
        vals = []
        for k, i in self._slots():
            vals.append(float(np.asarray(getattr(g, k))[i]))
        lv = np.log(np.clip(np.array(vals), 1e-300, None))
        u = (lv - lo) / (hi - lo)
        u = np.clip(u, 1e-4, 1 - 1e-4)
        z = np.log(u) - np.log1p(-u)
        return jnp.asarray(z, dtype or wmr_jax._util.float_dtype())

    def uniform_z(self, lam, psi, eps) -> np.ndarray:
        """z for all-coordinates-equal lam, psi, eps (the hand-tuning grid); w from base."""
        base = self._base()
        g = Gains(jnp.full(5, lam), jnp.full(5, psi), jnp.full(5, eps), base.w)
        return np.asarray(self.from_gains(g))

    def sample_z(self, key, n: int) -> jax.Array:
        """n draws log-uniform inside the bounds (random search)."""
        u = jax.random.uniform(key, (n, self.dim), wmr_jax._util.float_dtype(), 1e-4, 1 - 1e-4)
        return jnp.log(u) - jnp.log1p(-u)


@jax.jit
def _to_gains(param: Parameterization, z) -> Gains:
    return param._to_gains(z)
