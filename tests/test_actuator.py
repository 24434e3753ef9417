"""The actuator model (input delay, first-order torque lag, rate limit) tested against
physics: analytic motions of the plant under a command step, an independently built
one-period-late loop, today's loop when everything is off, gradients against central
finite differences (float64), and bad values."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import plant_rhs

import wmr_jax as W
from wmr_jax import controllers as C
from wmr_jax.controllers.base import Obs, RefSample
from wmr_jax.model import scenario as S
from wmr_jax.model.actuator import Actuator, response
from wmr_jax.model.disturbances import measure
from wmr_jax.model.dynamics import reduced_inertia
from wmr_jax.model.integrate import rk4_substeps
from wmr_jax.model.plant import make_plant, qdot_at

pytestmark = pytest.mark.usefixtures("x64")
U = 2.0  # N m on each wheel


def _straight(act, dt=0.05, steps=8, substeps=10):
    """Ideal symmetric robot from rest under the command step U on both wheels: it drives
    straight, both wheels with etad = tau_applied / (h11 + h12)."""
    p = W.RobotParams.drishti()
    sc = S.nominal()._replace(actuator=act)
    res = W.simulate_open_loop(p, jnp.full((steps, 2), U), dt, substeps=substeps, scenario=sc)
    h11, h12, _ = reduced_inertia(p)
    return res, float(h11 + h12), float(p.r)


@pytest.mark.slow
def test_lag_step_response_is_the_exponential():
    L = 0.03
    errs = []
    for sub in (5, 10):
        res, H, r = _straight(Actuator.make(0.0, L), substeps=sub)
        t = np.asarray(res.t)
        eta = U / H * (t - L * (1.0 - np.exp(-t / L)))  # integral of U (1 - e^{-t/L}) / H
        errs.append(np.max(np.abs(np.asarray(res.qdot[:, 3]) - eta)))
        np.testing.assert_allclose(res.qdot[:, 4], res.qdot[:, 3], rtol=1e-12)  # straight
        np.testing.assert_allclose(res.qdot[:, 2], 0.0, atol=1e-12)
    assert errs[1] < 1e-6 * U / H
    assert errs[0] / errs[1] > 10  # RK4's fourth order on the exponential forcing


@pytest.mark.slow
@pytest.mark.parametrize("delay", [0.0137, 0.05, 0.0])
def test_delay_shifts_the_step_exactly(delay):
    """With a pure delay the wheel rate is piecewise linear, U/H (t - d)^+, and the path
    quadratic; RK4 integrates both exactly when the kink is a step boundary, so the split
    substep reproduces them to round-off for a delay off the substep grid."""
    res, H, r = _straight(Actuator.make(delay, 0.0), substeps=3)
    t = np.asarray(res.t)
    s = np.maximum(t - delay, 0.0)
    np.testing.assert_allclose(res.qdot[:, 3], U / H * s, rtol=0, atol=1e-13)
    np.testing.assert_allclose(res.q[:, 0], r * U / H * s**2 / 2, rtol=0, atol=1e-13)


def test_rate_limit_and_lag_closed_form_against_the_ode():
    """response() against explicit small-step integration of
    d tau/dt = clip((u - tau)/L, -R, R), for the cases ramp-then-exponential, exponential
    only, pure ramp and pure lag."""
    cases = [
        (0.02, 50.0, 0.0, 3.0),
        (0.05, 500.0, 1.0, -1.0),
        (0.0, 40.0, -1.0, 2.5),
        (0.03, np.inf, 0.5, -2.0),
    ]
    for L, R, a0, u in cases:
        act = Actuator.make(0.0, L, R)
        n, T = 200000, 0.2
        dt = T / n
        tau, out = a0, []
        for i in range(n + 1):
            if i % 20000 == 0:
                out.append(tau)
            if L > 0:
                tau = tau + dt * np.clip((u - tau) / L, -R, R)
            else:
                tau = tau + np.clip(u - tau, -R * dt, R * dt)
        s = np.arange(11) * 20000 * dt
        got = np.asarray(response(act, jnp.asarray(u), jnp.asarray(a0), jnp.asarray(s)))
        np.testing.assert_allclose(got, out, atol=5e-4 * abs(u - a0))


def _one_period_late(p, sc, ref, g, substeps):
    """The loop with the controller one period late, built from the reference pieces:
    the command computed at t_k acts on [t_k+1, t_k+2)."""
    td = 0.1
    law = C.get("smctd")
    h = td / substeps
    plant = make_plant(p, sc)

    def body(carry, k):
        q, eta, cs, u_prev = carry
        qd = qdot_at(plant, ref.t[k], q, eta)
        qm, qdm = measure(sc.sensing, sc.key, q, qd, k, noise=False)
        rk = RefSample(ref.q[k], ref.qd[k], ref.qdd[k])
        u, cs = law.step(p, td, cs, Obs(qm, qdm, u_prev), rk, g)
        u = jnp.clip(u, -sc.tau_max, sc.tau_max)
        q1, eta1 = rk4_substeps(plant_rhs(p, sc, u_prev), ref.t[k], (q, eta), h, substeps)
        return (q1, eta1, cs, u), (q1, u)

    q0, eta0 = ref.q[0], ref.qd[0, 3:5]
    cs0 = law.init(p, td, Obs(q0, qdot_at(plant, ref.t[0], q0, eta0), jnp.zeros(2)))
    _, (qs, us) = jax.lax.scan(body, (q0, eta0, cs0, jnp.zeros(2)), jnp.arange(ref.t.shape[0] - 1))
    return jnp.concatenate([q0[None], qs]), us


@pytest.mark.slow
def test_delay_equal_to_td_is_the_controller_one_period_late():
    p = W.RobotParams.drishti()
    ref = W.circle().sample(p, 2.0, 0.1)
    sc = S.paper()._replace(tau_max=jnp.full(2, 6.0))
    g = W.gains()
    q_late, u_late = jax.jit(lambda: _one_period_late(p, sc, ref, g, 4))()
    late = sc._replace(actuator=Actuator.make(0.1, 0.0))
    res = W.closed_loop(W.Problem.from_reference(ref, p, W.Spec(substeps=4)), p, g, late)
    np.testing.assert_allclose(res.tau, u_late, rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.q, q_late, rtol=0, atol=1e-11)
    # and it is not today's loop (the delay matters)
    now = W.closed_loop(W.Problem.from_reference(ref, p, W.Spec(substeps=4)), p, g, sc)
    assert float(jnp.max(jnp.abs(now.q - res.q))) > 1e-5


@pytest.mark.slow
def test_everything_off_reproduces_todays_loop():
    p = W.RobotParams.drishti()
    ref = W.lawnmower().sample(p, 2.0, 0.1)
    sc = S.experiment(3, 2.0)
    assert W.Spec.for_scenario(sc).actuator is False
    f = jax.jit(W.closed_loop)
    off = f(W.Problem.from_reference(ref, p, W.Spec(substeps=3, actuator=False)), p, W.gains(), sc)
    on = f(W.Problem.from_reference(ref, p, W.Spec(substeps=3, actuator=True)), p, W.gains(), sc)
    np.testing.assert_allclose(on.q, off.q, rtol=0, atol=1e-13)
    np.testing.assert_allclose(on.tau, off.tau, rtol=0, atol=1e-11)
    for k, v in off.metrics.items():
        np.testing.assert_allclose(on.metrics[k], v, rtol=1e-11, err_msg=k)


@pytest.mark.slow
def test_evaluate_can_keep_the_actuator_path_for_a_batch_without_one():
    """``evaluate(..., actuator=True)`` (the stress grid's unstressed points) runs the
    actuator path at zero delay and lag: today's numbers to round-off; asking to drop an
    actuator a batch has is an error that names it."""
    from tuning.autotune import Scenarios

    prob = W.Problem.build("circle", "smctd", t_final=1.0, sat="hard")
    _, off, _ = Scenarios(n_train=1, n_heldout=3, actuator=False, seed=4).batches(1.0)
    _, on, _ = Scenarios(n_train=1, n_heldout=3, actuator=True, seed=4).batches(1.0)
    assert prob.for_batch(off).spec.actuator is False
    assert prob.for_batch(off, actuator=True).spec.actuator is True
    plain, st0 = W.evaluate(prob, W.gains(), off)
    kept, st1 = W.evaluate(prob, W.gains(), off, actuator=True)
    assert st0.tolist() == st1.tolist()
    for k, v in plain.items():
        np.testing.assert_allclose(kept[k], v, rtol=1e-10, atol=1e-12, err_msg=k)
    with pytest.raises(ValueError, match="actuator=False but the batch has an actuator"):
        prob.for_batch(on, actuator=False)


@pytest.mark.slow
def test_gradients_wrt_delay_and_lag_match_central_differences():
    p = W.RobotParams.drishti()
    ref = W.circle().sample(p, 2.0, 0.1)
    base = S.paper()
    spec = W.Spec(substeps=4, save=False, actuator=True)

    def loss(delay, lag):
        sc = base._replace(actuator=Actuator(delay, lag, jnp.asarray(jnp.inf)))
        m = W.closed_loop(W.Problem.from_reference(ref, p, spec), p, W.gains(lam=3.0), sc).metrics
        return m["avg_path_err_mm"] + 0.01 * m["torque_tv"]

    x = (jnp.asarray(0.037), jnp.asarray(0.021))
    g = jax.jit(jax.grad(loss, argnums=(0, 1)))(*x)
    f = jax.jit(loss)
    for a, h in ((0, 1e-5), (1, 1e-5)):
        xp, xm = list(x), list(x)
        xp[a], xm[a] = x[a] + h, x[a] - h
        fd = (f(*xp) - f(*xm)) / (2 * h)
        assert abs(float(fd)) > 1e-3  # the derivative is not trivially zero
        np.testing.assert_allclose(g[a], fd, rtol=1e-5)


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("delay", -0.01, "actuator.delay must be non-negative"),
        ("delay", np.nan, "actuator.delay must be finite"),
        ("tau_lag", -1e-3, "actuator.tau_lag must be non-negative"),
        ("tau_lag", np.inf, "actuator.tau_lag must be finite"),
        ("rate_max", 0.0, "actuator.rate_max must be positive"),
    ],
)
def test_bad_values_raise_naming_the_field(field, value, match):
    sc = S.paper()._replace(actuator=Actuator.off()._replace(**{field: jnp.asarray(value)}))
    with pytest.raises(ValueError, match=match):
        S.validate(sc)
    with pytest.raises(ValueError, match=match):
        W.simulate("circle", scenario=sc, t_final=0.2)


def test_delay_above_td_and_dropped_actuator_raise():
    sc = S.paper()._replace(actuator=Actuator.make(0.15, 0.0))
    with pytest.raises(ValueError, match=r"actuator.delay must be in \[0, td\]"):
        W.simulate("circle", scenario=sc, t_final=0.2)
    p = W.RobotParams.drishti()
    ref = W.circle().sample(p, 0.3, 0.1)
    with pytest.raises(ValueError, match=r"actuator.delay must be in \[0, td\]"):
        W.closed_loop(W.Problem.from_reference(ref, p), p, W.gains(), sc)
    with pytest.raises(ValueError, match="spec.actuator is False"):
        W.closed_loop(
            W.Problem.from_reference(ref, p, W.Spec(actuator=False)),
            p,
            W.gains(),
            sc._replace(actuator=Actuator.make(0.05)),
        )
    with pytest.raises(ValueError, match=r"actuator.delay must be in \[0, td\]"):
        W.simulate_open_loop(p, jnp.ones((3, 2)), 0.1, scenario=sc)
