"""Stochastic optimisation of the distribution's risk: fresh training scenarios every few
steps, and the averaged iterate (docs/tuning.md, "Why the answer depended on the seed").

A fixed batch of 16 scenarios makes the tuned gains those of 16 draws: the training loss
keeps falling while the held-out loss swings, and which iterate early stopping keeps
depends on the seed. With ``Adam(resample=K)`` step k trains on batch ``k // K`` of a
pool drawn once from the same seeded sequence as the three batches of ``tune`` (scenario
indices after the test batch's, so disjoint from held-out and test; batch 0 is the
training batch itself), so the gradient is an unbiased estimate of the gradient of the
distribution's mean loss. With ``Adam(ema=beta)`` the candidate the harness scores on the
held-out batch (and returns) is the bias-corrected exponential moving average of the
iterates, ``m_k / (1 - beta^k)`` with ``m_k = beta m_{k-1} + (1 - beta) z_k``, which
averages out the batch-to-batch noise of the steps.

With resampling, each new batch gets its own chatter reference: the starting gains' torque
TV on the same scenarios (one forward run of the batch), as the fixed batch has
(docs/tuning.md; docs/performance.md, "Measurements formerly in docstrings", has why).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from wmr_jax.model import distributions as _dists

from .objective import Data

MAX_POOL = 128  # batches drawn at most; a longer run cycles through them


def pool_size(steps: int, resample: int) -> int:
    """Batches a run of ``steps`` steps uses when it resamples every ``resample`` steps
    (at most ``MAX_POOL``)."""
    return max(1, min(MAX_POOL, math.ceil(steps / resample)))


def draw_pool(scenarios, t_final: float, n_batches: int):
    """Batches 1 .. n_batches-1 of the pool as one Batch of (n_batches - 1) * n_train
    scenarios (None when n_batches is 1): the scenarios after the test batch's in the
    sequence of ``scenarios`` (``Scenarios``)."""
    if n_batches <= 1:
        return None
    start = scenarios.n_train + scenarios.n_heldout + scenarios.test_size
    n = (n_batches - 1) * scenarios.n_train
    _dists.check_index_range(start, n)
    dist, key = scenarios.resolve(t_final), jax.random.PRNGKey(scenarios.seed)
    robot = scenarios.robot_params
    idx = _dists.index_array(np.arange(start, start + n))
    return jax.tree_util.tree_map(np.asarray, _dists.sample(dist, key, idx, robot)[0])


class Sampler:
    """Training batch j of a run: batch 0 is ``train`` (a Data, with its reference), batch
    j >= 1 the j-th slice of ``pool`` (cycling), placed by ``place`` (a Batch -> Batch,
    e.g. ``wmr_jax.spread``), with the chatter reference ``ref_fn(batch)`` (the starting
    gains' torque TV per scenario on the same scenarios, so the budget compares like
    with like; None: no budget)."""

    def __init__(self, train: Data, pool, ref_fn, place):
        self.n, self.pool, self.place, self.ref_fn = train.n, pool, place, ref_fn
        self.first = train
        self._j, self._data = 0, train

    def __call__(self, j: int) -> Data:
        if j == self._j:
            return self._data
        if j == 0 or self.pool is None:
            data = self.first
        else:
            i = (j - 1) % (self.pool.n // self.n)
            batch = self.pool.take(np.arange(i * self.n, (i + 1) * self.n))
            ref = None if self.ref_fn is None else jnp.asarray(self.ref_fn(batch))
            data = Data(self.place(batch), ref)
        self._j, self._data = j, data
        return data


def ema_update(m, t: int, z, beta: float):
    """(m', t', the bias-corrected average) after averaging in iterate ``z``."""
    m = beta * np.asarray(m, float) + (1.0 - beta) * np.asarray(z, float)
    t = t + 1
    return m, t, m / (1.0 - beta**t)
