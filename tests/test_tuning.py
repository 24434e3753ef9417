"""The tuning layer: parameterisation, objective, FD gradients, NaN safety, resume, CLI.

Short horizons (3 s) and tiny batches; the compiled step functions are plain ``jax.jit``
functions of pytrees, so tests with equal configurations reuse them.
"""

import json
import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import one_line_error, run_cli, small_problem, small_tune

import wmr_jax
import wmr_jax.io
from tuning.autotune import Scenarios, tune
from tuning.store import checkpoint
from tuning.tuners import CMA, LBFGS, Adam, Grid, Objective, RandomSearch, Stopping
from tuning.tuners.base import Context
from tuning.tuners.objective import gains_loss
from tuning.tuners.parameterize import Bounds, Parameterization, parse_bounds


# ------------------------------------------------------------------------- parameterisation
def test_parameterization_keeps_gains_positive_and_bounded():
    b = Bounds(lam=(0.1, 20.0), psi=(0.01, 10.0), eps=(0.002, 1.0))
    p = Parameterization("smctd", bounds=b)
    assert p.dim == 15
    z = jnp.asarray(np.random.default_rng(0).normal(scale=30.0, size=(64, 15)))
    g = p.to_gains(z)
    for k in ("lam", "psi", "eps"):
        a = np.asarray(getattr(g, k))
        lo, hi = getattr(b, k)
        assert np.all(a >= lo * (1 - 1e-6)) and np.all(a <= hi * (1 + 1e-6))
    g0 = wmr_jax.gains(lam=[1.0, 2.0, 3.0, 4.0, 5.0], psi=0.3, eps=0.05)
    back = p.to_gains(p.from_gains(g0))
    for k in ("lam", "psi", "eps", "w"):
        np.testing.assert_allclose(
            np.asarray(getattr(back, k)), np.asarray(getattr(g0, k)), rtol=1e-5
        )
    assert Parameterization("tdc").dim == 10
    pw = Parameterization("smctd", tune_w=True)
    assert pw.dim == 18
    gw = pw.to_gains(jnp.zeros(18))
    assert np.asarray(gw.w)[0] == 1.0 and np.asarray(gw.w)[1] == 1.0
    u = p.to_gains(jnp.asarray(p.uniform_z(2.5, 0.7, 0.04)))
    np.testing.assert_allclose(np.asarray(u.lam), 2.5, rtol=1e-5)
    np.testing.assert_allclose(np.asarray(u.eps), 0.04, rtol=1e-5)


def test_parameterization_is_a_pytree_with_static_layout():
    p = Parameterization("smctd", bounds=Bounds(lam=[0.1, 20]))  # a list is normalised
    leaves, tree = jax.tree_util.tree_flatten(p)
    assert len(leaves) == 4  # the base gains only
    assert jax.tree_util.tree_unflatten(tree, leaves).bounds == p.bounds
    hash(p.bounds)
    traces = []

    @jax.jit
    def f(param, z):
        traces.append(1)
        return param.to_gains(z).lam

    f(p, jnp.zeros(15))
    f(Parameterization("smctd", bounds=Bounds(lam=(0.1, 20.0))), jnp.ones(15))
    assert len(traces) == 1  # equal layouts: one trace
    f(Parameterization("smctd", bounds=Bounds(lam=(0.2, 20.0))), jnp.ones(15))
    assert len(traces) == 2  # other bounds: retraced


def test_parse_bounds():
    b = parse_bounds("lam=0.2:30, eps=0.001:2")
    assert b.lam == (0.2, 30.0) and b.eps == (0.001, 2.0) and b.psi == Bounds().psi
    for bad in ("lam=3:1", "foo=1:2", "lam=1", "lam=a:b", "eps=-1:2"):
        with pytest.raises(ValueError):
            parse_bounds(bad)


# ------------------------------------------------------------------------------ objective
def _fake(values, status=None, tv=None, en=None):
    v = np.asarray(values, float)
    m = {k: v for k in ("avg_path_err_mm", "rms_path_err_mm", "max_path_err_mm")}
    m["torque_tv"] = np.asarray(tv if tv is not None else np.ones_like(v), float)
    m["control_energy"] = np.asarray(en if en is not None else 2 * np.ones_like(v), float)
    st = np.zeros(v.shape, np.int32) if status is None else np.asarray(status, np.int32)
    return m, st


@pytest.mark.parametrize(
    "reduce,alpha,expect",
    [("mean", 0.2, 2.5), ("max", 0.2, 4.0), ("cvar", 0.5, 3.5), ("cvar", 0.2, 4.0)],
)
def test_objective_reductions(reduce, alpha, expect):
    m, st = _fake([1.0, 4.0, 2.0, 3.0])
    obj = Objective(reduce=reduce, cvar_alpha=alpha, tv_budget=None)
    assert float(obj(m, st)) == pytest.approx(expect)  # numpy input
    assert float(
        jax.jit(obj.__call__)(jax.tree_util.tree_map(jnp.asarray, m), jnp.asarray(st))
    ) == pytest.approx(expect)  # traced


def test_objective_penalties_and_divergence():
    m, st = _fake([1.0, 3.0], status=[0, 2], tv=[1.0, 3.0], en=[4.0, 6.0])
    obj = Objective(tv_weight=0.5, energy_weight=0.1, div_penalty_mm=100.0, tv_budget=None)
    want = (1.0 + 103.0) / 2 + 0.5 * 2.0 + 0.1 * 5.0
    assert float(obj(m, st)) == pytest.approx(want)
    for bad in (
        dict(reduce="median"),
        dict(tv_weight=-1.0),
        dict(cvar_alpha=0.0),
        dict(tv_weight=True),
        dict(metric="p99"),
        dict(train_substeps=0),
        dict(train_substeps=2.5),
        dict(train_substeps=True),
    ):
        with pytest.raises(ValueError, match="Objective"):
            Objective(**bad)


def test_training_at_fewer_substeps_is_the_same_problem_to_integration_error():
    """The training loss runs 4 RK4 substeps per control period: the same reference,
    controller instants and plant (with train_substeps = the problem's, the loss is the
    problem's exactly), and at 4 substeps the loss differs from 10 by RK4 error only."""
    prob = small_problem().with_spec(sat="hard")
    batch, _, _ = Scenarios(n_train=2, n_heldout=1, seed=3).batches(prob.t_final)
    prob = prob.with_slots(batch).for_batch(batch)
    g = wmr_jax.gains(lam=[3.0] * 5, psi=[1.0] * 5, eps=[0.2] * 5)
    fine, coarse = Objective(tv_budget=None, train_substeps=None), Objective(tv_budget=None)
    assert coarse.training(prob).spec == prob.spec._replace(substeps=4)
    assert coarse.training(prob).ref is prob.ref
    assert Objective(train_substeps=20).training(prob) is prob  # never more than the problem's
    exact = float(gains_loss(prob, fine, g, batch))
    assert float(gains_loss(prob, Objective(tv_budget=None, train_substeps=10), g, batch)) == exact
    four = float(gains_loss(prob, coarse, g, batch))
    one = float(gains_loss(prob, Objective(tv_budget=None, train_substeps=1), g, batch))
    assert four != exact and abs(four - exact) <= 1e-3 * exact, (four, exact)
    assert abs(one - exact) > abs(four - exact)  # the error falls with the step


# ------------------------------------------------------------------------------ gradients
@pytest.mark.slow
def test_objective_gradient_matches_central_fd_float64(x64):
    """d loss / d gain for all 15 gains vs central differences (float64, 3 s horizon)."""
    prob = small_problem()
    batch, _, _ = Scenarios(n_train=2, n_heldout=1, seed=3).batches(prob.t_final)
    obj = Objective(tv_weight=0.05, energy_weight=0.01, tv_budget=None)  # no reference TV here
    g0 = wmr_jax.gains(
        lam=[2.0, 2.5, 1.5, 0.5, 0.7], psi=[0.5, 0.8, 0.3, 0.2, 0.1], eps=[0.1, 0.2, 0.3, 0.5, 0.4]
    )
    x0 = jnp.concatenate([g0.lam, g0.psi, g0.eps])
    assert x0.dtype == jnp.float64

    def f(x):
        return gains_loss(prob, obj, wmr_jax.Gains(x[:5], x[5:10], x[10:], g0.w), batch)

    grad = np.asarray(jax.jit(jax.grad(f))(x0))
    fj = jax.jit(f)
    fd = np.empty(15)
    for i in range(15):
        h = 1e-5 * float(x0[i])
        fd[i] = (float(fj(x0.at[i].add(h))) - float(fj(x0.at[i].add(-h)))) / (2 * h)
    rel = np.abs(grad - fd) / np.maximum(np.abs(fd), 1e-12)
    assert np.all(np.abs(fd) > 0)
    assert rel.max() <= 1e-4, (rel, grad, fd)


@pytest.mark.slow
# ----------------------------------------------------------------------------- NaN safety
def test_nonfinite_gradient_never_reaches_parameters():
    prob = small_problem()
    batch, _, _ = Scenarios(n_train=2, n_heldout=1).batches(prob.t_final)
    param = Parameterization("smctd")
    ctx = Context(prob, Objective(tv_budget=None), param, batch, 6, 0)
    m = Adam().build(ctx)
    z0 = param.from_gains(wmr_jax.gains())
    state, info = m.step(m.init(z0), 0)
    assert info.nonfinite == 0 and math.isfinite(info.train)
    z1 = np.asarray(state[0])
    assert not np.allclose(z1, np.asarray(z0))
    # poison the reference: the loss and gradient are NaN; the step must not apply them
    ref = prob.ref._replace(qdd=prob.ref.qdd * jnp.nan)
    mb = Adam().build(ctx._replace(problem=prob._replace(ref=ref)))
    state2, info2 = mb.step(state, 1)
    assert info2.nonfinite == 1 and math.isnan(info2.train)
    z2 = np.asarray(state2[0])
    assert np.all(np.isfinite(z2))
    np.testing.assert_allclose(z2, 0.5 * (z1 + np.asarray(z0)), rtol=1e-6)  # halved retry
    leaves2, leaves = jax.tree_util.tree_leaves(state2[2]), jax.tree_util.tree_leaves(state[2])
    for a, b in zip(leaves2, leaves, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))  # state untouched


# ------------------------------------------------------------------- harness, outputs, resume
class _Kill(Exception):
    pass


@pytest.mark.slow
def test_resume_after_kill_matches_uninterrupted_run(tmp_path):
    kw = dict(steps=6, seed=1, eval_every=2, checkpoint_every=2)
    full = tune(**small_tune(out=str(tmp_path / "full"), **kw))

    def kill(k, info, held):
        if k == 2:  # dies after step 2; the last checkpoint holds steps 0-1
            raise _Kill

    out = str(tmp_path / "killed")
    with pytest.raises(_Kill):
        tune(**small_tune(out=out, callback=kill, **kw))
    _, h, _ = checkpoint.load(os.path.join(out, checkpoint.FILENAME))
    assert int(h["k_next"]) == 2
    res = tune(**small_tune(out=out, resume=True, **kw))
    for k in wmr_jax.Gains._fields:
        np.testing.assert_array_equal(
            np.asarray(getattr(res.gains, k)), np.asarray(getattr(full.gains, k))
        )
    np.testing.assert_array_equal(res.history[:, 1:4], full.history[:, 1:4])
    # outputs
    for f in ("gains.json", "history.csv", "report.json", "run.json", "test_metrics.npz"):
        assert os.path.exists(os.path.join(out, f))
    g = wmr_jax.io.load_gains(os.path.join(out, "gains.json"))
    np.testing.assert_allclose(np.asarray(g.lam), np.asarray(res.gains.lam), rtol=1e-6)
    with open(os.path.join(out, "history.csv")) as f:
        head = f.readline().strip().split(",")
        rows = f.readlines()
    assert head[:5] == ["step", "train_loss", "heldout_loss", "grad_norm", "time_s"]
    assert head[7:] == res.report["config"]["search"]["names"] and len(head) == 7 + 15
    assert len(rows) == 6
    last = [float(x) for x in rows[-1].split(",")[7:12]]  # the last step's lam
    assert all(0.05 <= v <= 50.0 for v in last)
    rep = json.load(open(os.path.join(out, "report.json")))
    for k in (
        "test_default",
        "test_tuned",
        "improvement",
        "wall_clock_s",
        "simulations",
        "config",
        "environment",
    ):
        assert k in rep
    assert rep["simulations"] == 6 * 2
    # a different configuration must not resume from this run directory
    with pytest.raises(ValueError, match="different"):
        tune(**small_tune(out=out, resume=True, **dict(kw, seed=2)))


@pytest.mark.slow
def test_load_run_returns_the_result(tmp_path):
    out = str(tmp_path / "r")
    res = tune(**small_tune(out=out, steps=2))
    back = __import__("tuning").load_run(out)
    np.testing.assert_array_equal(np.asarray(back.gains.eps), np.asarray(res.gains.eps))
    np.testing.assert_allclose(back.history[:, :4], res.history[:, :4], rtol=1e-5)
    np.testing.assert_array_equal(
        back.test_tuned["avg_path_err_mm"], res.test_tuned["avg_path_err_mm"]
    )
    assert back.table == res.table


def test_early_stopping_on_heldout():
    res = tune(**small_tune(steps=6, eval_every=1, patience=1, min_delta=0.99))
    assert res.report["stop_reason"] == "early stopping"
    assert res.history.shape[0] == 2  # step 0 sets the best, step 1 does not improve by 99 %


@pytest.mark.slow
def test_cma_resume_replays_generations(tmp_path):
    pytest.importorskip("cma")
    kw = dict(steps=4, seed=0, eval_every=1, checkpoint_every=1, tuner=CMA(popsize=4))
    full = tune(**small_tune(**kw))

    def kill(k, info, held):
        if k == 1:
            raise _Kill

    out = str(tmp_path / "cma")
    with pytest.raises(_Kill):
        tune(**small_tune(out=out, callback=kill, **kw))
    res = tune(**small_tune(out=out, resume=True, **kw))
    np.testing.assert_array_equal(np.asarray(res.gains.eps), np.asarray(full.gains.eps))
    assert res.report["simulations"] == 4 * 4 * 2


@pytest.mark.slow
def test_random_and_grid_stay_in_bounds():
    for cfg in (RandomSearch(popsize=3), Grid(popsize=3)):
        res = tune(**small_tune(steps=2, tuner=cfg))
        assert res.report["simulations"] == 2 * 3 * 2
        wmr_jax.controllers.validate_gains(res.gains)
        # the start is a candidate too: never worse than the default on the held-out batch
        assert res.report["heldout_loss_tuned"] <= res.report["heldout_loss_default"]
        if (
            cfg.name == "grid"
            and res.report["heldout_loss_tuned"] < res.report["heldout_loss_default"]
        ):
            for k in ("lam", "psi", "eps"):
                a = np.asarray(getattr(res.gains, k))
                np.testing.assert_allclose(a, a[0], rtol=1e-5)  # all coordinates equal


@pytest.mark.slow
def test_lbfgs_runs_and_counts_linesearch_rollouts():
    res = tune(**small_tune(steps=3, tuner=LBFGS()))
    h = res.history
    assert np.all(np.isfinite(h[:, 1]))
    assert h[-1, 1] <= h[0, 1]  # a line search never increases the loss
    assert res.report["simulations"] >= 3 * 2  # >= one gradient per step
    assert res.report["simulations"] == 2 * res.report["gradient_evaluations"]


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["smc", "tdc"])
def test_tune_other_controllers(controller):
    res = tune(**small_tune(controller=controller))
    assert res.report["controller"] == controller
    assert np.all(np.isfinite(res.history[:, 1]))
    if controller == "tdc":
        np.testing.assert_array_equal(np.asarray(res.gains.psi), np.asarray(wmr_jax.gains().psi))


# -------------------------------------------------------------------------------------- CLI
def test_cli_bad_input_exits_2(tmp_path, capsys):
    base = ["tune", "--out", str(tmp_path / "o"), "--t-final", "3", "--quiet"]
    for argv in (
        base + ["--path", "square"],
        base + ["--method", "sgd"],
        base + ["--steps", "0"],
        base + ["--scenarios", "-3"],
        base + ["--heldout", "x"],
    ):
        rc, _, err = run_cli(argv, capsys)
        assert rc == 2 and len(err.strip().splitlines()) == 1
    shape = tmp_path / "shape.json"
    shape.write_text(json.dumps({"lam": [1, 2, 3], "psi": 0.5, "eps": 0.5}))
    assert "5 values" in one_line_error(capsys, base + ["--init", str(shape)])
    neg = tmp_path / "neg.json"
    neg.write_text(json.dumps({"lam": 2.0, "psi": 0.5, "eps": -0.5}))
    assert "positive" in one_line_error(capsys, base + ["--init", str(neg)])
    assert "bounds" in one_line_error(capsys, base + ["--bounds", "lam=5:1"])
    assert "--lr" in one_line_error(capsys, base + ["--method", "cma", "--lr", "0.1"])


def test_missing_cma_gives_clear_error(monkeypatch):
    import builtins

    real = builtins.__import__

    def fake(name, *a, **k):
        if name == "cma":
            raise ImportError("no cma")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", fake)
    with pytest.raises(ValueError, match="optional package 'cma'"):
        tune(**small_tune(steps=1, tuner="cma"))


def test_api_rejects_bad_arguments():
    bad = [
        lambda: tune(**small_tune(tuner="sgd")),
        lambda: tune(problem="circle"),
        lambda: Scenarios(n_train=0),
        lambda: Scenarios("heavy"),
        lambda: Scenarios(n_heldout=True),
        lambda: Stopping(steps=-1),
        lambda: Adam(lr=-1.0),
        lambda: Adam(bogus=1),
        lambda: CMA(popsize=-2),
        lambda: wmr_jax.Problem.build("square"),
    ]
    for f in bad:
        with pytest.raises((ValueError, TypeError)):
            f()


@pytest.mark.slow
def test_default_problem_improves_at_least_5x(tmp_path):
    """The front door: circle, paper payload distribution, default budget (about 1-3 min)."""
    res = tune(run=__import__("tuning").RunOptions(out=str(tmp_path / "d"), progress=False))
    rep = res.report
    assert rep["test_tuned"]["diverged"] == 0
    assert rep["improvement"]["factor"] >= 5.0, rep["improvement"]
