"""Payload-scheduled gains (tuning/tuners/schedule.py, tuning/scheduled.py): the
interpolation, K = 1 as fixed gains, the gradient of the scheduled loss against central
differences (float64), bad input, and the CLI flag."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import run_cli

import wmr_jax as W
from tuning.scheduled import tune_schedule
from tuning.tuners import Objective
from tuning.tuners import schedule as S
from tuning.tuners.objective import Data, z_loss
from tuning.tuners.parameterize import Parameterization
from tuning.tuners.scenarios import Scenarios


def _schedule(k=4, seed=0):
    rng = np.random.default_rng(seed)
    g = W.gains()
    leaves = {
        f: jnp.asarray(np.asarray(getattr(g, f)) * np.exp(rng.normal(0, 0.5, (k, 5))))
        for f in ("lam", "psi", "eps")
    }
    gains = W.Gains(**leaves, w=jnp.broadcast_to(jnp.asarray(g.w), (k, 5)))
    return S.GainSchedule(jnp.asarray(S.knots_for((0.0, 12.0), k)), gains)


def test_gains_at_is_exact_at_knots_and_linear_in_log_gain_between():
    sch = _schedule(4)
    at_ = jax.jit(S.gains_at)  # one program per mass shape (eagerly: one per operation)
    kn = np.asarray(sch.knots)
    np.testing.assert_array_equal(kn, [0.0, 4.0, 8.0, 12.0])
    at = at_(sch, jnp.asarray(kn))  # (4, 5) leaves: the knots themselves
    for f in W.Gains._fields:
        np.testing.assert_array_equal(np.asarray(getattr(at, f)), np.asarray(getattr(sch.gains, f)))
    # between knots 1 and 2 (4 and 8 kg): log g linear in the mass
    m = jnp.asarray([4.0, 5.0, 6.0, 7.5, 8.0])
    lam = np.log(np.asarray(at_(sch, m).lam))
    lo, hi = np.log(np.asarray(sch.gains.lam)[1]), np.log(np.asarray(sch.gains.lam)[2])
    t = ((np.asarray(m) - 4.0) / 4.0)[:, None]
    np.testing.assert_allclose(lam, (1 - t) * lo + t * hi, rtol=1e-5, atol=1e-6)
    assert not np.allclose(lo, hi)  # the interval is not flat: the check means something
    # outside the range: held at the end knots; an untuned (constant) leaf stays exact
    out = at_(sch, jnp.asarray([-1.0, 20.0]))
    np.testing.assert_array_equal(np.asarray(out.eps)[0], np.asarray(sch.gains.eps)[0])
    np.testing.assert_array_equal(np.asarray(out.eps)[1], np.asarray(sch.gains.eps)[3])
    w = np.asarray(sch.gains.w)
    np.testing.assert_array_equal(np.asarray(at_(sch, m).w), np.broadcast_to(w[0], (5, 5)))


def test_gains_at_derivatives_at_equal_knots():
    """Every knot starts at the same gains: the derivative of the interpolated gain at
    fraction t of an interval is (1 - t) on its lower knot and t on its upper one."""
    g = W.gains()
    lam = jnp.tile(jnp.asarray(g.lam)[None], (3, 1))

    def f(lam):
        gains = W.Gains(lam, *(jnp.tile(jnp.asarray(x)[None], (3, 1)) for x in g[1:]))
        return S.gains_at(S.GainSchedule(jnp.asarray([0.0, 6.0, 12.0]), gains), 7.5).lam[0]

    d = np.asarray(jax.jit(jax.grad(f))(lam))[:, 0]
    np.testing.assert_allclose(d, [0.0, 0.75, 0.25], rtol=1e-5, atol=1e-7)


def test_k1_is_fixed_gains_at_every_mass():
    g = W.gains()
    sch = S.GainSchedule(
        jnp.asarray(S.knots_for((0.0, 12.0), 1)), jax.tree.map(lambda x: x[None], g)
    )
    at = S.gains_at(sch, jnp.asarray([0.0, 3.3, 12.0, 50.0]))
    for f in W.Gains._fields:
        np.testing.assert_array_equal(np.asarray(getattr(at, f)), np.tile(getattr(g, f), (4, 1)))


def _batch(n=4, t_final=0.6):
    dist = W.Distribution(t_final=t_final)
    return W.model.distributions.sample(dist, jax.random.PRNGKey(3), n)[0]


@pytest.mark.slow  # compiles a closed loop (and its gradient)
def test_scheduled_closed_loop_with_k1_reproduces_simulate_batch():
    prob = W.Problem.build("circle", "smctd", t_final=0.6, substeps=2)
    batch = _batch()
    prob = prob.for_batch(batch)
    g = W.gains(lam=3.0, psi=0.7, eps=0.4)
    sch = S.GainSchedule(jnp.asarray([6.0]), jax.tree.map(lambda x: x[None], g))
    per = S.gains_at(sch, S.carried_mass(batch))
    a = jax.jit(S.simulate_scheduled)(prob, per, batch)
    b = jax.jit(W.simulate_batch)(prob, g, batch)
    assert np.all(np.asarray(b.status) == 0)
    for key in ("avg_path_err_mm", "max_path_err_mm", "torque_tv"):
        x, y = np.asarray(a.metrics[key]), np.asarray(b.metrics[key])
        assert np.all(y > 0), key
        np.testing.assert_allclose(x, y, rtol=2e-5, err_msg=key)


@pytest.mark.slow  # compiles a closed loop (and its gradient)
def test_gradient_of_the_scheduled_loss_against_central_differences():
    with jax.enable_x64(True):
        prob = W.Problem.build("circle", "smctd", t_final=0.6, substeps=2, sat="smooth")
        batch = _batch(3)
        # masses at, between and beyond the knots so every knot's gains are used
        pl = batch.scenario.payload
        pl = pl._replace(mass=pl.mass.at[:, 0].set(jnp.asarray([1.0, 7.0, 11.5])))
        batch = batch._replace(scenario=batch.scenario._replace(payload=pl))
        prob = prob.for_batch(batch)
        par = S.Scheduled(Parameterization(), (0.0, 6.0, 12.0), smooth=0.5)
        rng = np.random.default_rng(1)
        z0 = jnp.asarray(par.from_gains(W.gains()) + rng.normal(0, 0.3, par.dim))
        data = Data(batch)
        obj = Objective(tv_budget=None)

        def f(z):
            return z_loss(z, prob, par, obj, data)

        g = np.asarray(jax.jit(jax.grad(f))(z0))
        dirs = np.vstack([np.eye(par.dim)[[0, 17, 44]], rng.normal(size=(2, par.dim))])
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        h = 1e-5
        pts = jnp.concatenate([z0 + h * dirs, z0 - h * dirs])
        v = np.asarray(jax.jit(jax.vmap(f))(pts))
        fd = (v[: len(dirs)] - v[len(dirs) :]) / (2 * h)
        assert par.prior(z0) > 0 and np.linalg.norm(g) > 0
        np.testing.assert_allclose(dirs @ g, fd, rtol=1e-5, atol=1e-8 * np.abs(g).max())


def _fixed_mass():
    return Scenarios(distribution=W.Distribution(payload_mass=(5.0, 5.0)))


@pytest.mark.parametrize(
    "call,text",
    [
        (lambda: S.knots_for((0.0, 12.0), 0), "K must be an integer >= 1"),
        (lambda: S.knots_for((0.0, 12.0), 2.5), "K must be an integer >= 1"),
        (lambda: S.knots_for((5.0, 5.0), 3), "is empty"),
        (lambda: S.knots_for((8.0, 2.0), 1), "0 <= lo <= hi"),
        (lambda: S.knots_for("nonsense", 2), "(lo, hi) pair"),
        (lambda: S.Scheduled(Parameterization(), (0.0, 0.0)), "increasing"),
        (lambda: S.Scheduled(Parameterization(), (0.0, 1.0), smooth=-1.0), "smooth"),
        (lambda: S.schedule_from_dict({"knots_kg": [1.0, 0.0]}), "increasing"),
        (lambda: S.schedule_from_dict({"knots_kg": [0.0], "lam": [[1] * 4]}), "lam"),
        (lambda: tune_schedule(knots=0), "K must be an integer >= 1"),
        (lambda: tune_schedule(tuner="grid"), "adam, lbfgs, cma or random"),
        (lambda: tune_schedule(None, _fixed_mass(), knots=3), "[5, 5] kg is empty"),
    ],
)
def test_bad_schedules_are_refused_naming_the_problem(call, text):
    with pytest.raises(ValueError) as e:
        call()
    assert text in str(e.value)


def test_k1_point_is_the_fixed_parameterisation_and_the_prior_vanishes():
    inner = Parameterization()
    par = S.Scheduled(inner, (6.0,))
    z = inner.from_gains(W.gains(lam=2.0))
    sch = par.to_schedule(par.from_gains(W.gains(lam=2.0)))
    lam = np.asarray(inner.to_gains(z).lam)
    np.testing.assert_allclose(np.asarray(sch.gains.lam)[0], lam, rtol=1e-6)
    assert float(par.prior(par.from_gains(W.gains()))) == 0.0
    p3 = S.Scheduled(inner, (0.0, 6.0, 12.0), smooth=1.0)
    flat = p3.from_gains(W.gains())
    assert float(p3.prior(flat)) == 0.0  # equal knots: no second difference
    assert p3.dim == 45 and len(p3.names) == 45 and p3.names[15] == "lam_x@6kg"


def test_classes_and_by_class():
    rows = S.by_class([0.5, 3.0, 11.9, 12.0], [0.0, 3.0, 6.0, 9.0, 12.0], {"e": [1, 2, 3, 5]})
    assert [r[2] for r in rows] == [1, 1, 0, 2]
    assert rows[3][3]["e"] == 4.0 and np.isnan(rows[2][3]["e"])


def test_cli_schedule_zero_is_refused(capsys):
    rc, out, err = run_cli(["tune", "--schedule", "0", "--out", "/nonexistent/x"], capsys)
    assert rc == 2
    assert "--schedule" in err and "Traceback" not in err


def test_cli_schedule_refuses_what_it_does_not_support(tmp_path, capsys):
    argv = ["tune", "--schedule", "2", "--pareto", "--t-final", "0.3", "--out", str(tmp_path / "o")]
    rc, out, err = run_cli(argv, capsys)
    assert rc == 2 and "--pareto" in err and "schedule" in err


@pytest.mark.slow
def test_cli_schedule_run_writes_a_schedule_that_reads_back(tmp_path, capsys):
    from tuning.scheduled import load_schedule

    out = tmp_path / "o"
    argv = ["tune", "--schedule", "3", "--t-final", "0.5", "--scenarios", "2", "--heldout", "4"]
    argv += ["--steps", "2", "--eval-every", "1", "--no-progress", "--out", str(out)]
    rc, text, err = run_cli(argv, capsys)
    assert rc == 0, err
    assert "payload-scheduled gains, K = 3 knots" in text and "scheduled" in text
    sch, meta = load_schedule(str(out / "gains.json"))
    assert sch.k == 3 and np.asarray(sch.gains.lam).shape == (3, 5)
    np.testing.assert_array_equal(np.asarray(sch.knots), [0.0, 6.0, 12.0])
    g, meta = W.io.load_gains_file(str(out / "gains.json"))  # still a gains file
    assert meta["schedule"]["knots_kg"] == [0.0, 6.0, 12.0]
    np.testing.assert_allclose(np.asarray(g.lam), np.asarray(sch.gains.lam)[1], rtol=1e-6)


def test_export_refuses_a_schedule(tmp_path, capsys):
    sch = _schedule(2)
    path = tmp_path / "gains.json"
    W.io.save_gains(str(path), W.gains(), controller="smctd", td=0.1, schedule=S.schedule_dict(sch))
    back = S.schedule_from_dict(W.io.load_gains_file(str(path))[1]["schedule"])
    np.testing.assert_allclose(np.asarray(back.gains.lam), np.asarray(sch.gains.lam), rtol=1e-6)
    rc, out, err = run_cli(["export", "--gains", str(path), "--format", "c"], capsys)
    assert rc == 2 and "scheduled on the payload mass" in err, err


def test_report_classes_span_the_distribution_range():
    from tuning.scheduled import class_edges

    np.testing.assert_array_equal(class_edges((2.0, 10.0), 1), [2.0, 4.0, 6.0, 8.0, 10.0])
    assert len(class_edges((0.0, 12.0), 10)) == 11
    np.testing.assert_array_equal(class_edges((5.0, 5.0), 1), [5.0, 6.0])
