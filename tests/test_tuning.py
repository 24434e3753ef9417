"""The tuning layer: parameterisation, objective, FD gradients, NaN safety, resume, CLI.

Short horizons (3 s) and tiny batches; the compiled step functions are cached by
configuration, so tests sharing SMALL reuse them.
"""
import json
import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wmr_jax
from tuning import api, checkpoint
from tuning import objective as O
from tuning import optimize as opt
from tuning.cli import main
from tuning.parameterize import Bounds, Parameterization, parse_bounds

SMALL = dict(path="circle", n_scenarios=2, n_heldout=2, t_final=3.0, progress=False)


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
    z0 = p.from_gains(g0)
    back = p.to_gains(z0)
    for k in ("lam", "psi", "eps", "w"):
        np.testing.assert_allclose(np.asarray(getattr(back, k)), np.asarray(getattr(g0, k)), rtol=1e-5)
    assert Parameterization("tdc").dim == 10
    pw = Parameterization("smctd", tune_w=True)
    assert pw.dim == 18
    gw = pw.to_gains(jnp.zeros(18))
    assert np.asarray(gw.w)[0] == 1.0 and np.asarray(gw.w)[1] == 1.0
    u = p.to_gains(jnp.asarray(p.uniform_z(2.5, 0.7, 0.04)))
    np.testing.assert_allclose(np.asarray(u.lam), 2.5, rtol=1e-5)
    np.testing.assert_allclose(np.asarray(u.eps), 0.04, rtol=1e-5)


def test_parse_bounds():
    b = parse_bounds("lam=0.2:30, eps=0.001:2")
    assert b.lam == (0.2, 30.0) and b.eps == (0.001, 2.0) and b.psi == Bounds().psi
    for bad in ("lam=3:1", "foo=1:2", "lam=1", "lam=a:b", "eps=-1:2"):
        with pytest.raises(ValueError):
            parse_bounds(bad)


# ------------------------------------------------------------------------------ objective
def _fake(values, status=None, tv=None, en=None):
    v = jnp.asarray(values, float)
    m = {k: v for k in ("avg_path_err_mm", "rms_path_err_mm", "max_path_err_mm")}
    m["torque_tv"] = jnp.asarray(tv if tv is not None else np.ones_like(values), float)
    m["control_energy"] = jnp.asarray(en if en is not None else 2 * np.ones_like(values), float)
    st = jnp.zeros(v.shape, jnp.int32) if status is None else jnp.asarray(status, jnp.int32)
    return wmr_jax.SimResult(m, st, jnp.full(v.shape, jnp.inf))


@pytest.mark.parametrize("reduce,alpha,expect", [("mean", 0.2, 2.5), ("max", 0.2, 4.0),
                                                 ("cvar", 0.5, 3.5), ("cvar", 0.2, 4.0)])
def test_objective_reductions(reduce, alpha, expect):
    res = _fake([1.0, 4.0, 2.0, 3.0])
    cfg = O.ObjectiveConfig(reduce=reduce, cvar_alpha=alpha)
    assert float(O.loss_from(res, cfg)) == pytest.approx(expect)
    assert O.loss_np(res.metrics, np.asarray(res.status), cfg) == pytest.approx(expect)


def test_objective_penalties_and_divergence():
    res = _fake([1.0, 3.0], status=[0, 2], tv=[1.0, 3.0], en=[4.0, 6.0])
    cfg = O.ObjectiveConfig(tv_weight=0.5, energy_weight=0.1, div_penalty_mm=100.0)
    want = (1.0 + 103.0) / 2 + 0.5 * 2.0 + 0.1 * 5.0
    assert float(O.loss_from(res, cfg)) == pytest.approx(want)
    assert O.loss_np(res.metrics, np.asarray(res.status), cfg) == pytest.approx(want)
    with pytest.raises(ValueError):
        O.ObjectiveConfig(reduce="median")
    with pytest.raises(ValueError):
        O.ObjectiveConfig(tv_weight=-1.0)


# ------------------------------------------------------------------------------ gradients
@pytest.mark.slow
def test_objective_gradient_matches_central_fd_float64(x64):
    """d loss / d gain for all 15 gains vs central differences (float64, 3 s horizon)."""
    prob = O.make_problem("circle", "smctd", t_final=3.0, sat="smooth")
    data = api.sample_data("paper", jax.random.PRNGKey(3), 2, 3.0)
    cfg = O.ObjectiveConfig(tv_weight=0.05, energy_weight=0.01)
    g0 = wmr_jax.gains(lam=[2.0, 2.5, 1.5, 0.5, 0.7], psi=[0.5, 0.8, 0.3, 0.2, 0.1],
                       eps=[0.1, 0.2, 0.3, 0.5, 0.4])
    x0 = jnp.concatenate([g0.lam, g0.psi, g0.eps])
    assert x0.dtype == jnp.float64

    def f(x):
        return O.gains_loss(prob, cfg, wmr_jax.Gains(x[:5], x[5:10], x[10:], g0.w), data)

    grad = np.asarray(jax.jit(jax.grad(f))(x0))
    fj = jax.jit(f)
    fd = np.empty(15)
    for i in range(15):
        h = 1e-5 * float(x0[i])
        fd[i] = (float(fj(x0.at[i].add(h))) - float(fj(x0.at[i].add(-h)))) / (2 * h)
    rel = np.abs(grad - fd) / np.maximum(np.abs(fd), 1e-12)
    assert np.all(np.abs(fd) > 0)
    assert rel.max() <= 1e-4, (rel, grad, fd)


# ----------------------------------------------------------------------------- NaN safety
def test_nonfinite_gradient_never_reaches_parameters():
    prob = O.make_problem("circle", "smctd", t_final=3.0, sat="smooth")
    data = api.sample_data("paper", jax.random.PRNGKey(0), 2, 3.0)
    param = Parameterization("smctd")
    ctx = opt.Context(prob, O.ObjectiveConfig(), param, data, 6, 0, opt.Options())  # as SMALL, steps=6: one compile
    m = opt.Adam(ctx)
    z0 = param.from_gains(wmr_jax.gains())
    state, info = m.step(m.init(z0), 0)
    assert info.nonfinite == 0 and math.isfinite(info.train)
    z1 = np.asarray(state[0])
    assert not np.allclose(z1, np.asarray(z0))
    # poison the initial state: the loss and gradient are NaN; the step must not apply them
    mb = opt.Adam(ctx)
    mb.arrays = mb.arrays._replace(eta0=mb.arrays.eta0 * jnp.nan)
    state2, info2 = mb.step(state, 1)
    assert info2.nonfinite == 1 and math.isnan(info2.train)
    z2 = np.asarray(state2[0])
    assert np.all(np.isfinite(z2))
    np.testing.assert_allclose(z2, 0.5 * (z1 + np.asarray(z0)), rtol=1e-6)   # halved retry
    for a, b in zip(jax.tree_util.tree_leaves(state2[2]), jax.tree_util.tree_leaves(state[2])):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))          # state untouched


# ------------------------------------------------------------------- harness, outputs, resume
class _Kill(Exception):
    pass


def test_resume_after_kill_matches_uninterrupted_run(tmp_path):
    kw = dict(SMALL, steps=6, method="adam", seed=1, eval_every=2, checkpoint_every=2, plots=False)
    full = api.tune(out=str(tmp_path / "full"), **kw)

    def kill(k, info, held):
        if k == 2:      # dies after step 2; the last checkpoint holds steps 0-1
            raise _Kill

    out = str(tmp_path / "killed")
    with pytest.raises(_Kill):
        api.tune(out=out, callback=kill, **kw)
    _, h, _ = checkpoint.load(os.path.join(out, checkpoint.FILENAME))
    assert int(h["k_next"]) == 2
    res = api.tune(out=out, resume=True, **kw)
    for k in wmr_jax.Gains._fields:
        np.testing.assert_array_equal(np.asarray(getattr(res.gains, k)), np.asarray(getattr(full.gains, k)))
    np.testing.assert_array_equal(res.history[:, 1:4], full.history[:, 1:4])
    # outputs
    for f in ("gains.json", "history.csv", "report.json"):
        assert os.path.exists(os.path.join(out, f))
    g = wmr_jax.io.load_gains(os.path.join(out, "gains.json"))
    np.testing.assert_allclose(np.asarray(g.lam), np.asarray(res.gains.lam), rtol=1e-6)
    with open(os.path.join(out, "history.csv")) as f:
        head = f.readline().strip().split(",")
        rows = f.readlines()
    assert head[:5] == ["step", "train_loss", "heldout_loss", "grad_norm", "time_s"]
    assert len(rows) == 6
    rep = json.load(open(os.path.join(out, "report.json")))
    for k in ("default", "tuned", "improvement_factor", "wall_clock_s", "simulations"):
        assert k in rep
    assert rep["simulations"] == 6 * 2
    # a different configuration must not resume from this checkpoint
    with pytest.raises(ValueError, match="different run"):
        api.tune(out=out, resume=True, **dict(kw, seed=2))


def test_early_stopping_on_heldout(tmp_path):
    res = api.tune(**SMALL, steps=6, method="adam", eval_every=1, patience=1, min_delta=0.99,
                   plots=False)
    assert res.report["stop_reason"] == "early stopping"
    assert res.history.shape[0] == 2   # step 0 sets the best, step 1 does not improve by 99 %


def test_cma_resume_replays_generations(tmp_path):
    pytest.importorskip("cma")
    kw = dict(SMALL, steps=4, method="cma", seed=0, eval_every=1, checkpoint_every=1,
              popsize=4, plots=False)
    full = api.tune(**kw)

    def kill(k, info, held):
        if k == 1:
            raise _Kill

    out = str(tmp_path / "cma")
    with pytest.raises(_Kill):
        api.tune(out=out, callback=kill, **kw)
    res = api.tune(out=out, resume=True, **kw)
    np.testing.assert_array_equal(np.asarray(res.gains.eps), np.asarray(full.gains.eps))
    assert res.report["simulations"] == 4 * 4 * 2


def test_random_and_grid_stay_in_bounds():
    for method in ("random", "grid"):
        res = api.tune(**SMALL, steps=2, method=method, popsize=3, eval_every=1, plots=False)
        assert res.report["simulations"] == 2 * 3 * 2
        wmr_jax.controllers.validate_gains(res.gains)
        # the start is a candidate too: never worse than the default on the held-out batch
        assert res.report["heldout_loss_tuned"] <= res.report["heldout_loss_default"]
        if method == "grid" and res.report["heldout_loss_tuned"] < res.report["heldout_loss_default"]:
            for k in ("lam", "psi", "eps"):
                a = np.asarray(getattr(res.gains, k))
                np.testing.assert_allclose(a, a[0], rtol=1e-5)   # all coordinates equal


@pytest.mark.slow
def test_lbfgs_runs_and_counts_linesearch_rollouts():
    res = api.tune(**SMALL, steps=3, method="lbfgs", eval_every=1, plots=False)
    h = res.history
    assert np.all(np.isfinite(h[:, 1]))
    assert h[-1, 1] <= h[0, 1]                       # a line search never increases the loss
    assert res.report["simulations"] >= 3 * 2        # >= one gradient per step
    assert res.report["simulations"] == 2 * res.report["gradient_evaluations"]


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["smc", "tdc"])
def test_tune_other_controllers(controller):
    res = api.tune(**SMALL, controller=controller, steps=3, method="adam", eval_every=1, plots=False)
    assert res.report["controller"] == controller
    assert np.all(np.isfinite(res.history[:, 1]))
    if controller == "tdc":
        np.testing.assert_array_equal(np.asarray(res.gains.psi), np.asarray(wmr_jax.gains().psi))


# -------------------------------------------------------------------------------------- CLI
def _one_line_error(capsys, argv):
    rc = main(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert err and len(err.splitlines()) == 1, err
    return err


def test_cli_bad_input_exits_2(tmp_path, capsys):
    base = ["tune", "--out", str(tmp_path / "o"), "--t-final", "3", "--quiet"]
    for argv in (base + ["--path", "square"], base + ["--method", "sgd"],
                 base + ["--steps", "0"], base + ["--scenarios", "-3"], base + ["--heldout", "x"]):
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert e.value.code == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1
    shape = tmp_path / "shape.json"
    shape.write_text(json.dumps({"lam": [1, 2, 3], "psi": 0.5, "eps": 0.5}))
    assert "5 values" in _one_line_error(capsys, base + ["--init", str(shape)])
    neg = tmp_path / "neg.json"
    neg.write_text(json.dumps({"lam": 2.0, "psi": 0.5, "eps": -0.5}))
    assert "positive" in _one_line_error(capsys, base + ["--init", str(neg)])
    assert "bounds" in _one_line_error(capsys, base + ["--bounds", "lam=5:1"])
    bad = tmp_path / "badck"
    bad.mkdir()
    (bad / checkpoint.FILENAME).write_bytes(b"this is not an npz file")
    err = _one_line_error(capsys, ["tune", "--out", str(bad), "--resume", "--t-final", "3",
                                   "--scenarios", "2", "--heldout", "2", "--quiet"])
    assert "checkpoint" in err


def test_missing_cma_gives_clear_error(monkeypatch):
    import builtins

    real = builtins.__import__

    def fake(name, *a, **k):
        if name == "cma":
            raise ImportError("no cma")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", fake)
    with pytest.raises(ValueError, match="optional package 'cma'"):
        api.tune(**SMALL, steps=1, method="cma")


def test_api_rejects_bad_arguments():
    for kw in (dict(path="square"), dict(method="sgd"), dict(n_scenarios=0), dict(steps=-1),
               dict(payload="heavy"), dict(lr=-1.0), dict(bogus=1)):
        with pytest.raises(ValueError):
            api.tune(**dict(SMALL, **kw))


@pytest.mark.slow
def test_default_problem_improves_at_least_5x(tmp_path):
    """The front door: circle, paper payload distribution, default budget (about 1-3 min)."""
    res = api.tune(out=str(tmp_path), progress=False)
    rep = res.report
    assert rep["tuned"]["diverged"] == 0
    assert rep["default"]["avg_path_err_mm"] >= 5.0 * rep["tuned"]["avg_path_err_mm"], rep
