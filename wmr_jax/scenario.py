"""A scenario: everything about the true plant that the controller does not know.

A ``Scenario`` is a pytree; a batch of scenarios is the same pytree with a leading axis on
every leaf (``stack``), and is one vmapped argument of the closed loop.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from . import payload as _payload
from ._util import float_dtype
from .disturbances import Friction, Sensing, Skid, Slip, random_slip


class Scenario(NamedTuple):
    payload: _payload.Payload
    friction: Friction
    slip: Slip
    skid: Skid
    sensing: Sensing
    tau_max: jax.Array   # (2,) actuator torque limit [N m]; inf = no limit
    key: jax.Array       # (2,) uint32 PRNG key for sensor noise

    @property
    def batch_shape(self):
        return self.tau_max.shape[:-1]


def nominal(seed: int = 0) -> Scenario:
    """The ideal rigid model of eq. (9): no payload, no friction, no slip, exact sensing."""
    dt = float_dtype()
    return Scenario(_payload.none(), Friction.off(), Slip.off(), Skid.off(), Sensing.ideal(),
                    jnp.full(2, jnp.inf, dt), jax.random.PRNGKey(seed))


def paper(seed: int = 0) -> Scenario:
    """Section IV simulation study: |sin| payload variation, otherwise the ideal plant."""
    return nominal(seed)._replace(payload=_payload.sinusoid())


DRISHTI_TAU_MAX = 25.0
"""Wheel torque limit [N m]: a 90 W Maxon motor (~0.2 N m continuous, ~0.3 N m short-term)
through 91:1 at ~85 % efficiency."""


def experiment(seed: int = 0, t_final: float = 50.0) -> Scenario:
    """Section V analogue: 6 kg LRF + random +-3 kg steps, slip, friction, encoders, limits."""
    key = jax.random.PRNGKey(seed)
    k1, k2, k3 = jax.random.split(key, 3)
    dt = float_dtype()
    return Scenario(_payload.experiment(k1, t_final), Friction.typical(),
                    random_slip(k2, t_final), Skid.off(), Sensing.drishti(),
                    jnp.full(2, DRISHTI_TAU_MAX, dt), k3)


PRESETS = {"none": nominal, "paper": paper, "experiment": experiment}


def preset(name: str, seed: int = 0, t_final: float = 50.0) -> Scenario:
    if name not in PRESETS:
        raise ValueError(f"unknown payload preset {name!r}; choose from {sorted(PRESETS)}")
    if name == "experiment":
        return experiment(seed, t_final)
    return PRESETS[name](seed)


def stack(scenarios) -> Scenario:
    """Stack a list of scenarios into one batched scenario (leading axis)."""
    scenarios = list(scenarios)
    if not scenarios:
        raise ValueError("stack: need at least one scenario")
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *scenarios)


def index(batch: Scenario, i) -> Scenario:
    return jax.tree_util.tree_map(lambda x: x[i], batch)
