"""What every tuner shares: the stopping rules, the context a tuner is built in, the
record of one step, and small numerics.

A tuner is a frozen config object (hyperparameters, validated at construction) whose
``build(ctx)`` returns the runtime object the harness drives:

    init(z0) -> state                      the starting state
    step(state, k) -> state, StepInfo      one iteration
    to_arrays(state) / from_arrays(d, z0)  checkpointing with plain arrays
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from wmr_jax import Problem

from .objective import Objective


def _positive_int(owner: str, name: str, v, lo: int = 1) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
        raise ValueError(f"{owner}.{name} must be an integer >= {lo}, got {v!r}")


def _positive(owner: str, name: str, v) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
        raise ValueError(f"{owner}.{name} must be a positive number, got {v!r}")


EDGE_MODES = ("off", "ray", "travel")  # Stopping.edge (tuners/edge.py)


@dataclasses.dataclass(frozen=True)
class Stopping:
    """When the harness evaluates, checkpoints and stops (all have working defaults)."""

    steps: int | None = None  # iterations (None: the tuner's default_steps)
    eval_every: int = 5  # held-out evaluation period (steps)
    patience: int = 6  # evaluations without improvement before stopping (30 steps)
    min_delta: float = 1e-3  # relative held-out improvement that counts
    checkpoint_every: int = 5
    budget_s: float | None = None  # wall-clock budget (a run stopped by it is resumable,
    # but not bit for bit: use steps for reproducible runs)
    max_retries: int = 5  # consecutive non-finite steps before stopping
    edge: str | None = None  # after the loop, search to the chatter budget's edge
    # (tuners/edge.py): 'off', 'ray' (from the start through the chosen point) or 'travel'
    # (the last steps' way); None: the tuner's default_edge (Adam 'ray', the others 'off')

    def __post_init__(self):
        if self.steps is not None:
            _positive_int("Stopping", "steps", self.steps)
        for n in ("eval_every", "patience", "checkpoint_every", "max_retries"):
            _positive_int("Stopping", n, getattr(self, n))
        if isinstance(self.min_delta, bool) or not 0 <= self.min_delta < 1:
            raise ValueError(f"Stopping.min_delta must be in [0, 1), got {self.min_delta!r}")
        if self.budget_s is not None:
            _positive("Stopping", "budget_s", self.budget_s)
        if self.edge is not None and self.edge not in EDGE_MODES:
            raise ValueError(
                f"Stopping.edge: unknown {self.edge!r}; choose from {', '.join(EDGE_MODES)}"
            )


class StepInfo(NamedTuple):
    """What one step of a tuner reports to the harness.

    Attributes:
        z: the candidate this step proposes for held-out evaluation.
        train: the training loss at z (nan when not finite).
        grad_norm: the gradient's norm (nan for gradient-free methods).
        sims: closed-loop rollouts spent (forward or forward+backward).
        grads: gradient evaluations.
        nonfinite: non-finite losses or gradients met (skipped or retried).
    """

    z: np.ndarray
    train: float
    grad_norm: float
    sims: int
    grads: int
    nonfinite: int


class Context(NamedTuple):
    """What a tuner is built from."""

    problem: Problem  # smooth-saturation problem (training)
    objective: Objective
    param: Any  # parameterize.Parameterization
    train: Any  # objective.Data (the training batch and its references)
    steps: int
    seed: int
    sampler: Any = None  # stochastic.Sampler: training batch j (resampling tuners)


def finite(*xs):
    return functools.reduce(jnp.logical_and, [jnp.all(jnp.isfinite(x)) for x in xs])


def norm(g):
    return jnp.sqrt(jnp.sum(g * g))


def strong(tree):
    """Drop weak types so the state's avals are the same before and after a step (a
    weakly typed scalar from init would otherwise retrace the step once)."""
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype=jnp.asarray(x).dtype), tree)


def select(ok, a, b):
    return jax.tree_util.tree_map(lambda x, y: jnp.where(ok, x, y), a, b)
