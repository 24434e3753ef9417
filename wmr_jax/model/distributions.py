"""Seeded scenario distributions: what changes from one payload scenario to the next.

A ``Distribution`` holds uniform ranges (lo, hi) and probabilities; ``sample`` draws
scenarios number ``index`` of one infinite seeded sequence (scenario i depends on
(distribution, key, i) only), so every consumer (tuning's train/held-out/test batches,
Monte-Carlo studies, the stress report) draws the same scenario for the same seed and
index, whatever the batch, chunk or device split. ``from_dict`` / ``from_toml`` build a
distribution from user files and reject unknown keys; ``preset`` names the built-ins.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from wmr_jax._files import read_toml
from wmr_jax._util import float_dtype
from wmr_jax.model import disturbances as _dist
from wmr_jax.model import quantity as Q
from wmr_jax.model import scenario as _scen
from wmr_jax.model._index import MAX_INDEX, check_index_range, index_array  # noqa: F401
from wmr_jax.model.params import RobotParams
from wmr_jax.model.scenario import Batch, shift  # noqa: F401 (shift: re-exported)
from wmr_jax.xla.traces import reusable


@dataclasses.dataclass(frozen=True)
class Distribution:
    """Uniform ranges (lo, hi) of the scenario quantities, event probabilities and the
    static options of a scenario distribution: each field declares its ``Quantity``, from
    which the checks, ``off()``, the file keys, the draws and the report columns derive
    (docs/extending.md; docs/quantities.md is generated from them)."""

    base: str = Q.field(
        "paper", units="-", kind="choice", choices=("paper", "none"), off="none", static=True,
        doc="'paper': the |sin| payload of section IV under the drawn one; 'none': ideal plant",
    )  # fmt: skip
    payload_mass: tuple = Q.field(
        (0.0, 12.0), units="kg", kind="range", constraint="nonneg", off=(0.0, 0.0),
        scale="mass", doc="one extra mass carried all run",
    )  # fmt: skip
    payload_px: tuple = Q.field(
        (-0.30, 0.045), units="m", kind="range", off=(0.0, 0.0), scale="length",
        doc="the carried (and step) mass ahead of the axle (+0.045 m keeps Drishti standing "
        "with 12 + 4 kg; the +0.20 m of before tipped it)",
    )  # fmt: skip
    payload_py: tuple = Q.field(
        (-0.15, 0.15), units="m", kind="range", off=(0.0, 0.0), scale="width",
        doc="the carried mass left of the axle midpoint (the step mass mirrored)",
    )  # fmt: skip
    payload_pz: tuple = Q.field(
        (0.10, 0.30), units="m", kind="range", constraint="nonneg", off=(0.0, 0.0),
        scale="height", doc="height above the floor of the carried, step and |sin| masses "
        "(tip-over and traction only; the planar dynamics do not see it)",
    )  # fmt: skip
    sin_mass: float = Q.field(
        10.0, units="kg", constraint="nonneg", off=0.0, static=True, scale="mass",
        doc="with base 'paper': the |sin| payload's amplitude (section IV; 0 to this mass)",
    )  # fmt: skip
    inertia_delta: tuple = Q.field(
        (0.0, 0.5), units="kg m^2", kind="range", constraint="nonneg", off=(0.0, 0.0),
        scale="inertia", doc="extra yaw inertia (a distributed load)",
    )  # fmt: skip
    step_prob: float = Q.field(
        0.5, units="-", kind="prob", constraint="unit", off=0.0,
        doc="probability of a step event (a mass put on, then taken off)",
    )  # fmt: skip
    step_mass: tuple = Q.field(
        (2.0, 4.0), units="kg", kind="range", constraint="nonneg", off=(0.0, 0.0),
        scale="mass", gate="step_prob", doc="the step event's mass",
    )  # fmt: skip
    viscous: tuple = Q.field(
        (0.0, 0.8), units="N m s/rad", kind="range", constraint="nonneg", off=(0.0, 0.0),
        scale="torque", doc="viscous wheel friction, per wheel",
    )  # fmt: skip
    coulomb: tuple = Q.field(
        (0.0, 0.8), units="N m", kind="range", constraint="nonneg", off=(0.0, 0.0),
        scale="torque", doc="Coulomb wheel friction, per wheel",
    )  # fmt: skip
    friction_asym: tuple = Q.field(
        (0.0, 0.0), units="-", kind="range", constraint="abs_below_one", off=(0.0, 0.0),
        doc="friction asymmetry a: right wheel (1 + a), left (1 - a) times the drawn friction",
    )  # fmt: skip
    slip_prob: float = Q.field(
        0.5, units="-", kind="prob", constraint="unit", off=0.0,
        doc="probability of one slip event (right wheel, 0.6 s)",
    )  # fmt: skip
    slip_kappa: tuple = Q.field(
        (0.1, 0.5), units="-", kind="range", constraint="open_unit", off=(0.0, 0.0),
        gate="slip_prob", doc="slip ratio of the slip event",
    )  # fmt: skip
    wheel_radius_err: tuple = Q.field(
        (-0.01, 0.01), units="-", kind="range", constraint="above_minus_one", off=(0.0, 0.0),
        per_wheel=True, doc="relative wheel-radius error, (1 + err) r",
    )  # fmt: skip
    noise_pos: tuple = Q.field(
        (0.0, 1e-3), units="m", kind="range", constraint="nonneg", off=(0.0, 0.0),
        doc="pose measurement noise std (rad for the heading)",
    )  # fmt: skip
    t_final: float = Q.field(
        25.0, units="s", constraint="positive", static=True,
        doc="horizon over which events are placed",
    )  # fmt: skip
    torque_limit: float = Q.field(
        math.inf, units="N m", constraint="positive", off=math.inf, static=True, scale="torque",
        inf_ok=True,
        doc="torque limit per wheel (inf: none)",
    )  # fmt: skip
    encoders: bool = Q.field(
        False, units="-", kind="flag", off=False, static=True,
        doc="Drishti's encoder quantisation and rate noise",
    )  # fmt: skip
    delay: tuple = Q.field(
        (0.0, 0.0), units="s", kind="range", constraint="nonneg", off=(0.0, 0.0),
        doc="actuator input delay (docs/actuator.md)",
    )  # fmt: skip
    tau_lag: tuple = Q.field(
        (0.0, 0.0), units="s", kind="range", constraint="nonneg", off=(0.0, 0.0),
        doc="first-order torque lag time constant",
    )  # fmt: skip

    def __post_init__(self):
        for q in QUANTITIES:
            object.__setattr__(self, q.name, q.check(getattr(self, q.name), "distribution"))

    @classmethod
    def off(cls) -> "Distribution":
        """Every effect off: the ideal plant, nothing drawn (the declarations' off values)."""
        return cls(**{q.name: q.off for q in QUANTITIES if q.off is not None})

    @classmethod
    def quantities(cls) -> tuple:
        """The declared quantities (``wmr_jax.model.quantity.Quantity``), in field order."""
        return QUANTITIES


QUANTITIES = Q.declared(Distribution)
RANGES = tuple(q for q in QUANTITIES if q.kind == "range")


def model_flags(dist: Distribution) -> dict:
    """The ``Spec`` model flags a batch drawn from ``dist`` needs (static): sensor noise
    when its pose-noise range or the encoders' rate noise can be non-zero, the actuator
    path when delay or lag can be non-zero. Sampling inside jit cannot decide them."""
    return {
        "noise": dist.noise_pos[1] > 0 or dist.encoders,
        "actuator": dist.delay[1] > 0 or dist.tau_lag[1] > 0,
    }


def from_dict(d: dict) -> Distribution:
    """A Distribution from a dict of its quantities' names; unknown keys (with the closest
    names) and wrong types raise ValueErrors naming the key."""
    if not isinstance(d, dict):
        raise ValueError(f"a distribution must be a table of keys, got {type(d).__name__}")
    names = {q.name for q in QUANTITIES}
    for k in d:
        if k not in names:
            raise Q.unknown_key("distribution", k, names)
    return Distribution(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


def with_overrides(dist: Distribution, overrides) -> Distribution:
    """``dist`` with the quantities of ``overrides`` ((name, value), ...) replaced, each
    checked by its declaration (ValueError naming it; an unknown name with the closest)."""
    kw, names = dict(overrides), {q.name for q in QUANTITIES}
    for k in set(kw) - names:
        raise Q.unknown_key("distribution", k, names)
    return dataclasses.replace(dist, **kw) if kw else dist


def from_toml(path: str) -> Distribution:
    """The ``Distribution`` of a TOML file (keys in a ``[distribution]`` table or at the
    top level), checked by ``from_dict``; ValueError names the file or the key."""
    d = read_toml(path, "distribution file")
    if "distribution" in d:
        outside = sorted(set(d) - {"distribution"})
        if outside:
            raise ValueError(
                f"distribution file {path!r}: key(s) outside the [distribution] "
                f"table: {', '.join(outside)} (put every key in the table)"
            )
        d = d["distribution"]
    return from_dict(d)


TABLE_KEYS = tuple(
    c for q in RANGES for c in ((q.name + "_r", q.name + "_l") if q.per_wheel else (q.name,))
)
"""The drawn values' report and Monte-Carlo columns (one per range, two per wheel)."""


def _table(x) -> dict:
    out = {}
    for q in RANGES:
        if q.per_wheel:
            out[q.name + "_r"], out[q.name + "_l"] = x[q.name][..., 0], x[q.name][..., 1]
        else:
            out[q.name] = x[q.name]
    return out


def _build(dist: Distribution, base_params: RobotParams, x: dict):
    """One (true plant params, Scenario) from the drawn values x (scalars, one scenario).

    Slot 0 of the payload is the carried mass at (px, py); slot 1 the step mass at
    (px, -py) during [step_t0, step_t1); both, and the |sin| mass (amplitude
    ``sin_mass``), at the height ``payload_pz``; slip event 0 is the slip event (right
    wheel)."""
    dt = float_dtype()
    base = _scen.paper() if dist.base == "paper" else _scen.nominal()
    pz = jnp.zeros_like(base.payload.px).at[0].set(x["payload_pz"]).at[1].set(x["payload_pz"])
    amp = dist.sin_mass if dist.base == "paper" else 0.0
    pl = base.payload._replace(
        sin_amp=jnp.asarray(amp, dt),
        pz=pz,
        sin_pz=jnp.asarray(x["payload_pz"], dt),
        mass=base.payload.mass.at[0].set(x["payload_mass"]).at[1].set(x["step_mass"]),
        px=base.payload.px.at[0].set(x["payload_px"]).at[1].set(x["payload_px"]),
        py=base.payload.py.at[0].set(x["payload_py"]).at[1].set(-x["payload_py"]),
        t_on=base.payload.t_on.at[0].set(0.0).at[1].set(x["step_t0"]),
        t_off=base.payload.t_off.at[0].set(jnp.inf).at[1].set(x["step_t1"]),
    )
    side = jnp.stack([1.0 + x["friction_asym"], 1.0 - x["friction_asym"]])  # right, left
    fr = _dist.Friction(x["viscous"] * side, x["coulomb"] * side, jnp.asarray(0.05, dt))
    sl = _dist.Slip.off()
    sl = sl._replace(
        t0=sl.t0.at[0].set(x["slip_t0"]),
        dur=sl.dur.at[0].set(0.6),
        kappa_r=sl.kappa_r.at[0].set(x["slip_kappa"]),
        r_err=x["wheel_radius_err"],
    )
    z = jnp.zeros((), dt)
    noise_q = jnp.stack([x["noise_pos"], x["noise_pos"], x["noise_pos"], z, z])
    if dist.encoders:
        enc = _dist.Sensing.drishti()
        sn = _dist.Sensing(noise_q, enc.noise_qd.astype(dt), enc.quant_q.astype(dt))
    else:
        sn = _dist.Sensing(noise_q, jnp.zeros(5, dt), jnp.zeros(5, dt))
    act = base.actuator._replace(delay=x["delay"], tau_lag=x["tau_lag"])
    scen = base._replace(
        payload=pl,
        friction=fr,
        slip=sl,
        sensing=sn,
        key=x["key"],
        tau_max=jnp.full(2, dist.torque_limit, dt),
        actuator=act,
    )
    bp = base_params
    params = jax.tree_util.tree_unflatten(
        jax.tree_util.tree_structure(bp),
        [bp.m, bp.K, bp.I + x["inertia_delta"], bp.Iw, bp.d, bp.b, bp.r, bp.K_y],
    )
    return params, scen


def _uniform(key, rng, shape=()):
    """lo + (hi - lo) u, u ~ U[0, 1), in float32 arithmetic (the same draw in either
    dtype); a zero-width range draws exactly lo."""
    dt = float_dtype()
    lo, hi = rng
    if not hi > lo:
        return jnp.full(shape, lo, dt)
    u = jax.random.uniform(key, shape, jnp.float32)
    return (jnp.float32(lo) + jnp.float32(hi - lo) * u).astype(dt)  # float32 arithmetic


def _draw_one(dist: Distribution, key) -> dict:
    """All drawn values of one scenario (scalars; (2,) per wheel), each from the scenario
    key folded with its name (``quantity.draw_key``): adding a quantity changes no other
    quantity's draw. A gated range is its off value where its event did not happen."""
    events = {
        q.name: jax.random.bernoulli(Q.draw_key(key, q.name), jnp.float32(getattr(dist, q.name)))
        for q in QUANTITIES
        if q.kind == "prob"
    }
    x = {}
    for q in RANGES:
        v = _uniform(Q.draw_key(key, q.name), getattr(dist, q.name), (2,) if q.per_wheel else ())
        x[q.name] = v if q.gate is None else jnp.where(events[q.gate], v, q.off[0])
    T = dist.t_final
    step_t0 = _uniform(Q.draw_key(key, "step_t0"), (0.1 * T, 0.6 * T))
    x["step_t0"] = step_t0
    x["step_t1"] = step_t0 + _uniform(Q.draw_key(key, "step_duration"), (0.1 * T, 0.3 * T))
    x["slip_t0"] = _uniform(Q.draw_key(key, "slip_t0"), (0.1 * T, 0.9 * T))
    x["key"] = Q.draw_key(key, "sensing")
    return x


def check_delay(dist: Distribution, td: float, where: str = "Distribution.delay") -> None:
    """Refuse a delay range reaching past the control period td (the actuator model holds
    the previous command for at most one period: a longer delay would be clipped, and its
    scenarios reported as the controller's failure)."""
    hi = float(dist.delay[1])
    if hi > float(td):
        raise ValueError(
            f"{where} = {tuple(float(v) for v in dist.delay)} s reaches past the control "
            f"period td = {float(td):g} s (an input delay must be in [0, td])"
        )


def sample(dist: Distribution, key, index, base_params: RobotParams | None = None):
    """Scenarios number ``index`` (an int array (n,), or an int n for 0 .. n-1) of the
    infinite seeded sequence: ``(Batch, table)``, both batched along the index.

    Scenario i depends on (dist, key, i) only (its key is fold_in(key, i)), so a study
    split into chunks of any size, or over any number of devices, draws the same
    scenarios. Traceable (jit/vmap/shard it) when ``index`` is an array. ``table`` holds
    the drawn values (name -> (n,) array) for reports."""
    if isinstance(index, (int, np.integer)) and not isinstance(index, bool):
        if index < 1:
            raise ValueError(f"number of scenarios must be an integer >= 1, got {index!r}")
        check_index_range(0, int(index))
        index = jnp.arange(int(index), dtype=jnp.uint32)
    elif isinstance(index, (bool, float)) or index is None:
        raise ValueError(f"number of scenarios must be an integer >= 1, got {index!r}")
    base_params = RobotParams.drishti() if base_params is None else base_params
    try:
        hash(dist)
    except TypeError:  # a field holds a list: draw eagerly (one dispatch per operation)
        return _sample(dist, key, index, base_params)
    if isinstance(index, jax.core.Tracer) or np.ndim(index) != 1 or np.size(index) == 0:
        return _sample_jit(dist, key, index, base_params)
    return _sample_blocks(dist, key, np.asarray(index), base_params)


# a concrete index array is drawn in blocks of DRAW_BLOCK scenarios (the last padded): a
# tuning run's batches, its resampling pool and a study's re-drawn scenarios, of any size,
# run one compiled sampler per distribution instead of one per size
DRAW_BLOCK = 256


def _sample_blocks(dist, key, index: np.ndarray, base_params):
    n, b = index.size, DRAW_BLOCK
    padded = np.concatenate([index, np.full(-n % b, index[-1], index.dtype)])
    draw = [
        _sample_jit(dist, key, jnp.asarray(padded[a : a + b]), base_params)
        for a in range(0, padded.size, b)
    ]
    return jax.tree_util.tree_map(lambda *xs: jnp.asarray(np.concatenate(xs)[:n]), *draw)


def _sample(dist, key, index, base_params):
    def one(i):
        x = _draw_one(dist, jax.random.fold_in(key, i))
        params, scen = _build(dist, base_params, x)
        return params, scen, _table(x)

    params, scen, table = jax.vmap(one)(index)
    return Batch(params, scen), table


# one compiled program per distribution and batch size (eagerly, the ~400 operations of
# a draw were each a dispatch, and each new batch size compiled each of them: 2.6 s of a
# tuning run's three batches)
_sample_jit = reusable(_sample, static_argnums=(0,))  # jax.jit, trace kept across runs


PRESETS = ("paper", "experiment", "none")


ACTUATOR_RANGES = {"delay": (0.0, 0.03), "tau_lag": (0.0, 0.03)}
"""What tuning assumes of a real drive when it is not told: up to 30 ms of input delay
(sensing, computation, communication) and a motor-driver time constant up to 30 ms."""


def preset(name: str, t_final: float = 25.0, *, actuator: bool = False) -> Distribution:
    """The built-in distributions, unmodelled effects on in all; ``actuator`` adds the
    delay and lag ranges of ``ACTUATOR_RANGES`` (what ``wmr tune`` tunes across).

    'paper': the |sin| payload of section IV plus a random payload, inertia change,
    +-3 kg step, wheel friction, slip, radius error, pose noise.
    'experiment': section V-like: 5-8 kg carried, a 2-4 kg step always, more slip and
    friction, Drishti's 25 N m torque limit and encoder quantisation.
    'none': as 'paper' without the |sin| profile."""
    act = ACTUATOR_RANGES if actuator else {}
    if name == "paper":
        return Distribution(t_final=t_final, **act)
    if name == "experiment":
        return Distribution(
            base="none",
            payload_mass=(5.0, 8.0),
            step_prob=1.0,
            slip_prob=0.8,
            viscous=(0.2, 1.0),
            coulomb=(0.2, 1.0),
            t_final=t_final,
            torque_limit=_scen.DRISHTI_TAU_MAX,
            encoders=True,
            **act,
        )
    if name == "none":
        return Distribution(base="none", t_final=t_final, **act)
    raise ValueError(f"unknown payload distribution {name!r}; choose from {', '.join(PRESETS)}")
