"""The tuning objective: path error over a batch of payload scenarios.

The loss of one set of gains on a batch of S scenarios is

    reduce_s( e_s + [diverged_s] * div_penalty_mm ) + tv_weight * mean_s TV_s
                                                   + energy_weight * mean_s E_s

with e_s the per-scenario path error in mm ('avg' | 'rms' | 'max' of the Euclidean error
at the controller instants) and reduce 'mean' | 'max' | 'cvar' (mean of the worst
ceil(alpha S) scenarios), plus the chatter budget (below) and, on a problem with
``support`` (tip-over and traction checked in the loop), ``support_weight`` times the
mean support penalty: a smooth margin penalty that grows before a scenario tips or
slips (a TIPPED or TRACTION scenario also counts as diverged, exactly). The training loss uses the
problem's saturation (``wmr tune``: hard, which is Lipschitz, so its gradient exists almost
everywhere; the tanh surrogate is available) and ``Objective.train_substeps`` (4) RK4
substeps per control period instead of the problem's 10; held-out and test evaluations use
the hard saturation and the problem's substeps. The same
``Objective.__call__`` scores traced results (training) and evaluated numpy metrics
(held-out), so there is one loss.

``Objective`` is a static pytree (a NamedTuple registered with
``jax.tree_util.register_static``: no leaves): pass it to ``jax.jit``-ed functions like
any argument; equal objectives share a compiled function.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from wmr_jax import OK, Batch, Gains, Problem, simulate_batch

METRICS = ("avg", "rms", "max")
REDUCTIONS = ("mean", "max", "cvar")
METRIC_KEY = {"avg": "avg_path_err_mm", "rms": "rms_path_err_mm", "max": "max_path_err_mm"}


def _check_weight(name, v):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v >= 0):
        raise ValueError(f"Objective.{name} must be a non-negative number, got {v!r}")


class _Fields(NamedTuple):
    metric: str = "avg"  # per-scenario path error: 'avg' | 'rms' | 'max'
    reduce: str = "mean"  # over scenarios: 'mean' | 'max' | 'cvar'
    cvar_alpha: float = 0.2  # worst fraction averaged by 'cvar'
    tv_weight: float = 0.0  # mm per N m of torque total variation
    energy_weight: float = 0.0  # mm per N^2 m^2 s of control energy
    div_penalty_mm: float = 1000.0
    tv_budget: float | None = 1.8  # chatter budget: the batch's mean torque TV at most this
    # x the reference (default) gains' mean TV on it
    budget_weight: float = 1000.0  # mm per unit of squared relative excess over the budget
    support_weight: float = 100.0  # mm per unit of the support penalty (a problem with
    # ``support``: the time-mean of the squared shortfall of the tip margin below its safe
    # margin and of the traction ratio over 0.8; model.support.penalty)
    train_substeps: int | None = 4  # RK4 substeps per control period in the training loss
    # (at most the problem's; None: the problem's). Held-out, test and every report use the
    # problem's (10): docs/tuning.md, "Training at 4 substeps"


def _validate(o: _Fields) -> None:
    if o.metric not in METRICS:
        raise ValueError(
            f"Objective.metric: unknown {o.metric!r}; choose from {', '.join(METRICS)}"
        )
    if o.reduce not in REDUCTIONS:
        raise ValueError(
            f"Objective.reduce: unknown {o.reduce!r}; choose from {', '.join(REDUCTIONS)}"
        )
    a = o.cvar_alpha
    if isinstance(a, bool) or not isinstance(a, (int, float)) or not 0.0 < a <= 1.0:
        raise ValueError(f"Objective.cvar_alpha must be in (0, 1], got {a!r}")
    for n in ("tv_weight", "energy_weight", "div_penalty_mm", "budget_weight", "support_weight"):
        _check_weight(n, getattr(o, n))
    k = o.train_substeps
    if k is not None and (isinstance(k, bool) or not isinstance(k, int) or k < 1):
        raise ValueError(f"Objective.train_substeps must be a positive integer or None, got {k!r}")
    b = o.tv_budget
    if b is not None and (
        isinstance(b, bool) or not isinstance(b, (int, float)) or not (math.isfinite(b) and b > 0)
    ):
        raise ValueError(f"Objective.tv_budget must be a positive ratio or None, got {b!r}")


class Objective(_Fields):
    """What the tuner minimises: a NamedTuple of static values (``register_static``: a
    leafless pytree node, its value part of the compilation key). Constructing it (or
    ``_replace``) validates the fields."""

    __slots__ = ()

    def __new__(cls, *args, **kw):
        self = super().__new__(cls, *args, **kw)
        _validate(self)
        return self

    def _replace(self, **kw) -> "Objective":
        return type(self)(**{**self._asdict(), **kw})

    def training(self, problem: Problem) -> Problem:
        """The problem the training loss simulates: ``problem`` with at most
        ``train_substeps`` RK4 substeps per control period (the same plant, controller and
        reference; only the integrator's step inside a control period is longer)."""
        k = self.train_substeps
        if k is None or problem.spec.substeps <= k:
            return problem
        return problem.with_spec(substeps=k)

    def per_scenario(self, metrics: dict, status):
        """e_s plus the divergence penalty, (S,)."""
        e = jnp.asarray(metrics[METRIC_KEY[self.metric]])
        return jnp.where(jnp.asarray(status) == OK, e, e + self.div_penalty_mm)

    def reduce_scenarios(self, v):
        """The risk of the per-scenario losses ``v`` (S,): their mean, their maximum, or
        (``reduce='cvar'``) the mean of the worst ceil(cvar_alpha S) of them."""
        if self.reduce == "mean":
            return jnp.mean(v)
        if self.reduce == "max":
            return jnp.max(v)
        k = max(1, int(math.ceil(self.cvar_alpha * v.shape[-1])))
        return jnp.mean(jnp.sort(v)[-k:])

    def budget_excess(self, metrics: dict, tv_ref):
        """Relative excess of the mean torque TV over the budget (>= 0): the constraint
        mean_s TV_s <= tv_budget * mean_s TV_ref_s, as the stress report checks it."""
        tv = jnp.asarray(metrics["torque_tv"])
        ref = jnp.maximum(jnp.mean(jnp.asarray(tv_ref, tv.dtype)), 1e-9)
        return jnp.maximum(jnp.mean(tv) / (self.tv_budget * ref) - 1.0, 0.0)

    def __call__(self, metrics: dict, status, tv_ref=None):
        """The scalar loss from per-scenario metrics (traced or numpy) and status;
        ``tv_ref`` (S,): the reference gains' torque TV per scenario (chatter budget)."""
        out = self.reduce_scenarios(self.per_scenario(metrics, status))
        if self.tv_weight:
            out = out + self.tv_weight * jnp.mean(jnp.asarray(metrics["torque_tv"]))
        if self.energy_weight:
            out = out + self.energy_weight * jnp.mean(jnp.asarray(metrics["control_energy"]))
        if self.support_weight and "support_penalty" in metrics:
            out = out + self.support_weight * jnp.mean(jnp.asarray(metrics["support_penalty"]))
        if self.tv_budget is not None:
            if tv_ref is None:
                raise ValueError("Objective.tv_budget needs the reference torque TV per scenario")
            out = out + self.budget_weight * self.budget_excess(metrics, tv_ref) ** 2
        return out


jax.tree_util.register_static(Objective)


class Data(NamedTuple):
    """A batch with what the objective compares against (pytree; leading axis S)."""

    batch: Batch
    tv_ref: jax.Array | None = None  # (S,) torque TV of the reference gains (budget)

    @property
    def n(self) -> int:
        return self.batch.n


def gains_loss(problem: Problem, objective: Objective, gains: Gains, data):
    """Scalar loss of one set of gains on a batch (a ``Data`` or a plain ``Batch``;
    traceable, differentiable)."""
    data = data if isinstance(data, Data) else Data(data)
    res = simulate_batch(objective.training(problem), gains, data.batch)
    return objective(res.metrics, res.status, data.tv_ref)


def z_loss(z, problem: Problem, param, objective: Objective, data):
    """The loss in the tuner's coordinates z (``Parameterization``; a ``schedule.Scheduled``
    runs each scenario with its own gains and adds its smoothness prior); traceable."""
    if not hasattr(param, "simulate"):
        return gains_loss(problem, objective, param.to_gains(z), data)
    data = data if isinstance(data, Data) else Data(data)
    res = param.simulate(objective.training(problem), z, data.batch)
    return objective(res.metrics, res.status, data.tv_ref) + param.prior(z)


def value(objective: Objective, metrics: dict, status, tv_ref=None) -> float:
    """The loss of evaluated (numpy) per-scenario results, as a Python float (one compiled
    program; eagerly, each of its operations would compile its own)."""
    return float(_value(objective, metrics, status, tv_ref))


@jax.jit
def _value(objective: Objective, metrics: dict, status, tv_ref):
    return objective(metrics, status, tv_ref)
