"""The batches a tuning run works on, drawn and placed: the training, held-out and test
scenarios (one slot layout, so one evaluation program), the reference gains' torque TV
of the chatter budget, and the tuner's ``Context`` (``setup``)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

import wmr_jax

from ..store import distributed as _dist
from . import precompile as _pre
from . import stochastic as _stoch
from .base import Context
from .objective import Data


def _data(problem, hard, objective, param, train, heldout):
    """The training and held-out ``Data``: with a chatter budget, each carries the
    reference (starting) gains' torque TV per scenario, in its own saturation."""
    if objective.tv_budget is None:
        return Data(train), Data(heldout)
    m_tr, _ = wmr_jax.evaluate(problem, param.base, train)
    m_ho, _ = wmr_jax.evaluate(hard, param.base, heldout)
    return Data(train, jnp.asarray(m_tr["torque_tv"])), Data(heldout, m_ho["torque_tv"])


def _batches(problem, scenarios, tuner, steps):
    """(the training problem, (train, held-out, test), the pool of fresh training batches
    or None): one slot layout (Spec.slots) for every batch, so one evaluation program."""
    train, heldout, test = scenarios.batches(problem.t_final)
    k_res = getattr(tuner, "resample", 0)  # fresh training batches (tuners/stochastic.py)
    pool = _stoch.draw_pool(scenarios, problem.t_final, _stoch.pool_size(steps, k_res or steps))
    extra = () if pool is None else (pool,)
    problem = problem.with_slots(train, heldout, test, *extra).for_batch(train)
    if pool is not None:  # the model flags (noise, actuator) every training batch needs
        s = problem.for_batch(pool).spec
        problem = problem.with_spec(
            noise=problem.spec.noise or s.noise, actuator=problem.spec.actuator or s.actuator
        )
    return problem, (train, heldout, test), pool


def _place(batch):
    """A training batch placed for the loss and gradient (sharded over all processes,
    else over this process's devices when there are several: wmr_jax.xla.host_devices)."""
    return (_dist.shard_batch if jax.process_count() > 1 else wmr_jax.spread)(batch)


def _placed(problem, param, objective, train_d, placed, pool, tuner):
    """The training data on ``placed`` (its batch placed by ``_place``), and the
    resampling tuner's Sampler (None without one), whose batches carry the starting
    gains' torque TV on their own scenarios (tuners/stochastic.py)."""
    place = _place
    train_d = train_d._replace(batch=placed)
    if not getattr(tuner, "resample", 0):
        return train_d, None

    def ref(batch):
        return np.asarray(wmr_jax.evaluate(problem, param.base, batch)[0]["torque_tv"])

    return train_d, _stoch.Sampler(train_d, pool, ref if objective.tv_budget else None, place)


def setup(problem, scenarios, tuner, objective, param, steps, base_param=None, z0=None):
    """The tuner's ``Context`` and what the held-out and test evaluations need:
    ``(ctx, hard, heldout, heldout_d, test, train_d, join)`` (train_d: the training
    ``Data`` as drawn, not placed on the devices). With ``z0`` (the tuner's start), the
    tuner's step compiles in a background thread while the reference torque TV's
    evaluation program compiles here (``precompile``); ``join()`` waits for it (call it
    before the first step; it re-raises the thread's error), a no-op without ``z0``.
    ``param`` is what the tuner searches (a ``Parameterization`` or a
    ``schedule.Scheduled``), ``base_param`` the fixed-gain parameterisation whose
    starting gains give the chatter budget's reference TV (default: ``param``)."""
    base_param = param if base_param is None else base_param
    problem, (train, heldout, test), pool = _batches(problem, scenarios, tuner, steps)
    hard = problem.with_spec(sat="hard").for_batch(heldout)
    placed, join = _place(train), lambda: None
    if z0 is not None and _pre.wanted(steps):
        stand_in = _pre.placeholder(placed, objective.tv_budget is not None)
        c0 = Context(problem, objective, param, stand_in, steps, scenarios.seed)
        join = _pre.background(lambda: _pre.first_step(tuner, c0, z0), "wmr-precompile")
    train_d, heldout_d = _data(problem, hard, objective, base_param, train, heldout)
    train_u = train_d  # unplaced: its evaluation reuses the reference TV's program
    train_d, sampler = _placed(problem, base_param, objective, train_d, placed, pool, tuner)
    ctx = Context(problem, objective, param, train_d, steps, scenarios.seed, sampler)
    return ctx, hard, heldout, heldout_d, test, train_u, join
