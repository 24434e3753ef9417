"""``wmr_jax.evaluate``: the chunks compute their trajectories when they are small
(``TRAJ_BYTES``), with metrics bitwise those of the metrics-only program; ``keep`` returns
the runs of chosen scenarios (the tracking figures of ``wmr tune``) from the same
program, or, above ``TRAJ_BYTES``, by running those scenarios again. Checked against a
direct ``simulate_batch`` of each kept scenario (float64)."""

import jax
import numpy as np
import pytest

import wmr_jax
from wmr_jax.simulation import run as P

pytestmark = pytest.mark.usefixtures("x64")


@pytest.fixture(scope="module")
def case():
    with jax.enable_x64(True):
        prob = wmr_jax.Problem.build("circle", "smctd", t_final=1.5, sat="hard")
        batch, _ = wmr_jax.model.distributions.sample(
            wmr_jax.Distribution(t_final=1.5), jax.random.PRNGKey(5), 5
        )
    return prob, batch, wmr_jax.gains()


def _direct(prob, g, batch, i):
    one = batch.take(np.asarray([i]))
    res = wmr_jax.simulate_batch(prob.with_spec(save=True).for_batch(batch), g, one)
    return jax.tree_util.tree_map(lambda x: x[0], res)


def _check_runs(runs, metrics, status, prob, g, batch):
    assert sorted(runs) == [1, 4]
    for i, r in runs.items():
        assert int(r.status) == int(status[i])
        for k in metrics:  # the same program's numbers
            np.testing.assert_array_equal(np.asarray(r.metrics[k]), metrics[k][i], err_msg=k)
        d = _direct(prob, g, batch, i)
        assert r.q.shape == d.q.shape == (prob.ref.t.shape[0], 5)
        for f in ("q", "qdot", "tau"):
            np.testing.assert_allclose(getattr(r, f), getattr(d, f), rtol=0, atol=1e-11)


@pytest.mark.slow
def test_keep_returns_the_runs_from_the_same_program(case):
    prob, batch, g = case
    m, st, runs = wmr_jax.evaluate(prob, g, batch, keep=(4, 1))
    _check_runs(runs, m, st, prob, g, batch)
    m0, st0 = wmr_jax.evaluate(prob, g, batch)  # without keep: the same numbers
    assert st0.tolist() == st.tolist()
    for k in m:
        np.testing.assert_array_equal(m0[k], m[k], err_msg=k)


@pytest.mark.slow
def test_wide_chunks_skip_trajectories_with_the_same_metrics(case, monkeypatch):
    prob, batch, g = case
    m1, st1 = wmr_jax.evaluate(prob, g, batch)
    monkeypatch.setattr(P, "TRAJ_BYTES", 0)  # every chunk too big: metrics-only program
    m0, st0 = wmr_jax.evaluate(prob, g, batch)
    assert st0.tolist() == st1.tolist()
    for k in m0:
        np.testing.assert_array_equal(m0[k], m1[k], err_msg=k)
    m, st, runs = wmr_jax.evaluate(prob, g, batch, keep=[1, 4])  # kept ones run again
    for i, r in runs.items():
        for k in m:
            np.testing.assert_allclose(np.asarray(r.metrics[k]), m[k][i], rtol=1e-10, err_msg=k)
    for i, r in runs.items():
        d = _direct(prob, g, batch, i)
        np.testing.assert_allclose(r.q, d.q, rtol=0, atol=1e-11)


@pytest.mark.parametrize("bad", [(5,), (-1,), (True,), ("a",), 3])
def test_bad_keep_is_named(case, bad):
    prob, batch, g = case
    with pytest.raises(ValueError, match="keep must be scenario indices"):
        wmr_jax.evaluate(prob, g, batch, keep=bad)


def test_new_batch_sizes_compile_only_the_chunk_program(case, compiles):
    """Splitting a batch into chunks and returning kept runs happens on the host: batches
    of sizes this process has not seen compile the chunk program and nothing else (an
    eager gather or reshard compiled a program per leaf shape, ~30 ms each: 3 s of the
    main job, docs/performance_log.md#the-main-jobs-small-programs-2026-12-17)."""
    prob, batch, g = case
    prob = prob.with_slots(batch)  # every size's effects in one program (the tuner's way)
    wmr_jax.evaluate(prob, g, batch.take(np.arange(3)), chunk=4, keep=(1,))  # compiles
    compiles.clear()
    for n in (2, 5):  # new sizes: a partial chunk, a chunk and a padded one
        m, st, runs = wmr_jax.evaluate(prob, g, batch.take(np.arange(n)), chunk=4, keep=(n - 1,))
        assert st.shape == (n,) and sorted(runs) == [n - 1]
    assert dict(compiles) == {}, dict(compiles)


def test_padded_chunk_changes_no_metric(case):
    """The held-out, test and stress evaluations share one chunk program, the smaller
    batches padded by repetition (issue 39): a scenario's metrics in a padded chunk are
    those of an unpadded chunk of it (to float rounding; here bit for bit). After the
    test above, in the same program (chunk 4, the slot layout of ``batch``)."""
    prob, batch, g = case
    prob = prob.with_slots(batch)
    m, st = wmr_jax.evaluate(prob, g, batch, chunk=4)  # 4 + (1 padded with 3 repeats)
    alone = [wmr_jax.evaluate(prob, g, batch.take(np.full(4, i)), chunk=4) for i in (0, 4)]
    for i, (mi, sti) in zip((0, 4), alone, strict=True):
        assert int(st[i]) == int(sti[0])
        for k in m:
            np.testing.assert_allclose(m[k][i], mi[k][0], rtol=1e-13, atol=0, err_msg=k)


def test_concrete_take_is_a_host_gather_and_traced_take_a_jnp_one(case):
    prob, batch, g = case
    idx = np.array([4, 0, 4])
    host = batch.take(idx)
    traced = jax.jit(lambda b, i: b.take(i))(batch, idx)
    for a, b, x in zip(*map(jax.tree_util.tree_leaves, (host, traced, batch)), strict=True):
        assert isinstance(a, jax.Array) and a.dtype == x.dtype
        np.testing.assert_array_equal(np.asarray(a), np.asarray(x)[idx])
        np.testing.assert_array_equal(np.asarray(b), np.asarray(x)[idx])
