"""Unconstrained coordinates z for the gains: positive, bounded and well scaled.

Each tuned gain g in [lo, hi] is written as
    log g = log lo + (log hi - log lo) * sigmoid(z)
so every z in R^D is a valid set of gains (Lambda, psi, eps > 0 and inside the user's
bounds), the map is smooth (no projection, so L-BFGS line searches and CMA-ES see one
smooth landscape), and a unit step in z is a relative change of the gain whatever its
magnitude (Lambda ~ 1/s and eps ~ m/s live on the same scale in z).

Layout of z: each tuned gain of the controller's declarations on its declared
coordinates, in declaration order; for SMC-TD lam[5], psi[5] (not for TDC, whose law has no
switching term), eps[5], and, when the allocation weights are tuned (off by default),
w[2:5]: the weighted least-squares allocation is invariant to a common scale of w, so
w_x = w_y = 1 stay fixed and only the phi and wheel-angle weights relative to them are free.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import wmr_jax

COORDS = ("x", "y", "phi", "th_r", "th_l")


def _declared_bounds() -> dict:
    """gain name -> its declared tuning bounds (the first built-in declaring it)."""
    out: dict = {}
    for c in wmr_jax.controllers.BUILTINS.values():
        for q in c.GAINS:
            out.setdefault(q.name, q.tune)
    return out


_DECLARED = _declared_bounds()


@dataclasses.dataclass(frozen=True, init=False)
class Bounds:
    """Tuning bounds (lo, hi), 0 < lo < hi, per gain name, overriding the controller's
    declared ones (``Quantity.tune``): ``Bounds(lam=(0.1, 20))``. Hashable (static);
    ``bounds.lam`` reads a bound (the declared one when not overridden)."""

    items: tuple  # ((name, (lo, hi)), ...), sorted by name

    def __init__(self, **ranges):
        out = {}
        for name, v in ranges.items():
            try:
                if any(isinstance(x, bool) for x in v):
                    raise TypeError
                lo, hi = (float(x) for x in v)
            except (TypeError, ValueError):
                raise ValueError(f"bounds.{name} must be a (lo, hi) pair, got {v!r}") from None
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
                raise ValueError(f"bounds.{name} must satisfy 0 < lo < hi (finite), got {v!r}")
            out[name] = (lo, hi)
        object.__setattr__(self, "items", tuple(sorted(out.items())))

    def __getattr__(self, name):
        if name.startswith("_") or name == "items":
            raise AttributeError(name)
        given = dict(self.items)
        if name in given:
            return given[name]
        if name in _DECLARED:
            return _DECLARED[name]
        raise AttributeError(f"no bounds for a gain {name!r}")

    def of(self, q) -> tuple:
        """The bounds of the declared gain ``q``: the override, else ``q.tune``."""
        return dict(self.items).get(q.name, q.tune)

    def validate(self) -> "Bounds":
        """The bounds themselves: they are checked when constructed."""
        return self

    def _asdict(self) -> dict:
        return dict(self.items)


def parse_bounds(spec: str | None, base: Bounds | None = None) -> Bounds:
    """'lam=0.1:20,eps=0.001:1' -> Bounds (unnamed gains keep their declared bounds)."""
    b = dict((base or Bounds()).items)
    if spec:
        for item in spec.split(","):
            item = item.strip()
            if not item:
                continue
            name, sep, rng = item.partition("=")
            name = name.strip()
            if not sep or name not in _DECLARED:
                raise ValueError(
                    f"--bounds: expected NAME=LO:HI with NAME a gain ({', '.join(_DECLARED)}), "
                    f"got {item!r}"
                )
            lo, sep, hi = rng.partition(":")
            try:
                b[name] = (float(lo), float(hi))
            except ValueError:
                raise ValueError(
                    f"--bounds: {name} range must be LO:HI numbers, got {rng!r}"
                ) from None
    return Bounds(**b)


class Layout(NamedTuple):
    """The static part of a ``Parameterization`` (a leafless pytree node,
    ``register_static``: part of the compilation key)."""

    controller: object = "smctd"  # the controller object
    tune_w: bool = False
    bounds: Bounds = Bounds()


jax.tree_util.register_static(Layout)
_BOUNDS = Bounds()


class _Fields(NamedTuple):
    layout: Layout
    base: object  # the controller's gains


class Parameterization(_Fields):
    """Which gains are tuned, their bounds, and the fixed values of the rest, from the
    controller's declarations: every gain with tuning bounds except those the controller
    keeps fixed (``Controller.FIXED``: TDC's psi; the allocation weights w unless
    ``tune_w``), on its declared coordinates.

    ``base`` supplies every gain that is not tuned. A NamedTuple pytree: ``base`` is data,
    ``layout`` (controller, tune_w, bounds) static. Built as
    ``Parameterization(controller, tune_w, bounds, base)``; ``controller`` a name or a
    ``Controller`` object."""

    __slots__ = ()

    def __new__(cls, controller="smctd", tune_w=False, bounds=_BOUNDS, base=None):
        if isinstance(controller, Layout):  # cls(layout, base): JAX rebuilding the pytree
            return super().__new__(cls, controller, tune_w)
        # the gains' layout does not depend on the saturation or allocation: one layout
        # (and one compiled map) for a controller however its problem evaluates it
        law = dataclasses.replace(
            wmr_jax.controllers.get(controller), sat="smooth", alloc="weighted"
        )
        if not isinstance(bounds, Bounds):
            bounds = Bounds(**dict(bounds))
        unknown = sorted(set(dict(bounds.items)) - {q.name for q in law.GAINS})
        if unknown:
            raise ValueError(
                f"bounds for {', '.join(unknown)}: {law.name} has no such gain; its gains "
                f"are {', '.join(q.name for q in law.GAINS)}"
            )
        layout = Layout(law, bool(tune_w), bounds)
        return super().__new__(cls, layout, law.gains() if base is None else law.validate(base))

    @property
    def law(self):
        """The controller object."""
        return self.layout.controller

    @property
    def controller(self) -> str:
        """The controller's name."""
        return self.law.name

    @property
    def tune_w(self) -> bool:
        """Whether the allocation weights are tuned too."""
        return self.layout.tune_w

    @property
    def bounds(self) -> Bounds:
        """The tuning bounds."""
        return self.layout.bounds

    # -- layout
    def _tuned(self) -> tuple:
        fixed = tuple(k for k in self.law.FIXED if not (k == "w" and self.tune_w))
        return tuple(q for q in self.law.GAINS if q.tune is not None and q.name not in fixed)

    @property
    def kinds(self) -> tuple:
        """The names of the tuned gains, in declaration order."""
        return tuple(q.name for q in self._tuned())

    def _slots(self):
        """(kind, coordinate index) for each entry of z."""
        return [(q.name, i) for q in self._tuned() for i in q.coords]

    @property
    def dim(self) -> int:
        """D: the number of entries of z."""
        return len(self._slots())

    @property
    def names(self) -> list:
        """The name of each entry of z, ``gain_coordinate`` (e.g. ``lam_x``)."""
        return [f"{k}_{COORDS[i]}" for k, i in self._slots()]

    @property
    def bounds_record(self) -> dict:
        """{gain: [lo, hi]} of the tuned gains (the run record)."""
        return {q.name: list(self.bounds.of(q)) for q in self._tuned()}

    def _base(self):
        return self.base

    def _lohi(self):
        b = {q.name: self.bounds.of(q) for q in self._tuned()}
        lo = np.array([math.log(b[k][0]) for k, _ in self._slots()])
        hi = np.array([math.log(b[k][1]) for k, _ in self._slots()])
        return lo, hi

    # -- maps
    def to_gains(self, z):
        """z (..., D) -> the controller's gains with leaves (..., 5). Traceable; a concrete
        z runs one compiled program (eagerly, each of the ~15 operations compiles its own)."""
        if wmr_jax._util.is_concrete(z):
            return _to_gains(self, jnp.asarray(z))
        return self._to_gains(z)

    def _to_gains(self, z):
        z = jnp.asarray(z)
        lo, hi = self._lohi()
        lo, hi = jnp.asarray(lo, z.dtype), jnp.asarray(hi, z.dtype)
        g = jnp.exp(lo + (hi - lo) * jax.nn.sigmoid(z))
        base = self._base()
        coords = {q.name: q.coords for q in self._tuned()}
        out = {}
        j = 0
        for k in self.law.Gains._fields:
            b = jnp.broadcast_to(jnp.asarray(getattr(base, k), z.dtype), z.shape[:-1] + (5,))
            if k in coords:
                idx = list(coords[k])
                b = b.at[..., jnp.asarray(idx)].set(g[..., j : j + len(idx)])
                j += len(idx)
            out[k] = b
        return self.law.Gains(**out)

    def from_gains(self, g, dtype=None) -> jax.Array:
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

    def uniform_z(self, *values, **named) -> np.ndarray:
        """z for gains equal on every tuned coordinate (the hand-tuning grid): values in
        the order of ``kinds`` (e.g. lam, psi, eps for SMC-TD), or by name; the rest from
        ``base``."""
        named = {**dict(zip(self.kinds, values, strict=False)), **named}
        base = self._base()
        g = base._replace(**{k: jnp.full(5, v) for k, v in named.items()})
        return np.asarray(self.from_gains(g))

    def sample_z(self, key, n: int) -> jax.Array:
        """n draws log-uniform inside the bounds (random search)."""
        u = jax.random.uniform(key, (n, self.dim), wmr_jax._util.float_dtype(), 1e-4, 1 - 1e-4)
        return jnp.log(u) - jnp.log1p(-u)


@jax.jit
def _to_gains(param: Parameterization, z):
    return param._to_gains(z)
