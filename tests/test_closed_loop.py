"""The closed loop: tracking, batching (vmap == loop), jit == no-jit, in-scan metrics,
per-scenario divergence, open-loop API."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wmr_jax as W
from wmr_jax import Spec, closed_loop
from wmr_jax.model import scenario as S

pytestmark = pytest.mark.usefixtures("x64")


def test_smctd_tracks_consistent_circle_well_under_1mm():
    res = W.simulate("circle", "smctd", W.gains(eps=0.1), S.nominal(), metrics_from=5.0)
    assert not bool(res.diverged)
    assert float(res.metrics["max_path_err_mm"]) < 0.3
    # and the start-up transient is real but small
    full = W.simulate("circle", "smctd", W.gains(eps=0.1), S.nominal())
    assert 0.3 < float(full.metrics["max_path_err_mm"]) < 5.0


@pytest.mark.slow
def test_smc_with_exact_model_tracks_to_roundoff():
    """Nominal model == plant, ideal contact, start on the reference of the circle (whose
    wheel rates are constant, so a zero-order-held torque is exact): the computed-torque
    part of SMC is exact and the error stays at round-off (an analytic check of the
    allocation, the references and the integrator together). On the lawn mower the wheel
    accelerations vary within a hold interval, and ZOH alone leaves about a millimetre,
    first order in td."""
    res = W.simulate("circle", "smc", scenario=S.nominal())
    assert float(res.metrics["max_path_err_mm"]) < 1e-6
    lm = W.simulate("lawnmower", "smc", scenario=S.nominal())
    assert 0.1 < float(lm.metrics["max_path_err_mm"]) < 5.0
    fine = W.simulate("lawnmower", "smc", scenario=S.nominal(), td=0.025)
    ratio = float(lm.metrics["max_path_err_mm"]) / float(fine.metrics["max_path_err_mm"])
    assert 3.0 < ratio < 5.0  # td / 4 -> error / 4


def test_literal_circle_is_not_trackable():
    lit = W.simulate("circle", "smctd", scenario=S.nominal(), literal=True)
    ok = W.simulate("circle", "smctd", scenario=S.nominal())
    assert float(lit.metrics["avg_path_err_mm"]) > 20 * float(ok.metrics["avg_path_err_mm"])


@pytest.mark.slow
def test_metrics_in_scan_match_trajectory():
    res = W.simulate(
        "lawnmower", "smctd", scenario=S.experiment(seed=3, t_final=10.0), t_final=10.0
    )
    e = np.asarray(res.q - res.ref.q)[1:, :2] * 1e3
    ep = np.hypot(e[:, 0], e[:, 1])
    m = {k: float(v) for k, v in res.metrics.items()}
    np.testing.assert_allclose(m["avg_x_err_mm"], np.abs(e[:, 0]).mean(), rtol=1e-10)
    np.testing.assert_allclose(m["max_y_err_mm"], np.abs(e[:, 1]).max(), rtol=1e-10)
    np.testing.assert_allclose(m["avg_path_err_mm"], ep.mean(), rtol=1e-10)
    np.testing.assert_allclose(m["max_path_err_mm"], ep.max(), rtol=1e-10)
    tau = np.asarray(res.tau)
    np.testing.assert_allclose(m["torque_tv"], np.abs(np.diff(tau, axis=0)).sum(), rtol=1e-10)
    np.testing.assert_allclose(m["control_energy"], (tau**2).sum() * 0.1, rtol=1e-10)
    np.testing.assert_allclose(m["avg_path_err_pct"], ep.mean() / (10 * 2.4), rtol=1e-10)


@pytest.mark.slow
def test_vmap_over_scenarios_equals_loop():
    scs = [S.experiment(seed=i, t_final=4.0) for i in range(3)]
    batch = W.simulate("circle", "smctd", scenario=S.stack(scs), t_final=4.0)
    for i, sc in enumerate(scs):
        one = W.simulate("circle", "smctd", scenario=sc, t_final=4.0)
        np.testing.assert_allclose(batch.q[i], one.q, rtol=1e-12, atol=1e-12)
        for k in one.metrics:
            np.testing.assert_allclose(batch.metrics[k][i], one.metrics[k], rtol=1e-12, atol=1e-12)
    # the scenarios really differ
    assert float(jnp.std(batch.metrics["avg_path_err_mm"])) > 0


@pytest.mark.slow
def test_vmap_over_gains_and_scenarios():
    g = W.gains()
    gb = jax.tree_util.tree_map(lambda a, b: jnp.stack([a, b]), g, W.gains(lam=3.0, eps=0.2))
    scs = S.stack([S.paper(0), S.experiment(1, 4.0)])
    res = W.simulate("circle", "smctd", gb, scs, t_final=4.0)
    assert res.metrics["avg_path_err_mm"].shape == (2, 2)
    one = W.simulate(
        "circle", "smctd", W.gains(lam=3.0, eps=0.2), S.experiment(1, 4.0), t_final=4.0
    )
    np.testing.assert_allclose(
        res.metrics["avg_path_err_mm"][1, 1], one.metrics["avg_path_err_mm"], rtol=1e-12
    )


@pytest.mark.slow
def test_jit_equals_no_jit():
    p = W.RobotParams.drishti()
    ref = W.circle().sample(p, 0.3, 0.1)
    spec = Spec("smctd", "smooth", "weighted", 0.1, 1, True)
    sc = S.experiment(seed=2, t_final=0.3)
    args = (W.Problem.from_reference(ref, p, spec), p, W.gains(), sc)
    jitted = jax.jit(closed_loop)(*args)
    with jax.disable_jit():
        eager = closed_loop(*args)
    np.testing.assert_allclose(jitted.q, eager.q, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(
        jitted.metrics["avg_path_err_mm"], eager.metrics["avg_path_err_mm"], rtol=1e-12
    )


@pytest.mark.slow
def test_divergence_is_flagged_per_scenario_not_averaged():
    good = S.paper(0)
    bad = good._replace(friction=good.friction._replace(coulomb=jnp.asarray([40.0, 0.0])))
    res = W.simulate("circle", "smc", scenario=S.stack([good, bad, good]), t_final=10.0)
    status = np.asarray(res.status)
    assert list(status) == [W.OK, W.ERROR_BOUND, W.OK]
    assert np.isfinite(float(res.t_fail[1])) and not np.isfinite(float(res.t_fail[0]))
    for k, v in res.metrics.items():
        assert np.all(np.isfinite(np.asarray(v))), k
    one = W.simulate("circle", "smc", scenario=good, t_final=10.0)
    np.testing.assert_allclose(
        res.metrics["avg_path_err_mm"][0], one.metrics["avg_path_err_mm"], rtol=1e-12
    )


@pytest.mark.slow
def test_gradient_wrt_gains_matches_finite_differences():
    p = W.RobotParams.drishti()
    ref = W.circle().sample(p, 3.0, 0.1)
    spec = Spec("smctd", "smooth", "weighted", 0.1, 4, False)
    sc = S.paper()

    def loss(lam, psi, eps):
        g = W.gains()._replace(lam=lam, psi=psi, eps=eps)
        return closed_loop(W.Problem.from_reference(ref, p, spec), p, g, sc).metrics[
            "avg_path_err_mm"
        ]

    x = (jnp.full(5, 2.0), jnp.full(5, 0.5), jnp.full(5, 0.5))
    grads = jax.jit(jax.grad(loss, argnums=(0, 1, 2)))(*x)
    f = jax.jit(loss)
    for a in range(3):
        for i in (0, 1, 2, 3):
            h = 1e-4  # central: truncation O(h^2) ~ 1e-8, well above round-off
            xp = list(x)
            xm = list(x)
            xp[a] = x[a].at[i].add(h)
            xm[a] = x[a].at[i].add(-h)
            fd = (f(*xp) - f(*xm)) / (2 * h)
            np.testing.assert_allclose(grads[a][i], fd, rtol=1e-4, atol=1e-8)


@pytest.mark.slow
def test_open_loop_shapes_and_input_checks():
    p = W.RobotParams.drishti()
    res = W.simulate_open_loop(p, jnp.ones((7, 2)), 0.05, substeps=2)
    assert res.q.shape == (8, 5) and res.qdot.shape == (8, 5) and res.lam.shape == (8, 3)
    with pytest.raises(ValueError, match="torques must have shape"):
        W.simulate_open_loop(p, jnp.ones((7, 3)), 0.05)
    with pytest.raises(ValueError, match="violates the constraints"):
        W.simulate_open_loop(p, jnp.ones((7, 2)), 0.05, qdot0=jnp.asarray([0.0, 1.0, 0, 0, 0]))
    with pytest.raises(ValueError, match="dt must be a positive"):
        W.simulate_open_loop(p, jnp.ones((7, 2)), 0.0)


@pytest.mark.slow
def test_float32_default_and_no_silent_downcast():
    with jax.enable_x64(False):
        res = W.simulate("circle", "smctd", t_final=1.0, save=False)
        assert res.metrics["avg_path_err_mm"].dtype == jnp.float32
        with pytest.warns(UserWarning, match="float64 input"):
            W.simulate_open_loop(W.RobotParams.drishti(), np.ones((3, 2)), 0.1)
    res = W.simulate("circle", "smctd", t_final=1.0, save=False)
    assert res.metrics["avg_path_err_mm"].dtype == jnp.float64


@pytest.mark.parametrize("controller", ["smctd", "smc"])
def test_weighted_allocation_removes_position_error_literal_does_not(controller):
    """docs/model.md: rows 4-5 of the 5-vector law see wheel-angle errors only, so a
    5 cm offset of the tracked point is never corrected; the weighted allocation removes it."""
    p = W.RobotParams.drishti()
    ref = W.circle().sample(p, W.circle().t_final, 0.1)
    q0 = ref.q[0].at[0].add(0.05)
    kw = dict(scenario=S.nominal(), q0=q0, metrics_from=15.0, ref=ref)
    weighted = W.simulate("circle", controller, alloc="weighted", **kw)
    literal = W.simulate("circle", controller, alloc="literal", **kw)
    assert float(weighted.metrics["max_path_err_mm"]) < 10.0
    assert float(literal.metrics["max_path_err_mm"]) > 40.0


def test_the_problem_initial_state_defaults_to_the_reference_start_and_is_used():
    p = W.RobotParams.drishti()
    ref = W.circle().sample(p, 0.5, 0.1)
    spec = Spec(substeps=2)
    sc = S.paper()
    new = closed_loop(W.Problem.from_reference(ref, p, spec), p, W.gains(), sc)
    q0 = ref.q[0] + jnp.asarray([0.01, 0, 0, 0, 0])
    start = closed_loop(
        W.Problem.from_reference(ref, p, spec, q0=ref.q[0], eta0=ref.qd[0, 3:5]), p, W.gains(), sc
    )
    moved = closed_loop(W.Problem.from_reference(ref, p, spec, q0=q0), p, W.gains(), sc)
    np.testing.assert_array_equal(np.asarray(new.q), np.asarray(start.q))
    assert float(jnp.max(jnp.abs(new.q - moved.q))) > 1e-4  # q0 was used


@pytest.mark.slow
def test_spec_for_scenario_sets_the_noise_flag_and_false_never_drops_noise():
    assert Spec.for_scenario(S.paper()).noise is False
    assert Spec.for_scenario(S.experiment(0, 2.0), substeps=3).noise is True
    assert Spec.for_scenario(S.stack([S.paper(), S.experiment(0, 2.0)])).noise is True
    p = W.RobotParams.drishti()
    ref = W.circle().sample(p, 0.3, 0.1)
    with pytest.raises(ValueError, match="scenario.sensing"):
        closed_loop(
            W.Problem.from_reference(ref, p, Spec(noise=False)), p, W.gains(), S.experiment(0, 2.0)
        )
    # quantisation alone (the encoders) keeps the sensing path: refused when False
    sn = S.experiment(0, 2.0).sensing
    quant_only = S.experiment(0, 2.0)._replace(
        sensing=sn._replace(noise_q=0 * sn.noise_q, noise_qd=0 * sn.noise_qd)
    )
    assert Spec.for_scenario(quant_only).noise is True
    with pytest.raises(ValueError, match="scenario.sensing"):
        closed_loop(W.Problem.from_reference(ref, p, Spec(noise=False)), p, W.gains(), quant_only)
    # zero noise and no quantisation: the noise-free path is the noisy path bit for bit
    sc = quant_only._replace(sensing=quant_only.sensing._replace(quant_q=0 * sn.quant_q))
    assert Spec.for_scenario(sc).noise is False
    f = jax.jit(closed_loop)
    a = f(W.Problem.from_reference(ref, p, Spec(noise=True)), p, W.gains(), sc)
    b = f(W.Problem.from_reference(ref, p, Spec(noise=False)), p, W.gains(), sc)
    np.testing.assert_array_equal(np.asarray(a.q), np.asarray(b.q))


def test_xla_cpu_flags_are_appended_unless_given_or_opted_out():
    from wmr_jax import xla

    env = {}
    assert xla.configure(env) == "--xla_cpu_use_fusion_emitters=false"
    env = {"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    assert xla.configure(env).split() == [
        "--xla_force_host_platform_device_count=2",
        "--xla_cpu_use_fusion_emitters=false",
    ]
    env = {"XLA_FLAGS": "--xla_cpu_use_fusion_emitters=true"}
    assert xla.configure(env) == "--xla_cpu_use_fusion_emitters=true"  # the user's choice
    env = {"WMR_JAX_NO_XLA_FLAGS": "1"}
    assert xla.configure(env) == "" and "XLA_FLAGS" not in env
