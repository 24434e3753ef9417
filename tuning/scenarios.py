"""Seeded scenario distributions: what changes from one payload scenario to the next.

A ``Distribution`` holds uniform ranges (lo, hi) and probabilities; ``sample`` draws a
batch of (true plant params, Scenario) pairs, plus a flat table of the drawn values for
reports. ``from_dict`` / ``from_toml`` build one from user files and reject unknown keys.
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import wmr_jax
from wmr_jax import disturbances as D
from wmr_jax import payload as P
from wmr_jax import scenario as S


@dataclasses.dataclass(frozen=True)
class Distribution:
    """Uniform ranges (lo, hi) of the scenario parameters; probabilities in [0, 1].

    base: 'paper' keeps the |sin| payload profile of section IV on top of the sampled
    payload; 'none' starts from the ideal plant.
    """

    base: str = "paper"
    payload_mass: tuple = (0.0, 12.0)      # kg, one extra mass carried all run
    payload_px: tuple = (-0.30, 0.20)      # m ahead of the axle
    payload_py: tuple = (-0.15, 0.15)      # m left of the axle
    inertia_delta: tuple = (0.0, 0.5)      # kg m^2 extra yaw inertia (distributed load)
    step_prob: float = 0.5                 # probability of a +-3 kg step event
    step_mass: tuple = (2.0, 4.0)          # kg
    viscous: tuple = (0.0, 0.8)            # N m s/rad per wheel
    coulomb: tuple = (0.0, 0.8)            # N m per wheel
    slip_prob: float = 0.5                 # probability of one slip event
    slip_kappa: tuple = (0.1, 0.5)
    wheel_radius_err: tuple = (-0.01, 0.01)  # relative, per wheel
    noise_pos: tuple = (0.0, 1e-3)         # m (and rad for phi) std
    t_final: float = 25.0                  # s, horizon over which events are placed

    def __post_init__(self):
        if self.base not in ("paper", "none"):
            raise ValueError(f"distribution base must be 'paper' or 'none', got {self.base!r}")
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.type == "tuple" or isinstance(v, tuple):
                if not isinstance(v, tuple) or len(v) != 2 or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in v):
                    raise ValueError(f"distribution {f.name} must be a finite (lo, hi) pair, got {v!r}")
                if v[0] > v[1]:
                    raise ValueError(f"distribution {f.name}: lo > hi in {v!r}")
        for name in ("step_prob", "slip_prob"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"distribution {name} must be in [0, 1], got {v!r}")
        for name in ("payload_mass", "inertia_delta", "step_mass", "viscous", "coulomb", "noise_pos"):
            if getattr(self, name)[0] < 0:
                raise ValueError(f"distribution {name} must be non-negative, got {getattr(self, name)!r}")
        if not (0.0 <= self.slip_kappa[0] and self.slip_kappa[1] < 1.0):
            raise ValueError(f"distribution slip_kappa must lie in [0, 1), got {self.slip_kappa!r}")
        if not (math.isfinite(self.t_final) and self.t_final > 0):
            raise ValueError(f"distribution t_final must be positive, got {self.t_final!r}")


def from_dict(d: dict) -> Distribution:
    names = {f.name for f in dataclasses.fields(Distribution)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise ValueError(f"unknown distribution key(s): {', '.join(unknown)}")
    kw = {}
    for k, v in d.items():
        if isinstance(v, list):
            try:
                v = tuple(float(x) for x in v)
            except (TypeError, ValueError):
                raise ValueError(f"distribution {k} must be a (lo, hi) pair of numbers, got {v!r}") from None
        kw[k] = v
    return Distribution(**kw)


def from_toml(path: str) -> Distribution:
    try:
        with open(path, "rb") as f:
            d = tomllib.load(f)
    except OSError as e:
        raise ValueError(f"cannot read distribution file {path!r}: {e.strerror}") from None
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"distribution file {path!r} is not valid TOML: {e}") from None
    return from_dict(d.get("distribution", d))


class Sample(NamedTuple):
    params: wmr_jax.RobotParams   # batched true plant (leading axis n)
    scenario: S.Scenario          # batched scenario (leading axis n)
    table: dict                   # name -> (n,) numpy array of drawn values


def _u(key, n, rng):
    return jax.random.uniform(key, (n,), jnp.float32, rng[0], rng[1]).astype(wmr_jax._util.float_dtype())


def sample(dist: Distribution, key, n: int, base_params: wmr_jax.RobotParams | None = None) -> Sample:
    """Draw n scenarios; the same (dist, key, n) always gives the same batch."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"number of scenarios must be an integer >= 1, got {n!r}")
    base_params = wmr_jax.RobotParams.drishti() if base_params is None else base_params
    ks = jax.random.split(key, 16)
    dt = wmr_jax._util.float_dtype()
    T = dist.t_final
    mass = _u(ks[0], n, dist.payload_mass)
    px = _u(ks[1], n, dist.payload_px)
    py = _u(ks[2], n, dist.payload_py)
    dI = _u(ks[3], n, dist.inertia_delta)
    step_on = jax.random.bernoulli(ks[4], jnp.float32(dist.step_prob), (n,))
    step_m = jnp.where(step_on, _u(ks[5], n, dist.step_mass), 0.0)
    step_t0 = _u(ks[6], n, (0.1 * T, 0.6 * T))
    step_t1 = step_t0 + _u(ks[7], n, (0.1 * T, 0.3 * T))
    visc = _u(ks[8], n, dist.viscous)
    coul = _u(ks[9], n, dist.coulomb)
    slip_on = jax.random.bernoulli(ks[10], jnp.float32(dist.slip_prob), (n,))
    kap = jnp.where(slip_on, _u(ks[11], n, dist.slip_kappa), 0.0)
    slip_t0 = _u(ks[12], n, (0.1 * T, 0.9 * T))
    rerr = jax.random.uniform(ks[13], (n, 2), jnp.float32, *dist.wheel_radius_err).astype(dt)
    noise = _u(ks[14], n, dist.noise_pos)
    noise_keys = jax.random.split(ks[15], n)

    d = dict(mass=mass, px=px, py=py, dI=dI, step_m=step_m, step_t0=step_t0, step_t1=step_t1,
             visc=visc, coul=coul, kap=kap, slip_t0=slip_t0, rerr=rerr, noise=noise, key=noise_keys)
    params, scen = jax.vmap(lambda x: _build(dist, base_params, x))(d)
    return Sample(params, scen, {k: np.asarray(v) for k, v in _table(d).items()})


def _table(d) -> dict:
    return {"payload_mass": d["mass"], "payload_px": d["px"], "payload_py": d["py"],
            "inertia_delta": d["dI"], "step_mass": d["step_m"], "viscous": d["visc"],
            "coulomb": d["coul"], "slip_kappa": d["kap"], "wheel_radius_err_r": d["rerr"][..., 0],
            "wheel_radius_err_l": d["rerr"][..., 1], "noise_pos": d["noise"]}


TABLE_KEYS = ("payload_mass", "payload_px", "payload_py", "inertia_delta", "step_mass", "viscous",
              "coulomb", "slip_kappa", "wheel_radius_err_r", "wheel_radius_err_l", "noise_pos")


def _build(dist: Distribution, base_params: wmr_jax.RobotParams, x: dict):
    """One (true plant params, Scenario) from the drawn values x (scalars, one scenario).

    Slot 0 of the payload is the carried mass at (px, py); slot 1 the step mass at
    (px, -py) during [step_t0, step_t1); slip event 0 is the slip event (right wheel)."""
    dt = wmr_jax._util.float_dtype()
    base = S.paper() if dist.base == "paper" else S.nominal()
    pl = base.payload._replace(
        mass=base.payload.mass.at[0].set(x["mass"]).at[1].set(x["step_m"]),
        px=base.payload.px.at[0].set(x["px"]).at[1].set(x["px"]),
        py=base.payload.py.at[0].set(x["py"]).at[1].set(-x["py"]),
        t_on=base.payload.t_on.at[0].set(0.0).at[1].set(x["step_t0"]),
        t_off=base.payload.t_off.at[0].set(jnp.inf).at[1].set(x["step_t1"]),
    )
    fr = D.Friction(jnp.stack([x["visc"], x["visc"]]), jnp.stack([x["coul"], x["coul"]]),
                    jnp.asarray(0.05, dt))
    sl = D.Slip.off()
    sl = sl._replace(t0=sl.t0.at[0].set(x["slip_t0"]), dur=sl.dur.at[0].set(0.6),
                     kappa_r=sl.kappa_r.at[0].set(x["kap"]), r_err=x["rerr"])
    z = jnp.zeros((), dt)
    sn = D.Sensing(jnp.stack([x["noise"], x["noise"], x["noise"], z, z]),
                   jnp.zeros(5, dt), jnp.zeros(5, dt))
    scen = base._replace(payload=pl, friction=fr, slip=sl, sensing=sn, key=x["key"])
    bp = base_params
    params = jax.tree_util.tree_unflatten(
        jax.tree_util.tree_structure(bp),
        [bp.m, bp.K, bp.I + x["dI"], bp.Iw, bp.d, bp.b, bp.r, bp.K_y])
    return params, scen


def _draw_one(dist: Distribution, key) -> dict:
    """All drawn values of one scenario from its own key (scalars)."""
    ks = jax.random.split(key, 16)
    dt = wmr_jax._util.float_dtype()
    T = dist.t_final
    u = lambda k, rng: jax.random.uniform(k, (), jnp.float32, rng[0], rng[1]).astype(dt)
    step_on = jax.random.bernoulli(ks[4], jnp.float32(dist.step_prob))
    slip_on = jax.random.bernoulli(ks[10], jnp.float32(dist.slip_prob))
    step_t0 = u(ks[6], (0.1 * T, 0.6 * T))
    return dict(
        mass=u(ks[0], dist.payload_mass), px=u(ks[1], dist.payload_px),
        py=u(ks[2], dist.payload_py), dI=u(ks[3], dist.inertia_delta),
        step_m=jnp.where(step_on, u(ks[5], dist.step_mass), 0.0), step_t0=step_t0,
        step_t1=step_t0 + u(ks[7], (0.1 * T, 0.3 * T)), visc=u(ks[8], dist.viscous),
        coul=u(ks[9], dist.coulomb), kap=jnp.where(slip_on, u(ks[11], dist.slip_kappa), 0.0),
        slip_t0=u(ks[12], (0.1 * T, 0.9 * T)),
        rerr=jax.random.uniform(ks[13], (2,), jnp.float32, *dist.wheel_radius_err).astype(dt),
        noise=u(ks[14], dist.noise_pos), key=ks[15])


def sample_indexed(dist: Distribution, key, index, base_params: wmr_jax.RobotParams | None = None):
    """Scenarios number ``index`` (an int array (n,)) of the infinite seeded sequence.

    Scenario i depends on (dist, key, i) only (its key is fold_in(key, i)), so a study
    split into chunks of any size, or over any number of devices, draws the same
    scenarios. Traceable (jit/vmap/shard it). Returns (params, scenario, table) batched
    along index; the table values are arrays, not numpy (unlike ``sample``).
    Note: a different stream from ``sample(dist, key, n)``, which splits the key n ways.
    """
    base_params = wmr_jax.RobotParams.drishti() if base_params is None else base_params

    def one(i):
        x = _draw_one(dist, jax.random.fold_in(key, i))
        params, scen = _build(dist, base_params, x)
        return params, scen, _table(x)

    return jax.vmap(one)(index)


def shift(params: wmr_jax.RobotParams, scen: S.Scenario, *, mass=0.0, px=0.0, py=0.0, r=0.0):
    """Shift the drawn carried payload (mass [kg], placement px/py [m]) and the true wheel
    radius r [m] of a batch built by ``sample``/``sample_indexed`` (for sensitivities:
    d/d shift at 0 is the derivative of a batch mean w.r.t. that parameter)."""
    pl = scen.payload
    pl = pl._replace(mass=pl.mass.at[..., 0].add(mass), px=pl.px.at[..., 0:2].add(px),
                     py=pl.py.at[..., 0].add(py).at[..., 1].add(-py))
    return params.replace(r=params.r + r), scen._replace(payload=pl)
