"""check-tdc: the paper's conditions (27), (32), (36) on simulated runs.

A case that passes (the default problem), a case where (27) fails (a nominal inertia far
above the true one: the time-delay estimate over-corrects and the loop diverges), and a case
where (36) fails for a margin gamma (a nominal mass far below the true one inflates the TDE
error delta by two orders of magnitude while (27) still holds)."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wmr_jax as W
from tuning import cli
from tuning.studies import tdc_check as T
from wmr_jax.controllers.allocation import input_map
from wmr_jax.model import dynamics as D
from wmr_jax.model.disturbances import Friction

T_FINAL = 4.0  # one compiled closed loop shared by all the runs below


def chk(mass=None, gamma=0.0, keep_runs=False, **kw):
    problem = W.Problem.build(
        "circle", t_final=T_FINAL, sat="hard", nominal=T.nominal_params(mass), **kw
    )
    return T.check(problem, None, T.CheckBatch(n=1), gamma=gamma, keep_runs=keep_runs)


@pytest.fixture(scope="module")
def runs():
    return {m: chk(m, keep_runs=True) for m in (None, 5.0, 120.0)}


@pytest.mark.slow
def test_default_problem_passes(runs):
    rep = runs[None]
    assert rep["holds"] and rep["failing"] == {
        "condition_27": [],
        "condition_36": [],
        "diverged": [],
    }
    assert rep["nominal_mass_kg"] == pytest.approx(35.0)
    # the |sin| payload adds up to 10 kg to the 35 kg robot
    assert 0.0 < rep["condition_27"]["reduced_2x2"]["worst_norm"] < 0.3
    assert rep["condition_27"]["full_5x5"]["worst_norm"] < 0.5
    d = np.asarray(rep["delta"]["per_coordinate"])
    assert np.all(np.isfinite(d)) and np.all(d > 0) and np.all(d < 0.05)
    assert rep["condition_36"]["holds"]
    np.testing.assert_allclose(rep["condition_36"]["margin"], 0.5 - d, rtol=1e-6)


def test_overestimated_nominal_fails_27_and_diverges(runs):
    rep = runs[120.0]
    c27 = rep["condition_27"]
    assert c27["full_5x5"]["worst_norm"] > 1.0 and not c27["full_5x5"]["holds"]
    assert c27["reduced_2x2"]["worst_norm"] > 1.0 and not c27["reduced_2x2"]["holds"]
    assert c27["reduced_2x2"]["worst_spectral_radius"] > 1.0
    assert rep["failing"]["condition_27"] == [0]
    assert rep["failing"]["diverged"] == [0]
    assert rep["per_scenario"][0]["t_fail"] is not None
    assert not rep["holds"]


def test_underestimated_nominal_inflates_delta_and_fails_36_for_a_margin(runs):
    lo, ok = runs[5.0], runs[None]
    assert lo["condition_27"]["reduced_2x2"]["holds"] and lo["condition_27"]["full_5x5"]["holds"]
    assert not lo["failing"]["diverged"]
    d_lo, d_ok = (np.asarray(r["delta"]["per_coordinate"]) for r in (lo, ok))
    assert np.all(d_lo[2:] > 10 * d_ok[2:])  # phi and the wheels feel the wrong inertia most
    # (36) with a margin gamma = 0.4: psi - gamma = 0.1 per coordinate
    gamma = 0.4
    assert np.all(d_ok <= 0.5 - gamma)
    assert np.any(d_lo > 0.5 - gamma)
    rep = chk(5.0, gamma=gamma)
    assert not rep["condition_36"]["holds"] and rep["failing"]["condition_36"] == [0]
    assert rep["condition_36"]["holds_per_coordinate"] == [bool(x <= 0.1) for x in d_lo]
    rep = chk(gamma=gamma)
    assert rep["condition_36"]["holds"] and rep["holds"]


def test_cond27_exact_model_zero_and_independent_of_heading():
    p = W.RobotParams.drishti()
    sc = W.model.scenario.nominal()
    t = jnp.zeros(3)
    q = jnp.asarray([[0.0, 0, 0.0, 0, 0], [1.0, 2, 1.3, 4, 5], [-3.0, 1, -2.7, 0, 1]])
    c = T.cond27(p, p, sc, t, q)
    for k in c:
        np.testing.assert_allclose(c[k], 0.0, atol=1e-6)
    c = T.cond27(p, T.nominal_params(20.0), sc, t, q)
    np.testing.assert_allclose(c["full_norm"], c["full_norm"][0], rtol=1e-5)
    assert 0.0 < c["reduced_norm"][0] < 1.0
    # the reduced analogue is the wheel-space map: radius = max |1 - eig(H^-1 H_hat)|
    H = np.array(D.reduced_inertia(p))
    Hh = np.array(D.reduced_inertia(T.nominal_params(20.0)))
    H = np.array([[H[0], H[1]], [H[1], H[2]]])
    Hh = np.array([[Hh[0], Hh[1]], [Hh[1], Hh[2]]])
    lam = np.linalg.eigvals(np.linalg.solve(H, Hh)).real
    np.testing.assert_allclose(c["reduced_radius"][0], np.max(np.abs(1 - lam)), rtol=1e-5)


def test_nominal_params_scaling_keeps_com():
    for m in (5.0, 35.0, 120.0):
        p = T.nominal_params(m)
        assert float(p.m) == pytest.approx(m)
        np.testing.assert_allclose(
            float(p.mx / p.m), float(W.RobotParams.drishti().mx / 35.0), rtol=1e-6
        )


@pytest.mark.slow
def test_xi_is_formed_as_the_controller_forms_it():
    """Straight line under a saturated Coulomb friction c (unknown to the model): the
    plant gives qdd = G (tau - c) exactly, so xi_k = -G(q_k) c for every k, whatever the
    torque sequence (this fails if tau and the velocity difference are misaligned)."""
    with jax.enable_x64(True):
        p = W.RobotParams.drishti()
        c = 0.3
        sc = W.model.scenario.nominal()._replace(
            friction=Friction(jnp.zeros(2), jnp.full(2, c), jnp.asarray(1e-4))
        )
        rng = np.random.default_rng(0)
        tau = np.repeat(rng.uniform(1.0, 3.0, (20, 1)), 2, axis=1)  # equal torques: straight
        q0 = jnp.asarray([0.0, 0.0, 0.4, 0.0, 0.0])
        qd0 = D.null_space(p, q0) @ jnp.asarray([5.0, 5.0])
        res = W.simulate_open_loop(
            p, jnp.asarray(tau), 0.1, q0=q0, qdot0=qd0, substeps=4, scenario=sc
        )
        xi = np.asarray(T.xi_series(p, res.q, res.qdot, res.tau, 0.1))
        g1, g2 = input_map(p, res.q[1:, 2])
        expect = -(np.asarray(g1).T * c + np.asarray(g2).T * c)
        np.testing.assert_allclose(xi, expect, atol=1e-9)
        err, mask = T.tde_error(xi, res.t, np.inf)
        assert mask.all() and np.max(err) < 1e-9


def test_tde_error_mask_excludes_after_failure_and_skip():
    t = np.arange(11) * 0.1
    xi = np.arange(10.0)[:, None] * np.ones(5)
    err, mask = T.tde_error(xi, t, t_fail=t[6])
    assert err.shape == (9, 5) and np.all(err == 1.0)
    # err[j] is used over [t_{j+1}, t_{j+2}): valid while t_{j+2} <= t_fail
    assert mask.tolist() == [True] * 5 + [False] * 4
    _, mask = T.tde_error(xi, t, t_fail=np.inf, skip=0.35)
    assert mask.tolist() == [False] * 3 + [True] * 6


def test_cli_json_and_plot(tmp_path, capsys):
    out = tmp_path / "ct"
    rc = cli.main(
        ["check-tdc", "--scenarios", "1", "--t-final", str(T_FINAL), "--json", "--out", str(out)]
    )
    assert rc == 0
    printed = json.loads(capsys.readouterr().out)
    saved = json.loads((out / "check_tdc.json").read_text())
    assert printed == saved
    assert saved["holds"] is True and saved["coords"] == list(T.COORDS)
    assert len(saved["per_scenario"]) == 1 and len(saved["delta"]["per_coordinate"]) == 5
    assert (out / "check_tdc.png").stat().st_size > 10_000
