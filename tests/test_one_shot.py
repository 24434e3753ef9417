"""Programs that run once per job (a Monte-Carlo study's sensitivity and worst paths) are
compiled with ``wmr_jax.xla.one_shot_options`` (LLVM -O0, the classic CPU emitters): same
results to round-off, and the study draws its re-drawn scenarios with one compiled
program for both (issue 15, item 3)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wmr_jax
import wmr_jax.xla as X
from tuning.studies import mc_outputs
from tuning.studies import montecarlo as MC
from wmr_jax.model import distributions as TS

DTYPE = "float64" if jax.config.jax_enable_x64 else "float32"


def test_one_shot_options_on_the_cpu_and_dropped_when_unknown(monkeypatch):
    assert X.one_shot_options() == X.ONE_SHOT_OPTIONS  # CI and this suite run on the CPU
    monkeypatch.setattr(X, "ONE_SHOT_OPTIONS", {"xla_no_such_option_anywhere": 1})
    monkeypatch.setattr(X, "_one_shot_ok", None)
    assert X.one_shot_options() == {}
    assert float(X.one_shot_jit(lambda x: 2 * x)(jnp.asarray(1.5))) == 3.0


@pytest.mark.slow
def test_one_shot_closed_loop_agrees_with_the_default_compilation():
    batch, _ = TS.sample(TS.Distribution(t_final=2.0), jax.random.PRNGKey(3), 2)
    problem = wmr_jax.Problem.build(t_final=2.0, sat="hard").for_batch(batch)
    g = wmr_jax.gains()

    def run(gains):
        return wmr_jax.simulate_batch(problem.with_spec(save=True), gains, batch).q

    a = np.asarray(jax.jit(run)(g))
    b = np.asarray(X.one_shot_jit(run)(g))
    tol = 1e-10 if DTYPE == "float64" else 1e-4
    assert np.all(np.isfinite(b)) and a.shape == b.shape
    np.testing.assert_allclose(b, a, rtol=tol, atol=tol)


def test_redraw_is_the_study_draw_in_one_compiled_size(compiles):
    dist = TS.Distribution(t_final=1.7, slip_prob=1.0, step_prob=1.0)  # its own programs
    st = MC.Study(n=8, chunk=8, block=2, t_final=1.7, dist=dist, dtype=DTYPE)
    prob = MC.StudyProblem(st)
    res = {"index": np.arange(10, 18, dtype=np.uint32)}
    compiles.clear()
    four = mc_outputs.redraw(prob, res, [6, 1, 3, 0])
    six = mc_outputs.redraw(prob, res, np.arange(6))
    assert compiles["jit(_sample)"] == 1, compiles  # both sizes padded to one program
    assert four.n == 4 and six.n == 6
    direct, _ = prob.sample(TS.index_array([16, 11, 13, 10]))
    leaves = jax.tree_util.tree_leaves
    for x, y in zip(leaves(four), leaves(direct), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@pytest.mark.parametrize("pos", [[], [3]])
def test_redraw_of_one_and_none(pos):
    dist = TS.Distribution(t_final=1.7)
    prob = MC.StudyProblem(MC.Study(n=4, chunk=4, block=2, t_final=1.7, dist=dist, dtype=DTYPE))
    res = {"index": np.arange(4, dtype=np.uint32)}
    if not pos:
        with pytest.raises(ValueError, match="no scenarios"):
            mc_outputs.redraw(prob, res, pos)
    else:
        assert mc_outputs.redraw(prob, res, pos).n == 1
