"""The controller interface and the gains pytree.

A controller is a pair of pure functions (optax style):
    state = init(obs0)
    tau, state = step(state, obs, ref, gains)
called every t_d with zero-order hold in between. ``obs`` is what the robot measures,
``ref`` the reference sample (q^d, qd^d, qdd^d) at the same instant.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from wmr_jax._util import _fmt, as_float, by_name, float_dtype, is_concrete
from wmr_jax.model.quantity import CONSTRAINTS, Quantity
from wmr_jax.xla._trig import wrap_angle


class Gains(NamedTuple):
    """Per-coordinate gains over (x_c, y_c, phi, theta_r, theta_l), each shape (5,).

    Attributes:
        lam: Lambda of the sliding surface s = ed + Lambda e (20) [1/s].
        psi: switching gain: psi of SMC-TD (37), G of SMC (24), both at acceleration
            level (SMC's force-level gain is M_hat G) [m/s^2 or rad/s^2].
        eps: boundary-layer width of sat(s / eps) [m/s or rad/s].
        w: torque-allocation weights (docs/model.md §5) [-].
    """

    lam: jax.Array
    psi: jax.Array
    eps: jax.Array
    w: jax.Array


DEFAULT_W = (1.0, 1.0, 0.01, 0.01, 0.01)


def gains(lam=2.0, psi=0.5, eps=0.5, w=DEFAULT_W) -> Gains:
    """The sliding-mode family's gains (SMC, SMC-TD, TDC), validated; scalars broadcast
    to all five coordinates (``SMCTD().gains(...)``; the declarations: ``SMC_GAINS``).

    Defaults follow the paper's simulation (Lambda = 2 everywhere); psi = eps = 0.5 and
    the allocation weights (1, 1, 0.01, 0.01, 0.01) are our choices (docs/model.md §5).
    """
    values = {"lam": lam, "psi": psi, "eps": eps, "w": w}
    return _check_declared(_declared_gains(Gains, SMC_GAINS, values), SMC_GAINS, extra=_check_w)


def _check_w(g) -> None:
    wa = np.asarray(g.w, dtype=float)
    if np.any(wa[..., 0] + wa[..., 1] <= 0):
        raise ValueError("gains.w: the x and y weights must not both be zero")


def validate_gains(g: Gains) -> Gains:
    """Eager checks of sliding-mode gains: shapes (..., 5), finite, lam > 0, eps > 0,
    psi >= 0, w >= 0 (the ``SMC_GAINS`` declarations)."""
    return _check_declared(g, SMC_GAINS, extra=_check_w)


class Obs(NamedTuple):
    """What the controller measures at a control instant.

    Attributes:
        q: (5,) the measured coordinates.
        qd: (5,) the measured velocities.
        tau_prev: (2,) the torque applied over the last interval [N m].
    """

    q: jax.Array
    qd: jax.Array
    tau_prev: jax.Array


class RefSample(NamedTuple):
    """The reference at one control instant.

    Attributes:
        q: (5,) the desired configuration.
        qd: (5,) its velocity.
        qdd: (5,) its acceleration.
    """

    q: jax.Array
    qd: jax.Array
    qdd: jax.Array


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


def gain(name, units, doc, default, *, constraint="positive", tune=None, coords=(0, 1, 2, 3, 4)):
    """A gain's declaration: a ``Quantity`` per coordinate (x, y, phi, th_r, th_l), with the
    tuners' log-scaled bounds ``tune`` (lo, hi) on the coordinates ``coords`` (None: not
    tuned by default)."""
    return Quantity(
        name, units, doc, constraint=constraint, default=default, tune=tune, coords=coords
    )


@dataclasses.dataclass(frozen=True)
class Controller:
    """A controller: its static configuration (a frozen, hashable dataclass: part of
    ``Spec`` and so of every compilation key), the declaration of its gains, its state and
    its step. Subclasses set ``name``, ``Gains`` (a NamedTuple of (..., 5) arrays, one field
    per entry of ``GAINS``) and ``GAINS`` (``gain(...)`` declarations), and define ``init``
    and ``step`` (docs/extending.md).

    Attributes:
      sat: the boundary layer's saturation (``Saturation`` or 'smooth' | 'hard').
      alloc: the torque allocation (``Allocation`` or 'weighted' | 'literal').
    """

    sat: Any = "smooth"
    alloc: Any = "weighted"
    name: ClassVar[str] = ""
    Gains: ClassVar[type] = Gains
    GAINS: ClassVar[tuple] = ()
    FIXED: ClassVar[tuple] = ()  # gains the tuners keep at their base values by default

    def __post_init__(self):
        from wmr_jax.controllers import allocation

        object.__setattr__(self, "sat", saturation(self.sat))
        object.__setattr__(self, "alloc", allocation.get(self.alloc))

    def trace_data(self) -> dict:
        """The configuration as JSON data (stored traces: ``type(self)(**trace_data())``
        is an equal object): every field, the saturation and allocation by name (a
        subclass's own fields must be JSON values)."""
        from wmr_jax.controllers.allocation import Allocation

        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = v.name if isinstance(v, (Saturation, Allocation)) else v
        return out

    def init(self, nominal, td: float, obs0: Obs):
        """The controller state at t_0 from the first measurement."""
        raise NotImplementedError

    def step(self, nominal, td: float, state, obs: Obs, ref: RefSample, gains):
        """``(tau (2,), new state)`` at one control instant (traceable, pure)."""
        raise NotImplementedError

    def gains(self, **values):
        """This controller's gains: the declared defaults, with ``values`` (scalars
        broadcast to the five coordinates) in their place; validated."""
        unknown = set(values) - {q.name for q in self.GAINS}
        if unknown:
            raise ValueError(
                f"{self.name} has no gain(s) {', '.join(sorted(unknown))}; its gains are "
                + ", ".join(q.name for q in self.GAINS)
            )
        return self.validate(_declared_gains(self.Gains, self.GAINS, values))

    def validate(self, g):
        """Eager checks of gains ``g`` from the declarations: a ``self.Gains``, shapes
        (5,) or (batch, 5), finite, each gain's constraint (ValueError naming the gain)."""
        if not isinstance(g, self.Gains):
            raise ValueError(
                f"{self.name} takes {self.Gains.__name__} "
                f"({', '.join(self.Gains._fields)}), got {type(g).__name__}"
            )
        return _check_declared(g, self.GAINS, extra=self._check)

    def _check(self, g) -> None:
        """Further checks of concrete gains (a subclass's own)."""


def _declared_gains(cls, quantities, values: dict):
    """``cls`` with each declared gain from ``values`` or its default, scalars broadcast
    to the five coordinates, in the working float dtype."""
    dt = float_dtype()
    out = []
    for q in quantities:
        a = as_float(values.get(q.name, q.default), f"gains.{q.name}")
        if a.ndim == 0:
            a = jnp.asarray(np.full((5,), a, dt)) if is_concrete(a) else jnp.full((5,), a, dt)
        out.append(a)
    return cls(*out)


def _check_declared(g, quantities, extra=None):
    for q in quantities:
        v = getattr(g, q.name)
        if not hasattr(v, "shape") or v.ndim not in (1, 2) or v.shape[-1] != 5:
            raise ValueError(
                f"gains.{q.name} must have shape (5,) (or (batch, 5)), got "
                f"{getattr(v, 'shape', type(v).__name__)}"
            )
    if not all(is_concrete(getattr(g, q.name)) for q in quantities):
        return g
    for q in quantities:
        a = np.asarray(getattr(g, q.name), dtype=float)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"gains.{q.name} must be finite, got {_fmt(a)}")
        noun, ok = CONSTRAINTS[q.constraint]
        if not all(ok(x) for x in a.ravel()):
            raise ValueError(f"gains.{q.name} must be {noun} ({q.units}), got {_fmt(a)}")
    if extra is not None:
        extra(g)
    return g


SMC_GAINS = (
    gain("lam", "1/s", "Lambda of the sliding surface s = ed + Lambda e (20)", 2.0,
         tune=(0.05, 50.0)),
    gain("psi", "m/s^2", "switching gain at acceleration level (psi of (37), G of (24))", 0.5,
         constraint="nonneg", tune=(1e-3, 50.0)),
    gain("eps", "m/s", "boundary-layer width of sat(s / eps)", 0.5, tune=(1e-3, 5.0)),
    gain("w", "-", "torque-allocation weights, relative to w_x = w_y = 1 (docs/model.md §5)",
         DEFAULT_W, constraint="nonneg", tune=(1e-4, 10.0), coords=(2, 3, 4)),
)  # fmt: skip
"""The sliding-mode family's gains (units of the x, y rows; rad for phi and the wheels)."""


@dataclasses.dataclass(frozen=True)
class SlidingMode(Controller):
    """The sliding-mode family (SMC, SMC-TD, TDC): gains ``Gains`` (lam, psi, eps, w);
    the allocation weights are kept fixed by the tuners unless asked (``FIXED``)."""

    Gains: ClassVar[type] = Gains
    GAINS: ClassVar[tuple] = SMC_GAINS
    FIXED: ClassVar[tuple] = ("w",)

    def _check(self, g) -> None:
        _check_w(g)
