"""Gains scheduled on the carried payload: piecewise-linear in the payload mass the robot
knows (its load cell or the mission plan: slot 0 of a drawn scenario's payload,
``payload.mass[..., 0]``), on K knots spanning the distribution's ``payload_mass`` range.

    GainSchedule(knots (K,), gains: Gains with leaves (K, 5))
    gains_at(schedule, mass) -> Gains          the gains at one mass or at each of (S,)

Between two knots each gain is interpolated linearly in its logarithm (geometrically:
``g = g_i (g_{i+1} / g_i)^t``), outside the range it is held at the end knot, so every
interpolated gain stays positive and inside the bounds; at a knot the result is the knot's
value exactly (K = 1: fixed gains). A gain equal at two neighbouring knots (an untuned
one: TDC's psi, w unless tuned) is that value between them.

``Scheduled`` is the tuner's parameterisation of a schedule: z of K x D numbers (D = 15
for SMC-TD: lam, psi, eps per coordinate), knot by knot, each in the coordinates of
``Parameterization``, with a smoothness prior ``smooth * sum (L_{i+1} - 2 L_i + L_{i-1})^2``
on the second differences of the tuned log-gains L across the knots (``DEFAULT_SMOOTH``
mm per squared log-gain). Each scenario of a batch runs its closed loop with the gains
interpolated at its own carried mass (``simulate_scheduled``: the vmap of
``closed_loop`` over (gains_s, plant_s, scenario_s) jointly, the diagonal of what
``simulate_batch`` would do with a batch of gains).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from wmr_jax import Batch, Gains
from wmr_jax._util import float_dtype
from wmr_jax.simulation.loop import closed_loop

from .parameterize import COORDS, Parameterization

DEFAULT_SMOOTH = 0.1  # mm of loss per squared second difference of a log-gain


class GainSchedule(NamedTuple):
    """Gains at K knots of the carried payload mass (a pytree)."""

    knots: jax.Array  # (K,) kg, increasing
    gains: Gains  # leaves (K, 5)

    @property
    def k(self) -> int:
        return int(np.shape(self.knots)[0])


def knots_for(mass_range, k) -> np.ndarray:
    """K knots evenly spanning ``mass_range`` = (lo, hi) kg (K = 1: its midpoint)."""
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        raise ValueError(f"schedule: the number of knots K must be an integer >= 1, got {k!r}")
    try:
        lo, hi = (float(x) for x in mass_range)
    except (TypeError, ValueError):
        raise ValueError(
            f"schedule: the payload mass range must be a (lo, hi) pair, got {mass_range!r}"
        ) from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi):
        raise ValueError(f"schedule: the payload mass range must be 0 <= lo <= hi, got {lo}, {hi}")
    if k > 1 and not hi > lo:
        raise ValueError(
            f"schedule: the payload mass range [{lo:g}, {hi:g}] kg is empty; K = {k} knots "
            "need lo < hi (give K = 1 for fixed gains)"
        )
    return np.array([0.5 * (lo + hi)]) if k == 1 else np.linspace(lo, hi, k)


def carried_mass(batch: Batch) -> jax.Array:
    """The payload mass each scenario's robot knows it carries: slot 0, (S,) kg."""
    return batch.scenario.payload.mass[..., 0]


def _interp(a, b, t):
    """Geometric interpolation of leaves a, b at t in [0, 1]: a at t = 0 and b at t = 1
    exactly; linear where either is not positive (an untuned zero stays zero). Its
    derivatives are those of a^(1-t) b^t also where a == b (every knot starts equal)."""
    pos = (a > 0) & (b > 0)
    sa, sb = jnp.where(pos, a, 1.0), jnp.where(pos, b, 1.0)
    mid = jnp.where(pos, sa * (sb / sa) ** t, (1.0 - t) * a + t * b)
    return jnp.where(t <= 0, a, jnp.where(t >= 1, b, mid))


def gains_at(schedule: GainSchedule, mass) -> Gains:
    """The schedule's gains at ``mass`` (a scalar: leaves (5,); (S,): leaves (S, 5)).
    Traceable; differentiable in the schedule's gains."""
    knots = jnp.asarray(schedule.knots)
    m = jnp.asarray(mass, knots.dtype)
    if knots.shape[0] == 1:
        return jax.tree_util.tree_map(
            lambda g: jnp.broadcast_to(g[0], m.shape + g.shape[1:]), schedule.gains
        )
    i = jnp.clip(jnp.searchsorted(knots, m, side="right") - 1, 0, knots.shape[0] - 2)
    t = jnp.clip((m - knots[i]) / (knots[i + 1] - knots[i]), 0.0, 1.0)[..., None]
    return jax.tree_util.tree_map(
        lambda g: _interp(g[i], g[i + 1], t.astype(g.dtype)), schedule.gains
    )


def simulate_scheduled(problem, gains: Gains, batch: Batch):
    """The closed loop of scenario s with gains s (leaves (S, 5)), every s: the diagonal
    of ``simulate_batch`` over a batch of gains. Traceable."""
    return jax.vmap(lambda g, plant, scen: closed_loop(problem, plant, g, scen))(
        gains, batch.params, batch.scenario
    )


class Knots(NamedTuple):
    """The static part of a ``Scheduled`` (``register_static``): the knots [kg] and the
    weight of the smoothness prior."""

    knots: tuple
    smooth: float = DEFAULT_SMOOTH


jax.tree_util.register_static(Knots)


class _Fields(NamedTuple):
    inner: Parameterization
    grid: Knots


class Scheduled(_Fields):
    """The tuner's coordinates of a ``GainSchedule``: z (K * D,), knot-major, each knot's
    D numbers those of ``inner``; ``smooth`` weights the prior. A NamedTuple pytree:
    ``inner`` is a pytree, ``grid`` (the knots and the weight) static. Built as
    ``Scheduled(inner, knots, smooth)``."""

    __slots__ = ()

    def __new__(cls, inner, knots, smooth=DEFAULT_SMOOTH):
        if isinstance(knots, Knots):  # cls(inner, grid): JAX rebuilding the pytree
            return super().__new__(cls, inner, knots)
        kn = tuple(float(x) for x in knots)
        if not kn or any(b <= a for a, b in zip(kn, kn[1:], strict=False)):
            raise ValueError(f"Scheduled.knots must be increasing masses, got {knots!r}")
        s = smooth
        if isinstance(s, bool) or not isinstance(s, (int, float)) or not (s >= 0 and s < math.inf):
            raise ValueError(f"Scheduled.smooth must be a non-negative number, got {s!r}")
        return super().__new__(cls, inner, Knots(kn, smooth))

    @property
    def knots(self) -> tuple:
        return self.grid.knots

    @property
    def smooth(self) -> float:
        return self.grid.smooth

    @property
    def k(self) -> int:
        return len(self.knots)

    @property
    def dim(self) -> int:
        return self.k * self.inner.dim

    @property
    def controller(self) -> str:
        return self.inner.controller

    @property
    def bounds(self):
        return self.inner.bounds

    @property
    def names(self) -> list:
        return [f"{n}@{m:g}kg" for m in self.knots for n in self.inner.names]

    def _z(self, z):
        return jnp.reshape(jnp.asarray(z), jnp.shape(z)[:-1] + (self.k, self.inner.dim))

    def to_schedule(self, z) -> GainSchedule:
        """z (K * D,) -> the GainSchedule (traceable)."""
        z = self._z(z)
        return GainSchedule(jnp.asarray(self.knots, z.dtype), self.inner._to_gains(z))

    def from_gains(self, g: Gains, dtype=None) -> jax.Array:
        """Fixed gains -> z of the schedule holding them at every knot."""
        return jnp.tile(self.inner.from_gains(g, dtype), self.k)

    def sample_z(self, key, n: int) -> jax.Array:
        """n schedules, each knot drawn log-uniform inside the bounds."""
        return jnp.reshape(self.inner.sample_z(key, n * self.k), (n, self.dim))

    def prior(self, z):
        """The smoothness prior (mm): ``smooth`` x the sum of squared second differences of
        the tuned log-gains across the knots (0 for K < 3)."""
        if self.k < 3 or not self.smooth:
            return jnp.zeros((), jnp.asarray(z).dtype)
        lo, hi = (jnp.asarray(a, jnp.asarray(z).dtype) for a in self.inner._lohi())
        L = lo + (hi - lo) * jax.nn.sigmoid(self._z(z))
        d2 = L[..., 2:, :] - 2.0 * L[..., 1:-1, :] + L[..., :-2, :]
        return self.smooth * jnp.sum(d2 * d2, axis=(-2, -1))

    def simulate(self, problem, z, batch: Batch):
        """Every scenario of ``batch`` with the gains at its carried mass (traceable)."""
        return simulate_scheduled(
            problem, gains_at(self.to_schedule(z), carried_mass(batch)), batch
        )


_gains_at = jax.jit(gains_at)
_run = jax.jit(simulate_scheduled)


def evaluate_schedule(problem, schedule: GainSchedule, batch: Batch, *, chunk: int = 16):
    """Per-scenario numpy metrics and status of ``schedule`` over ``batch`` (the scheduled
    counterpart of ``wmr_jax.evaluate``: fixed-size chunks, the last padded by
    repetition, so one compiled program serves every batch size)."""
    n = batch.n
    problem = problem.with_spec(save=False).for_batch(batch)
    g = jax.tree_util.tree_map(np.asarray, _gains_at(schedule, carried_mass(batch)))
    outs, stats = [], []
    for s in range(0, n, chunk):
        idx = np.arange(s, s + chunk) % n
        res = _run(problem, jax.tree_util.tree_map(lambda x, i=idx: x[i], g), batch.take(idx))
        k = min(chunk, n - s)
        outs.append({key: np.asarray(v)[:k] for key, v in res.metrics.items()})
        stats.append(np.asarray(res.status)[:k])
    return {key: np.concatenate([o[key] for o in outs]) for key in outs[0]}, np.concatenate(stats)


def classes(mass, edges) -> np.ndarray:
    """The payload class of each mass: i for edges[i] <= m < edges[i+1] (the last class
    includes its upper edge)."""
    m = np.asarray(mass, float)
    return np.clip(
        np.searchsorted(np.asarray(edges, float), m, side="right") - 1, 0, len(edges) - 2
    )


def by_class(mass, edges, values: dict) -> list:
    """Rows (lo, hi, n, {name: mean of values[name] over the class}) per payload class."""
    c = classes(mass, edges)
    rows = []
    for i in range(len(edges) - 1):
        sel = c == i
        means = {
            k: float(np.mean(np.asarray(v)[sel])) if sel.any() else math.nan
            for k, v in values.items()
        }
        rows.append((float(edges[i]), float(edges[i + 1]), int(sel.sum()), means))
    return rows


def schedule_dict(schedule: GainSchedule) -> dict:
    """The schedule as gains.json stores it (``schedule_from_dict`` reads it back)."""
    out = {"variable": "payload.mass[0]", "units": "kg", "coordinates": list(COORDS)}
    out["knots_kg"] = [float(x) for x in np.asarray(schedule.knots)]
    for k in Gains._fields:
        out[k] = np.asarray(getattr(schedule.gains, k), float).tolist()
    return out


def schedule_from_dict(d: dict, where: str = "schedule") -> GainSchedule:
    """A GainSchedule from ``schedule_dict``'s record; ValueError naming what is wrong."""
    if not isinstance(d, dict) or "knots_kg" not in d:
        raise ValueError(f"{where}: expected a table with knots_kg and lam, psi, eps, w")
    knots = np.asarray(d["knots_kg"], float).reshape(-1)
    if not len(knots) or not np.all(np.isfinite(knots)) or np.any(np.diff(knots) <= 0):
        raise ValueError(f"{where}: knots_kg must be increasing masses, got {d['knots_kg']!r}")
    g = {}
    for k in Gains._fields:
        a = np.asarray(d.get(k), float)
        if a.shape != (len(knots), 5) or not np.all(np.isfinite(a)) or np.any(a < 0):
            raise ValueError(f"{where}: {k} must be {len(knots)} rows of 5 numbers >= 0")
        g[k] = jnp.asarray(a, float_dtype())
    return GainSchedule(jnp.asarray(knots, float_dtype()), Gains(**g))
