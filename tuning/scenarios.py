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
                if len(v) != 2 or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in v):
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
    step_on = jax.random.bernoulli(ks[4], dist.step_prob, (n,))
    step_m = jnp.where(step_on, _u(ks[5], n, dist.step_mass), 0.0)
    step_t0 = _u(ks[6], n, (0.1 * T, 0.6 * T))
    step_t1 = step_t0 + _u(ks[7], n, (0.1 * T, 0.3 * T))
    visc = _u(ks[8], n, dist.viscous)
    coul = _u(ks[9], n, dist.coulomb)
    slip_on = jax.random.bernoulli(ks[10], dist.slip_prob, (n,))
    kap = jnp.where(slip_on, _u(ks[11], n, dist.slip_kappa), 0.0)
    slip_t0 = _u(ks[12], n, (0.1 * T, 0.9 * T))
    rerr = jax.random.uniform(ks[13], (n, 2), jnp.float32, *dist.wheel_radius_err).astype(dt)
    noise = _u(ks[14], n, dist.noise_pos)
    noise_keys = jax.random.split(ks[15], n)

    base = S.paper() if dist.base == "paper" else S.nominal()

    def one(i):
        pl = base.payload._replace(
            mass=base.payload.mass.at[0].set(mass[i]).at[1].set(step_m[i]),
            px=base.payload.px.at[0].set(px[i]).at[1].set(px[i]),
            py=base.payload.py.at[0].set(py[i]).at[1].set(-py[i]),
            t_on=base.payload.t_on.at[0].set(0.0).at[1].set(step_t0[i]),
            t_off=base.payload.t_off.at[0].set(jnp.inf).at[1].set(step_t1[i]),
        )
        fr = D.Friction(jnp.stack([visc[i], visc[i]]), jnp.stack([coul[i], coul[i]]),
                        jnp.asarray(0.05, dt))
        sl = D.Slip.off()
        sl = sl._replace(t0=sl.t0.at[0].set(slip_t0[i]), dur=sl.dur.at[0].set(0.6),
                         kappa_r=sl.kappa_r.at[0].set(kap[i]), r_err=rerr[i])
        sn = D.Sensing(jnp.stack([noise[i], noise[i], noise[i], 0.0, 0.0]),
                       jnp.zeros(5, dt), jnp.zeros(5, dt))
        return base._replace(payload=pl, friction=fr, slip=sl, sensing=sn, key=noise_keys[i])

    scen = jax.vmap(one)(jnp.arange(n))
    leaves = [base_params.m, base_params.K, base_params.I + dI, base_params.Iw, base_params.d,
              base_params.b, base_params.r, base_params.K_y]
    leaves = [jnp.broadcast_to(x, (n,)) for x in leaves]
    params = jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(base_params), leaves)
    table = {"payload_mass": mass, "payload_px": px, "payload_py": py, "inertia_delta": dI,
             "step_mass": step_m, "viscous": visc, "coulomb": coul, "slip_kappa": kap,
             "wheel_radius_err_r": rerr[:, 0], "wheel_radius_err_l": rerr[:, 1],
             "noise_pos": noise}
    return Sample(params, scen, {k: np.asarray(v) for k, v in table.items()})
