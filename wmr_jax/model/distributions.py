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
from wmr_jax._util import check_number, float_dtype, is_real
from wmr_jax.model import disturbances as _dist
from wmr_jax.model import scenario as _scen
from wmr_jax.model.params import RobotParams
from wmr_jax.model.scenario import Batch, shift  # noqa: F401 (shift: re-exported)
from wmr_jax.xla.traces import reusable


@dataclasses.dataclass(frozen=True)
class Distribution:
    """Uniform ranges (lo, hi) of the scenario parameters; probabilities in [0, 1].

    base: 'paper' keeps the |sin| payload profile of section IV on top of the sampled
    payload; 'none' starts from the ideal plant.
    """

    base: str = "paper"
    payload_mass: tuple = (0.0, 12.0)  # kg, one extra mass carried all run
    payload_px: tuple = (-0.30, 0.20)  # m ahead of the axle
    payload_py: tuple = (-0.15, 0.15)  # m left of the axle
    inertia_delta: tuple = (0.0, 0.5)  # kg m^2 extra yaw inertia (distributed load)
    step_prob: float = 0.5  # probability of a +-3 kg step event
    step_mass: tuple = (2.0, 4.0)  # kg
    viscous: tuple = (0.0, 0.8)  # N m s/rad per wheel
    coulomb: tuple = (0.0, 0.8)  # N m per wheel
    slip_prob: float = 0.5  # probability of one slip event
    slip_kappa: tuple = (0.1, 0.5)
    wheel_radius_err: tuple = (-0.01, 0.01)  # relative, per wheel
    noise_pos: tuple = (0.0, 1e-3)  # m (and rad for phi) std
    t_final: float = 25.0  # s, horizon over which events are placed
    torque_limit: float = math.inf  # N m per wheel (inf: none)
    encoders: bool = False  # Drishti's encoder quantisation and rate noise
    delay: tuple = (0.0, 0.0)  # s, actuator input delay (docs/actuator.md)
    tau_lag: tuple = (0.0, 0.0)  # s, first-order torque lag time constant

    def __post_init__(self):
        if not isinstance(self.base, str) or self.base not in ("paper", "none"):
            raise ValueError(f"distribution base must be 'paper' or 'none', got {self.base!r}")
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.type == "tuple" or isinstance(v, tuple):
                if (
                    not isinstance(v, tuple)
                    or len(v) != 2
                    or not all(is_real(x) and math.isfinite(x) for x in v)
                ):
                    raise ValueError(
                        f"distribution {f.name} must be a finite (lo, hi) pair, got {v!r}"
                    )
                if v[0] > v[1]:
                    raise ValueError(f"distribution {f.name}: lo > hi in {v!r}")
        for name in ("step_prob", "slip_prob"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 <= v <= 1.0:
                raise ValueError(f"distribution {name} must be in [0, 1], got {v!r}")
        for name in (
            "payload_mass",
            "inertia_delta",
            "step_mass",
            "viscous",
            "coulomb",
            "noise_pos",
            "delay",
            "tau_lag",
        ):
            if getattr(self, name)[0] < 0:
                raise ValueError(
                    f"distribution {name} must be non-negative, got {getattr(self, name)!r}"
                )
        if not (0.0 <= self.slip_kappa[0] and self.slip_kappa[1] < 1.0):
            raise ValueError(f"distribution slip_kappa must lie in [0, 1), got {self.slip_kappa!r}")
        if not self.wheel_radius_err[0] > -1.0:
            raise ValueError(
                "distribution wheel_radius_err must be > -1 (a wheel radius "
                f"(1 + err) r above 0), got {self.wheel_radius_err!r}"
            )
        check_number("distribution t_final", self.t_final, positive=True)
        check_number("distribution torque_limit", self.torque_limit, positive=True, finite=False)
        if not isinstance(self.encoders, bool):
            raise ValueError(f"distribution encoders must be true or false, got {self.encoders!r}")


def model_flags(dist: Distribution) -> dict:
    """The ``Spec`` model flags a batch drawn from ``dist`` needs (static): sensor noise
    when its pose-noise range or the encoders' rate noise can be non-zero, the actuator
    path when delay or lag can be non-zero. Sampling inside jit cannot decide them."""
    return {
        "noise": dist.noise_pos[1] > 0 or dist.encoders,
        "actuator": dist.delay[1] > 0 or dist.tau_lag[1] > 0,
    }


def from_dict(d: dict) -> Distribution:
    """A Distribution from a dict of its field names; unknown keys and wrong types raise."""
    if not isinstance(d, dict):
        raise ValueError(f"a distribution must be a table of keys, got {type(d).__name__}")
    names = {f.name for f in dataclasses.fields(Distribution)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise ValueError(f"unknown distribution key(s): {', '.join(unknown)}")
    kw = {}
    for k, v in d.items():
        if isinstance(v, list):
            if not all(is_real(x) for x in v):
                raise ValueError(f"distribution {k} must be a (lo, hi) pair of numbers, got {v!r}")
            v = tuple(float(x) for x in v)
        kw[k] = v
    return Distribution(**kw)


def from_toml(path: str) -> Distribution:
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


def _table(d) -> dict:
    return {
        "payload_mass": d["mass"],
        "payload_px": d["px"],
        "payload_py": d["py"],
        "inertia_delta": d["dI"],
        "step_mass": d["step_m"],
        "viscous": d["visc"],
        "coulomb": d["coul"],
        "slip_kappa": d["kap"],
        "wheel_radius_err_r": d["rerr"][..., 0],
        "delay": d["delay"],
        "tau_lag": d["tau_lag"],
        "wheel_radius_err_l": d["rerr"][..., 1],
        "noise_pos": d["noise"],
    }


TABLE_KEYS = (
    "payload_mass",
    "payload_px",
    "payload_py",
    "inertia_delta",
    "step_mass",
    "viscous",
    "coulomb",
    "slip_kappa",
    "wheel_radius_err_r",
    "wheel_radius_err_l",
    "noise_pos",
    "delay",
    "tau_lag",
)


def _build(dist: Distribution, base_params: RobotParams, x: dict):
    """One (true plant params, Scenario) from the drawn values x (scalars, one scenario).

    Slot 0 of the payload is the carried mass at (px, py); slot 1 the step mass at
    (px, -py) during [step_t0, step_t1); slip event 0 is the slip event (right wheel)."""
    dt = float_dtype()
    base = _scen.paper() if dist.base == "paper" else _scen.nominal()
    pl = base.payload._replace(
        mass=base.payload.mass.at[0].set(x["mass"]).at[1].set(x["step_m"]),
        px=base.payload.px.at[0].set(x["px"]).at[1].set(x["px"]),
        py=base.payload.py.at[0].set(x["py"]).at[1].set(-x["py"]),
        t_on=base.payload.t_on.at[0].set(0.0).at[1].set(x["step_t0"]),
        t_off=base.payload.t_off.at[0].set(jnp.inf).at[1].set(x["step_t1"]),
    )
    fr = _dist.Friction(
        jnp.stack([x["visc"], x["visc"]]), jnp.stack([x["coul"], x["coul"]]), jnp.asarray(0.05, dt)
    )
    sl = _dist.Slip.off()
    sl = sl._replace(
        t0=sl.t0.at[0].set(x["slip_t0"]),
        dur=sl.dur.at[0].set(0.6),
        kappa_r=sl.kappa_r.at[0].set(x["kap"]),
        r_err=x["rerr"],
    )
    z = jnp.zeros((), dt)
    noise_q = jnp.stack([x["noise"], x["noise"], x["noise"], z, z])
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
        [bp.m, bp.K, bp.I + x["dI"], bp.Iw, bp.d, bp.b, bp.r, bp.K_y],
    )
    return params, scen


def _draw_one(dist: Distribution, key) -> dict:
    """All drawn values of one scenario from its own key (scalars)."""
    ks = jax.random.split(key, 16)
    dt = float_dtype()
    T = dist.t_final

    def u(k, rng):
        return jax.random.uniform(k, (), jnp.float32, rng[0], rng[1]).astype(dt)

    step_on = jax.random.bernoulli(ks[4], jnp.float32(dist.step_prob))
    slip_on = jax.random.bernoulli(ks[10], jnp.float32(dist.slip_prob))
    step_t0 = u(ks[6], (0.1 * T, 0.6 * T))
    return dict(
        mass=u(ks[0], dist.payload_mass),
        px=u(ks[1], dist.payload_px),
        py=u(ks[2], dist.payload_py),
        dI=u(ks[3], dist.inertia_delta),
        step_m=jnp.where(step_on, u(ks[5], dist.step_mass), 0.0),
        step_t0=step_t0,
        step_t1=step_t0 + u(ks[7], (0.1 * T, 0.3 * T)),
        visc=u(ks[8], dist.viscous),
        coul=u(ks[9], dist.coulomb),
        kap=jnp.where(slip_on, u(ks[11], dist.slip_kappa), 0.0),
        slip_t0=u(ks[12], (0.1 * T, 0.9 * T)),
        rerr=jax.random.uniform(ks[13], (2,), jnp.float32, *dist.wheel_radius_err).astype(dt),
        noise=u(ks[14], dist.noise_pos),
        key=ks[15],
        **_draw_actuator(dist, key),
    )


def _draw_actuator(dist: Distribution, key) -> dict:
    """Delay and lag from their own keys (fold_in), so adding them left every other draw
    of a scenario as it was; a zero range draws exactly zero."""
    dt = float_dtype()
    out = {}
    for j, name in enumerate(("delay", "tau_lag")):
        lo, hi = getattr(dist, name)
        u = jax.random.uniform(jax.random.fold_in(key, 1000 + j), (), jnp.float32)
        out[name] = (lo + (hi - lo) * u.astype(dt)) if hi > lo else jnp.asarray(lo, dt)
    return out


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


def index_array(index):
    """Scenario indices as the sampler's uint32 array (``check_index_range`` refuses
    studies beyond 2^32 scenarios, which 32-bit fold_in keys could not tell apart)."""
    return jnp.asarray(index, jnp.uint32)


MAX_INDEX = 2**32 - 1


def check_index_range(start: int, n: int) -> None:
    """Refuse index ranges the sampler cannot address distinctly (fold_in takes 32 bits)."""
    if start < 0 or start + n - 1 > MAX_INDEX:
        raise ValueError(
            f"scenario indices {start}..{start + n - 1} exceed the sampler's "
            f"range 0..{MAX_INDEX} (fold_in keys are 32-bit)"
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
