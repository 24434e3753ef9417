"""The tuning objective: path error over a batch of payload scenarios.

A ``Problem`` fixes everything that is not tuned (path, controller, time grid, nominal
model); a ``Data`` batch holds the true plants and scenarios (leading axis S). The loss of
one set of gains is

    reduce_s( e_s + [diverged_s] * div_penalty_mm ) + tv_weight * mean_s TV_s
                                                   + energy_weight * mean_s E_s

with e_s the per-scenario path error in mm ('avg' | 'rms' | 'max' of the Euclidean error
at the controller instants) and reduce 'mean' | 'max' | 'cvar' (mean of the worst
ceil(alpha S) scenarios). Tuning uses the smooth (tanh) saturation so the loss is
differentiable; the evaluation that reports results uses the hard saturation.

Memory: the closed loop's scan body is ``jax.checkpoint``-ed (wmr_jax.rollout), so reverse
mode stores one carry (state, controller state, metric accumulators: ~60 numbers) per
control step and recomputes the RK4 substeps on the way back: memory grows linearly in
the horizon with a small constant (O(N S) floats), not O(N S substeps) intermediates.
"""
from __future__ import annotations

import dataclasses
import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

import wmr_jax
from wmr_jax import Gains, RobotParams, Spec, rollout

METRICS = ("avg", "rms", "max")
REDUCTIONS = ("mean", "max", "cvar")
_METRIC_KEY = {"avg": "avg_path_err_mm", "rms": "rms_path_err_mm", "max": "max_path_err_mm"}


@dataclasses.dataclass(frozen=True)
class ObjectiveConfig:
    metric: str = "avg"
    reduce: str = "mean"
    cvar_alpha: float = 0.2
    tv_weight: float = 0.0        # mm per N m of torque total variation
    energy_weight: float = 0.0    # mm per N^2 m^2 s of control energy
    div_penalty_mm: float = 1000.0

    def __post_init__(self):
        if self.metric not in METRICS:
            raise ValueError(f"unknown objective metric {self.metric!r}; choose from {', '.join(METRICS)}")
        if self.reduce not in REDUCTIONS:
            raise ValueError(f"unknown objective {self.reduce!r}; choose from {', '.join(REDUCTIONS)}")
        if not 0.0 < self.cvar_alpha <= 1.0:
            raise ValueError(f"cvar alpha must be in (0, 1], got {self.cvar_alpha}")
        for n in ("tv_weight", "energy_weight", "div_penalty_mm"):
            v = getattr(self, n)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{n} must be a non-negative number, got {v}")


class Problem(NamedTuple):
    """Static description of what is simulated (hashable parts in ``spec``)."""

    spec: Spec
    nominal: RobotParams
    ref: wmr_jax.Reference
    q0: jax.Array
    eta0: jax.Array
    size_m: float
    div_bound: float = 1.0
    metrics_from: float = 0.0


class Data(NamedTuple):
    params: RobotParams           # batched true plants (S,)
    scenario: wmr_jax.Scenario    # batched scenarios (S,)

    @property
    def n(self) -> int:
        return int(self.scenario.tau_max.shape[0])

    def take(self, idx):
        return jax.tree_util.tree_map(lambda x: x[idx], self)


def make_problem(path="circle", controller="smctd", *, td=0.1, t_final=None, substeps=10,
                 alloc="weighted", sat="smooth", nominal=None, div_bound=1.0,
                 metrics_from=0.0) -> Problem:
    p = wmr_jax.paths.get(path) if isinstance(path, str) else path
    nominal = RobotParams.drishti() if nominal is None else nominal
    t_final = p.t_final if t_final is None else float(t_final)
    if not (math.isfinite(t_final) and t_final >= td > 0):
        raise ValueError(f"t_final must be at least td ({td}), got {t_final}")
    wmr_jax.controllers.make(controller, nominal, td, sat=sat, alloc=alloc)  # eager name checks
    ref = p.sample(nominal, t_final, td)
    spec = Spec(controller, sat, alloc, float(td), int(substeps), False)
    return Problem(spec, nominal, ref, ref.q[0], ref.qd[0, 3:5], float(p.size_m),
                   float(div_bound), float(metrics_from))


def with_sat(problem: Problem, sat: str) -> Problem:
    return problem._replace(spec=problem.spec._replace(sat=sat))


def run_batch(problem: Problem, gains: Gains, data: Data) -> rollout.SimResult:
    """Closed loop for one set of gains over the scenario batch (traceable)."""
    dt = problem.q0.dtype

    def one(plant, scen):
        return rollout.closed_loop(plant, problem.nominal, gains, scen, problem.ref, problem.q0,
                                   problem.eta0, problem.spec, jnp.asarray(problem.div_bound, dt),
                                   jnp.asarray(problem.metrics_from, dt))

    return jax.vmap(one)(data.params, data.scenario)


def per_scenario(res: rollout.SimResult, cfg: ObjectiveConfig):
    e = res.metrics[_METRIC_KEY[cfg.metric]]
    return jnp.where(res.status == wmr_jax.OK, e, e + cfg.div_penalty_mm)


def reduce(v, cfg: ObjectiveConfig):
    if cfg.reduce == "mean":
        return jnp.mean(v)
    if cfg.reduce == "max":
        return jnp.max(v)
    k = max(1, int(math.ceil(cfg.cvar_alpha * v.shape[-1])))
    return jnp.mean(jnp.sort(v)[-k:])


def loss_from(res: rollout.SimResult, cfg: ObjectiveConfig):
    out = reduce(per_scenario(res, cfg), cfg)
    if cfg.tv_weight:
        out = out + cfg.tv_weight * jnp.mean(res.metrics["torque_tv"])
    if cfg.energy_weight:
        out = out + cfg.energy_weight * jnp.mean(res.metrics["control_energy"])
    return out


def gains_loss(problem: Problem, cfg: ObjectiveConfig, gains: Gains, data: Data):
    """Scalar loss of one set of gains on a batch (traceable, differentiable)."""
    return loss_from(run_batch(problem, gains, data), cfg)


def make_loss(problem: Problem, cfg: ObjectiveConfig, param, data: Data):
    """z (D,) -> scalar loss; the problem's spec decides smooth or hard saturation."""

    def f(z):
        return gains_loss(problem, cfg, param.to_gains(z), data)

    return f


# ------------------------------------------------------------------------------ evaluation
@functools.lru_cache(maxsize=16)
def _eval_fn(spec: Spec):
    def f(arrays, gains, data):
        res = run_batch(arrays._replace(spec=spec), gains, data)
        return res.metrics, res.status

    return jax.jit(f)


def evaluate(problem: Problem, gains: Gains, data: Data, *, sat: str = "hard", chunk: int = 16):
    """Per-scenario metrics (numpy, shape (S,)) and status, in fixed-size chunks so one
    compiled function serves any batch size (the last chunk is padded)."""
    import numpy as np

    spec = problem.spec._replace(sat=sat, save=False)
    f = _eval_fn(spec)
    n = data.n
    outs, stats = [], []
    for s in range(0, n, chunk):
        idx = np.arange(s, s + chunk) % n
        m, st = f(problem._replace(spec=None), gains, data.take(jnp.asarray(idx)))
        k = min(chunk, n - s)
        outs.append({key: np.asarray(v)[:k] for key, v in m.items()})
        stats.append(np.asarray(st)[:k])
    metrics = {key: np.concatenate([o[key] for o in outs]) for key in outs[0]}
    return metrics, np.concatenate(stats)


def loss_np(metrics, status, cfg: ObjectiveConfig) -> float:
    """The objective from evaluated per-scenario metrics (numpy), as in ``loss_from``."""
    import numpy as np

    e = np.asarray(metrics[_METRIC_KEY[cfg.metric]], float)
    e = np.where(status == wmr_jax.OK, e, e + cfg.div_penalty_mm)
    if cfg.reduce == "mean":
        out = e.mean()
    elif cfg.reduce == "max":
        out = e.max()
    else:
        k = max(1, int(math.ceil(cfg.cvar_alpha * e.size)))
        out = np.sort(e)[-k:].mean()
    out += cfg.tv_weight * float(np.mean(metrics["torque_tv"]))
    out += cfg.energy_weight * float(np.mean(metrics["control_energy"]))
    return float(out)
