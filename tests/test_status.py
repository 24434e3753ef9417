"""Value-dependent failures inside compiled code become per-scenario status codes: one bad
scenario in a vmapped batch is reported, frozen on its last finite state, excluded from
the means with a count, and leaves the other scenarios exactly as they run alone."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wmr_jax as W
from wmr_jax._util import finite_grad
from wmr_jax.model import scenario as S
from wmr_jax.model.disturbances import Friction
from wmr_jax.simulation.metrics import batch_summary

T_FINAL, DIV = 2.0, 0.01
GOOD = S.paper()
# absurdly stiff friction: RK4 overflows within one control step -> NONFINITE
STIFF = S.nominal()._replace(friction=Friction(jnp.full(2, 1e4), jnp.zeros(2), jnp.asarray(0.05)))
# an absurd torque limit: the robot cannot follow, the error leaves the bound -> ERROR_BOUND
WEAK = S.nominal()._replace(tau_max=jnp.full(2, 1e-3))
BATCH = [GOOD, STIFF, S.nominal(seed=1), WEAK]


@pytest.fixture(scope="module")
def batched():
    # the smooth saturation: batched and unbatched programs round alike (under the hard
    # sign the float32 round-off of two compilations can flip a step)
    kw = dict(t_final=T_FINAL, div_bound=DIV, sat="smooth")
    return W.simulate("circle", "smctd", None, S.stack(BATCH), **kw)


def test_bad_scenarios_reported(batched):
    st = np.asarray(batched.status)
    assert st.tolist() == [W.OK, W.NONFINITE, W.OK, W.ERROR_BOUND]
    tf = np.asarray(batched.t_fail)
    assert np.isinf(tf[[0, 2]]).all() and np.isfinite(tf[[1, 3]]).all()
    assert 0 < tf[1] <= T_FINAL and 0 < tf[3] <= T_FINAL
    assert batched.diverged.tolist() == [False, True, False, True]
    # frozen on the last finite state: nothing downstream is NaN
    for leaf in (batched.q, batched.qdot, batched.tau, *batched.metrics.values()):
        assert np.all(np.isfinite(np.asarray(leaf)))
    # after t_fail the state does not move
    k = int(round(tf[1] / 0.1))
    q1 = np.asarray(batched.q[1])
    assert np.all(q1[k - 1 :] == q1[k - 1])


def test_good_scenarios_equal_their_unbatched_runs(batched):
    for i in (0, 2):
        one = W.simulate(
            "circle", "smctd", None, BATCH[i], t_final=T_FINAL, div_bound=DIV, sat="smooth"
        )
        assert int(one.status) == W.OK
        for k, v in one.metrics.items():
            np.testing.assert_allclose(
                np.asarray(batched.metrics[k][i]), np.asarray(v), rtol=2e-5, atol=1e-6, err_msg=k
            )
        np.testing.assert_allclose(
            np.asarray(batched.q[i]), np.asarray(one.q), rtol=1e-5, atol=1e-6
        )
        np.testing.assert_allclose(
            np.asarray(batched.tau[i]), np.asarray(one.tau), rtol=1e-4, atol=1e-5
        )


def test_batch_summary_excludes_and_counts(batched):
    s = batch_summary(batched)
    assert int(s["n_scenarios"]) == 4 and int(s["n_diverged"]) == 2
    assert int(s["n_nonfinite"]) == 1 and int(s["n_error_bound"]) == 1
    for k, v in batched.metrics.items():
        np.testing.assert_allclose(
            float(s[k]), np.mean(np.asarray(v)[[0, 2]]), rtol=1e-6, err_msg=k
        )
    # not averaged away: the diverged scenario's metrics would change the plain mean
    assert float(s["avg_path_err_mm"]) != pytest.approx(
        float(np.mean(batched.metrics["avg_path_err_mm"]))
    )


def test_batch_summary_shapes_and_all_diverged():
    m = {"avg_path_err_mm": jnp.asarray([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])}
    r = W.SimResult(m, jnp.asarray([[0, 1, 0], [2, 2, 1]], jnp.int32), jnp.zeros((2, 3)))
    s = batch_summary(r)
    np.testing.assert_allclose(s["avg_path_err_mm"][0], 2.0)
    assert np.isnan(float(s["avg_path_err_mm"][1]))
    assert s["n_diverged"].tolist() == [1, 3] and s["n_error_bound"].tolist() == [0, 2]
    one = W.SimResult(
        {"avg_path_err_mm": jnp.asarray(7.0)}, jnp.asarray(0, jnp.int32), jnp.asarray(jnp.inf)
    )
    s1 = batch_summary(one)
    assert float(s1["avg_path_err_mm"]) == 7.0 and int(s1["n_scenarios"]) == 1
    # traceable
    assert float(jax.jit(lambda r: batch_summary(r)["avg_path_err_mm"][0])(r)) == 2.0


def test_finite_grad_gate_zeroes_only_non_finite():
    def f(x):
        return jnp.sum(finite_grad(x) * jnp.asarray([1.0, jnp.inf, 2.0]))

    g = jax.grad(f)(jnp.ones(3))
    assert g.tolist() == [1.0, 0.0, 2.0]
    assert float(finite_grad(jnp.asarray(3.0))) == 3.0


@pytest.mark.slow
def test_gradient_of_batch_not_poisoned_by_nonfinite_scenario():
    """With the per-scenario gate, d(mean over OK scenarios)/d(lam) of a batch holding a
    NONFINITE scenario equals the gradient of the batch without it."""
    nom = W.RobotParams.drishti()
    ref = W.paths.get("circle").sample(nom, 1.0, 0.1)
    spec = W.Spec(save=False)

    def loss(lam, scs):
        g = W.gains()._replace(lam=lam)
        n = scs.tau_max.shape[0]
        gb = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n,) + x.shape), g)
        run = jax.vmap(
            lambda g, sc: W.closed_loop(
                W.Problem.from_reference(ref, nom, spec, div_bound=DIV), nom, finite_grad(g), sc
            )
        )
        return batch_summary(run(gb, scs))["avg_path_err_mm"]

    vg = jax.jit(jax.value_and_grad(loss))
    lam = jnp.full(5, 2.0)
    v_bad, g_bad = vg(lam, S.stack([GOOD, STIFF]))
    v_ok, g_ok = vg(lam, S.stack([GOOD, GOOD]))
    assert np.all(np.isfinite(np.asarray(g_bad))) and np.any(np.asarray(g_bad) != 0)
    np.testing.assert_allclose(float(v_bad), float(v_ok), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(g_bad), np.asarray(g_ok), rtol=1e-4, atol=1e-7)
