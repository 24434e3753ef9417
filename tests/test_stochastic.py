"""Stochastic tuning (tuning/tuners/stochastic.py): the resampled training batches come
from the indexed sampler, the iterate average is its formula, the resampling Adam trains
step k on batch k // K, and its state survives a checkpoint."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import small_problem, small_tune

import wmr_jax
from tuning.autotune import Scenarios, tune
from tuning.tuners import Adam, Objective
from tuning.tuners import stochastic as S
from tuning.tuners.base import Context
from tuning.tuners.objective import Data, gains_loss
from tuning.tuners.parameterize import Parameterization


def _same(a, b):
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_ema_update_is_the_bias_corrected_average():
    rng = np.random.default_rng(0)
    zs, beta = rng.normal(size=(7, 3)), 0.8
    m, t = np.zeros(3), 0
    for k, z in enumerate(zs, start=1):
        m, t, avg = S.ema_update(m, t, z, beta)
        w = (1 - beta) * beta ** np.arange(k - 1, -1, -1)
        np.testing.assert_allclose(avg, (w[:, None] * zs[:k]).sum(0) / w.sum(), rtol=1e-12)
    assert t == 7
    np.testing.assert_allclose(S.ema_update(np.zeros(3), 0, zs[0], beta)[2], zs[0])


def test_pool_batches_are_the_indexed_samplers_next_scenarios():
    sc = Scenarios(n_train=2, n_heldout=3, n_test=1, seed=5)
    t = 3.0
    train, _, _ = sc.batches(t)
    assert S.pool_size(7, 2) == 4 and S.pool_size(3, 5) == 1
    assert S.pool_size(10**6, 1) == S.MAX_POOL
    assert S.draw_pool(sc, t, 1) is None
    pool = S.draw_pool(sc, t, 4)  # batches 1..3: scenarios 6..11 of the sequence
    assert pool.n == 6
    dist, key = sc.resolve(t), jax.random.PRNGKey(5)
    want = wmr_jax.model.distributions.sample(
        dist, key, wmr_jax.model.distributions.index_array(np.arange(6, 12))
    )
    _same(pool, want[0])
    sampler = S.Sampler(Data(train), pool, lambda b: np.full(b.n, 2.5), place=lambda b: b)
    assert sampler(0).batch is train
    assert np.all(np.asarray(sampler(2).tv_ref) == 2.5) and sampler(2).tv_ref.shape == (2,)
    _same(sampler(1).batch, pool.take(np.arange(0, 2)))
    _same(sampler(3).batch, pool.take(np.arange(4, 6)))
    _same(sampler(4).batch, pool.take(np.arange(0, 2)))  # past the pool: it cycles
    assert S.Sampler(Data(train), pool, None, place=lambda b: b)(2).tv_ref is None


@pytest.mark.slow
def test_resampling_adam_trains_step_k_on_batch_k_div_K():
    """Each step's training loss is the loss at that step's iterate on batch k // K
    (ema=0: the history holds the iterate itself, as gains)."""
    obj = Objective(tv_budget=None)
    kw = small_tune(steps=4, eval_every=1, tuner=Adam(resample=2, ema=0.0), objective=obj)
    res = tune(**kw)
    prob, sc = kw["problem"], kw["scenarios"]
    train, heldout, test = sc.batches(prob.t_final)
    pool = S.draw_pool(sc, prob.t_final, 2)
    batches = [train, pool.take(np.arange(0, 2))]
    w = wmr_jax.gains().w
    for row in res.history:
        k, b = int(row[0]), batches[int(row[0]) // 2]
        p = prob.with_slots(train, heldout, test, pool).for_batch(b)
        g = wmr_jax.Gains(*(jnp.asarray(row[c : c + 5], jnp.float32) for c in (7, 12, 17)), w)
        want = float(gains_loss(p, obj, g, Data(b)))
        np.testing.assert_allclose(row[1], want, rtol=2e-4, err_msg=f"step {k}")
    assert res.history[0, 1] != pytest.approx(res.history[2, 1], rel=1e-3)


def test_adam_state_with_average_survives_a_checkpoint():
    prob = small_problem()
    param = Parameterization("smctd")
    batch, _, _ = Scenarios(n_train=2, n_heldout=1).batches(prob.t_final)
    ctx = Context(prob, Objective(tv_budget=None), param, Data(batch), 6, 0)
    m = Adam(resample=3, ema=0.9).build(ctx)
    z0 = np.asarray(param.from_gains(wmr_jax.gains()))
    state = m.init(z0)
    state[3].update(ema_m=np.arange(15.0), ema_t=4, ema_f=1.25)
    back = m.from_arrays(m.to_arrays(state), z0)
    np.testing.assert_array_equal(back[3]["ema_m"], np.arange(15.0))
    assert back[3]["ema_t"] == 4 and back[3]["ema_f"] == 1.25
    bad = dict(m.to_arrays(state), g_ema_t=np.array(-1))
    with pytest.raises(ValueError, match="ema"):
        m.from_arrays(bad, z0)


@pytest.mark.parametrize("kw", [{"ema": 1.0}, {"ema": -0.1}, {"resample": -1}, {"ema": True}])
def test_adam_rejects_bad_resampling_settings(kw):
    with pytest.raises(ValueError, match="Adam"):
        Adam(**kw)
