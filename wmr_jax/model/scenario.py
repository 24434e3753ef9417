"""A scenario: everything about the true plant that the controller does not know.

A ``Scenario`` is a pytree; a batch of scenarios is the same pytree with a leading axis on
every leaf (``stack``), and is one vmapped argument of the closed loop.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from wmr_jax._util import _fmt, float_dtype, is_concrete
from wmr_jax.model import payload as _payload
from wmr_jax.model.actuator import VALIDATION as _ACT_CHECKS
from wmr_jax.model.actuator import Actuator
from wmr_jax.model.disturbances import N_EVENTS, Friction, Sensing, Skid, Slip, random_slip
from wmr_jax.model.params import RobotParams


class Scenario(NamedTuple):
    """Everything the controller does not know about one run (a pytree; leaves may carry
    leading batch axes). ``validate`` checks one eagerly.

    Attributes:
        payload: the payload items (mass, placement, on/off times).
        friction: the wheel/gearbox friction.
        slip: the longitudinal slip events.
        skid: the lateral skid events.
        sensing: the measurement noise and quantisation.
        tau_max: (2,) actuator torque limit [N m]; inf: no limit.
        key: (2,) uint32 PRNG key of the sensor noise.
        actuator: input delay, torque lag, rate limit (``Actuator.off()``: none).
    """

    payload: _payload.Payload
    friction: Friction
    slip: Slip
    skid: Skid
    sensing: Sensing
    tau_max: jax.Array
    key: jax.Array
    actuator: Actuator

    @property
    def batch_shape(self):
        """The leading batch axes of the leaves (() for one scenario)."""
        return self.tau_max.shape[:-1]


def validate(sc: Scenario) -> Scenario:
    """Eager checks of a (possibly batched) scenario; ValueError names the field.

    Skipped for traced values. inf is allowed where it means 'none' (tau_max, t_off)."""
    if not isinstance(sc, Scenario):
        raise ValueError(f"scenario must be a wmr_jax.Scenario, got {type(sc).__name__}")
    leaves = jax.tree_util.tree_leaves(sc)
    if not all(is_concrete(x) for x in leaves):
        return sc

    def a(x):
        return np.asarray(x, dtype=float)

    checks = [
        # name, value, allow inf, predicate, words
        ("payload.mass", sc.payload.mass, False, lambda v: v >= 0, "non-negative"),
        ("payload.px", sc.payload.px, False, None, ""),
        ("payload.py", sc.payload.py, False, None, ""),
        ("payload.t_on", sc.payload.t_on, True, None, ""),
        ("payload.t_off", sc.payload.t_off, True, None, ""),
        ("payload.sin_amp", sc.payload.sin_amp, False, lambda v: v >= 0, "non-negative"),
        ("payload.sin_freq", sc.payload.sin_freq, False, lambda v: v >= 0, "non-negative"),
        ("friction.viscous", sc.friction.viscous, False, lambda v: v >= 0, "non-negative"),
        ("friction.coulomb", sc.friction.coulomb, False, lambda v: v >= 0, "non-negative"),
        ("friction.omega_c", sc.friction.omega_c, False, lambda v: v > 0, "positive"),
        ("slip.dur", sc.slip.dur, False, lambda v: v > 0, "positive"),
        ("slip.kappa_r", sc.slip.kappa_r, False, lambda v: (v >= 0) & (v < 1), "in [0, 1)"),
        ("slip.kappa_l", sc.slip.kappa_l, False, lambda v: (v >= 0) & (v < 1), "in [0, 1)"),
        ("slip.r_err", sc.slip.r_err, False, lambda v: v > -1, "greater than -1"),
        ("skid.dur", sc.skid.dur, False, lambda v: v > 0, "positive"),
        ("skid.v", sc.skid.v, False, None, ""),
        ("sensing.noise_q", sc.sensing.noise_q, False, lambda v: v >= 0, "non-negative"),
        ("sensing.noise_qd", sc.sensing.noise_qd, False, lambda v: v >= 0, "non-negative"),
        ("sensing.quant_q", sc.sensing.quant_q, False, lambda v: v >= 0, "non-negative"),
        ("tau_max", sc.tau_max, True, lambda v: v > 0, "positive"),
    ]
    if not isinstance(sc.actuator, Actuator):
        raise ValueError(
            "scenario.actuator must be a wmr_jax.Actuator (Actuator.off() for "
            f"none), got {type(sc.actuator).__name__}"
        )
    checks += [
        (name, getattr(sc.actuator, name.split(".")[1]), inf, pred, words)
        for name, inf, pred, words in _ACT_CHECKS
    ]
    for name, v, allow_inf, pred, words in checks:
        v = a(v)
        if np.any(np.isnan(v)) or (not allow_inf and not np.all(np.isfinite(v))):
            raise ValueError(
                f"scenario.{name} must be {'not NaN' if allow_inf else 'finite'}, got {_fmt(v)}"
            )
        if pred is not None and not np.all(pred(v)):
            raise ValueError(f"scenario.{name} must be {words}, got {_fmt(v)}")
    if sc.tau_max.shape[-1:] != (2,):
        raise ValueError(
            f"scenario.tau_max must have shape (2,) (or (batch, 2)), got {sc.tau_max.shape}"
        )
    return sc


ALL_SLOTS = (_payload.N_ITEMS, N_EVENTS, N_EVENTS)  # (payload items, slip, skid events)


def slot_masks(sc: Scenario, xp=np):
    """Which slots hold an effect, per slot (leading axes: a batch): (item mass != 0,
    slip ratio != 0 on either wheel, skid velocity != 0). ``xp``: numpy for concrete
    values, jax.numpy for traced ones; the one definition of a slot in use."""
    pl, sl, sk = sc.payload, sc.slip, sc.skid
    kap = (xp.asarray(sl.kappa_r) != 0) | (xp.asarray(sl.kappa_l) != 0)
    return xp.asarray(pl.mass) != 0, kap, xp.asarray(sk.v) != 0


def active_slots(*scenarios: Scenario) -> tuple[int, int, int]:
    """(payload items, slip events, skid events): how many leading slots of each are in
    use by any of the concrete (batches of) ``scenarios``, the value of ``Spec.slots``
    that simulates every effect they
    hold (docs/performance_log.md#only-the-slots-in-use-specslots)."""
    n = (0, 0, 0)
    for sc in scenarios:
        one = tuple(_last_active(m) for m in slot_masks(sc))
        n = tuple(max(a, b) for a, b in zip(n, one, strict=True))
    return n


def _last_active(mask) -> int:
    """One past the last index of the minor axis that is True anywhere, 0 when none is."""
    used = np.flatnonzero(np.any(mask.reshape(-1, mask.shape[-1]), axis=0))
    return int(used[-1]) + 1 if used.size else 0


def nominal(seed: int = 0) -> Scenario:
    """The ideal rigid model of eq. (9): no payload, no friction, no slip, exact sensing."""
    dt = float_dtype()
    return Scenario(
        _payload.none(),
        Friction.off(),
        Slip.off(),
        Skid.off(),
        Sensing.ideal(),
        jnp.full(2, jnp.inf, dt),
        jax.random.PRNGKey(seed),
        Actuator.off(),
    )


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
    return Scenario(
        _payload.experiment(k1, t_final),
        Friction.typical(),
        random_slip(k2, t_final),
        Skid.off(),
        Sensing.drishti(),
        jnp.full(2, DRISHTI_TAU_MAX, dt),
        k3,
        Actuator.off(),
    )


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


class Batch(NamedTuple):
    """True plants and scenarios with a leading scenario axis S."""

    params: RobotParams
    scenario: Scenario

    @property
    def n(self) -> int:
        """The number of scenarios S."""
        return int(self.scenario.tau_max.shape[0])

    def take(self, idx) -> "Batch":
        """The scenarios ``idx`` (an index array) of the batch. Concrete (the usual case:
        evaluation chunks, batch splits) it is a gather on the host and one transfer, so
        nothing is compiled for each new batch size (an eager jnp gather compiles a
        program per leaf shape); traced, a jnp gather."""
        if not all(map(is_concrete, jax.tree_util.tree_leaves((self, idx)))):
            return jax.tree_util.tree_map(lambda x: x[jnp.asarray(idx)], self)
        idx = np.asarray(idx)
        return jax.device_put(jax.tree_util.tree_map(lambda x: np.asarray(x)[idx], self))


def shift(batch: Batch, *, mass=0.0, px=0.0, py=0.0, r=0.0) -> Batch:
    """Shift the drawn carried payload (mass [kg], placement px/py [m]) and the true wheel
    radius r [m] of a sampled batch (for sensitivities: d/d shift at 0 is the derivative
    of a batch mean w.r.t. that parameter)."""
    params, scen = batch
    pl = scen.payload
    pl = pl._replace(
        mass=pl.mass.at[..., 0].add(mass),
        px=pl.px.at[..., 0:2].add(px),
        py=pl.py.at[..., 0].add(py).at[..., 1].add(-py),
    )
    return Batch(params._replace(r=params.r + r), scen._replace(payload=pl))
