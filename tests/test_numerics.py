"""Numerics at the edges (finite gradients where an error is exactly zero), determinism
(same seed, same results; different seeds, different scenarios) and float32 vs float64."""

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import python_json

import wmr_jax as W
from wmr_jax._util import safe_norm2
from wmr_jax.controllers.base import Obs, RefSample, sat_fn, sliding_target
from wmr_jax.model import distributions as TS
from wmr_jax.model import scenario as S
from wmr_jax.simulation import metrics as Mx


# ------------------------------------------------------------------------ edges: e == 0
def test_safe_norm2_gradient_at_origin_and_away():
    g = jax.grad(lambda v: safe_norm2(v[0], v[1]))(jnp.zeros(2))
    assert np.all(np.isfinite(np.asarray(g))) and np.all(np.asarray(g) == 0.0)
    h = jax.hessian(lambda v: safe_norm2(v[0], v[1]))(jnp.zeros(2))
    assert np.all(np.isfinite(np.asarray(h)))
    v = jnp.asarray([0.3, -0.4])
    np.testing.assert_allclose(jax.grad(lambda v: safe_norm2(v[0], v[1]))(v), v / 0.5, rtol=1e-6)
    # the plain norm is NaN there: the test would catch a regression to it
    assert np.isnan(
        np.asarray(jax.grad(lambda v: jnp.sqrt(v[0] ** 2 + v[1] ** 2))(jnp.zeros(2)))
    ).all()


def test_metrics_gradient_at_zero_error():
    def f(e):
        acc = Mx.init_acc(e.dtype)
        for k in range(3):
            acc = Mx.update(acc, e[0] * k, e[1] * k, jnp.zeros(2), jnp.zeros(2), 0.1, 1.0, k == 0)
        return sum(v for v in Mx.finalize(acc).values())

    g = jax.grad(f)(jnp.zeros(2))
    assert np.all(np.isfinite(np.asarray(g)))


@pytest.mark.parametrize("sat", ["hard", "smooth"])
def test_saturation_and_sliding_target_gradient_at_s_zero(sat):
    satf = sat_fn(sat)
    assert float(jax.grad(satf)(0.0)) == 1.0
    q = jnp.asarray([1.0, 2.0, 0.5, 3.0, 4.0])
    qd = jnp.asarray([0.1, 0.2, 0.25, 5.0, 6.0])
    ref = RefSample(q, qd, jnp.zeros(5))  # the robot exactly on the reference: e = ed = s = 0

    def f(gv):
        g = W.Gains(gv[0], gv[1], gv[2], gv[3])
        a, s = sliding_target(Obs(q, qd, jnp.zeros(2)), ref, g, satf, g.psi)
        return jnp.sum(a) + jnp.sum(s)

    gv = jnp.stack([jnp.full(5, 2.0), jnp.full(5, 0.5), jnp.full(5, 0.5), jnp.ones(5)])
    g = jax.grad(f)(gv)
    assert np.all(np.isfinite(np.asarray(g)))
    # d a / d psi = -sat(0) = 0, d a / d eps = psi * sat'(0) * s / eps^2 = 0 at s = 0
    assert np.all(np.asarray(g[1:3]) == 0.0)


@pytest.mark.slow
@pytest.mark.parametrize("sat", ["hard", "smooth"])
def test_closed_loop_gradient_finite_starting_exactly_on_the_reference(sat):
    """The ideal plant starting on the reference: the error is exactly zero at t = 0 and
    the first control step sees s = 0 exactly."""
    nom = W.RobotParams.drishti()
    ref = W.paths.get("circle").sample(nom, 0.5, 0.1)
    spec = W.Spec(sat=sat, save=False)

    def loss(gv):
        g = W.Gains(gv[0], gv[1], gv[2], gv[3])
        r = W.closed_loop(W.Problem.from_reference(ref, nom, spec), nom, g, S.nominal())
        return (
            r.metrics["avg_path_err_mm"]
            + r.metrics["max_path_err_mm"]
            + r.metrics["rms_path_err_mm"]
        )

    gv = jnp.stack(
        [jnp.full(5, 2.0), jnp.full(5, 0.5), jnp.full(5, 0.5), jnp.asarray(W.controllers.DEFAULT_W)]
    )
    v, g = jax.value_and_grad(loss)(gv)
    assert np.isfinite(float(v)) and np.all(np.isfinite(np.asarray(g)))


def test_heading_wrap_gradient_finite_at_zero_and_pi():
    for e in (0.0, np.pi, -np.pi):
        g = jax.grad(lambda x: jnp.arctan2(jnp.sin(x), jnp.cos(x)))(jnp.asarray(e))
        assert np.isfinite(float(g))


# -------------------------------------------------------------------------- determinism
def test_same_seed_same_scenarios_different_seed_different():
    d = TS.Distribution()
    a, ta = TS.sample(d, jax.random.PRNGKey(3), 4)
    b, tb = TS.sample(d, jax.random.PRNGKey(3), 4)
    c, tc = TS.sample(d, jax.random.PRNGKey(4), 4)
    for k in ta:
        np.testing.assert_array_equal(ta[k], tb[k])
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b), strict=False):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    diff = [k for k in ta if not np.array_equal(ta[k], tc[k])]
    assert "payload_mass" in diff and len(diff) >= 8
    # the scenarios of one batch differ from each other too
    assert len(set(np.round(np.asarray(ta["payload_mass"]), 6))) == 4
    e0, e0b, e1 = S.experiment(0), S.experiment(0), S.experiment(1)
    np.testing.assert_array_equal(np.asarray(e0.payload.t_on), np.asarray(e0b.payload.t_on))
    assert not np.array_equal(np.asarray(e0.payload.t_on), np.asarray(e1.payload.t_on))
    assert not np.array_equal(np.asarray(e0.key), np.asarray(e1.key))


@pytest.mark.slow
def test_same_seed_identical_simulation_different_seed_different():
    """The experiment preset (payload steps, slip, sensor noise) twice with one seed gives
    bit-identical results; another seed gives another run."""
    kw = dict(t_final=3.0, sat="hard")
    r0 = W.simulate("circle", "smctd", None, S.experiment(0, 3.0), **kw)
    r0b = W.simulate("circle", "smctd", None, S.experiment(0, 3.0), **kw)
    r1 = W.simulate("circle", "smctd", None, S.experiment(1, 3.0), **kw)
    for x, y in zip(jax.tree_util.tree_leaves(r0), jax.tree_util.tree_leaves(r0b), strict=False):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert not np.array_equal(np.asarray(r0.q), np.asarray(r1.q))
    assert float(r0.metrics["avg_path_err_mm"]) != float(r1.metrics["avg_path_err_mm"])


@pytest.mark.slow
def test_same_seed_same_scenario_in_float32_and_float64():
    """Random draws do not depend on the working precision: a float64 run of seed 0 sees
    the same payload steps, slip events (and wheels) and distribution samples."""

    def draws():
        e = S.experiment(0, 25.0)
        b, table = TS.sample(TS.Distribution(), jax.random.PRNGKey(5), 16)
        return [np.asarray(x) for x in jax.tree_util.tree_leaves((e, b.scenario))] + [
            np.asarray(v) for v in table.values()
        ]

    a = draws()
    with jax.enable_x64(True):
        b = draws()
    assert any(x.dtype == np.float64 for x in b)
    for x, y in zip(a, b, strict=False):  # equal at float32 resolution (constants like 0.15 round)
        np.testing.assert_array_equal(x, y.astype(x.dtype))


# ---------------------------------------------------------------------- float32 vs float64
_STUDY = r"""
import json, sys
import jax
import wmr_jax as W
from wmr_jax.model import scenario as S
paths, ctrls, t_final = json.loads(sys.argv[1])
out = {}
for path in paths:
    p = W.paths.get(path)
    T = p.t_final if t_final is None else t_final
    batch = S.stack([S.paper(), S.experiment(0, T)])
    for c in ctrls:
        r = W.simulate(p, c, None, batch, sat="hard", save=False, t_final=T)
        out[path + "/" + c] = {"avg": [float(x) for x in r.metrics["avg_path_err_mm"]],
                               "status": [int(x) for x in r.status]}
out["x64"] = bool(jax.config.jax_enable_x64)
print(json.dumps(out))
"""


def _study(x64: bool, paths, ctrls, t_final):
    env = {**os.environ, "JAX_ENABLE_X64": "1" if x64 else "0", "JAX_PLATFORMS": "cpu"}
    out = python_json(_STUDY, json.dumps([paths, ctrls, t_final]), env=env, timeout=1200)
    assert out.pop("x64") is x64
    return out


def _compare(paths, ctrls, t_final):
    f32, f64 = _study(False, paths, ctrls, t_final), _study(True, paths, ctrls, t_final)
    assert f32.keys() == f64.keys()
    for k in f32:
        # the same scenarios fail (SMC loses the path in the experiment analogue) or not
        assert f32[k]["status"] == f64[k]["status"], (k, f32[k], f64[k])
        # the study's average path error (mean over its scenarios) and each scenario
        a, b = np.asarray(f32[k]["avg"]), np.asarray(f64[k]["avg"])
        np.testing.assert_allclose(a.mean(), b.mean(), rtol=0.01, err_msg=k)
        np.testing.assert_allclose(a, b, rtol=0.01, err_msg=k)


@pytest.mark.slow
def test_float32_matches_float64_short():
    _compare(["circle"], ["smctd"], 5.0)


@pytest.mark.slow
def test_float32_matches_float64_default_studies():
    """Section IV (|sin| payload) and the section V analogue (experiment, seed 0), on both
    paths, for SMC and SMC-TD with hard sat, over the full default horizons."""
    _compare(["circle", "lawnmower"], ["smc", "smctd"], None)
