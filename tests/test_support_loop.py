"""Tip-over and traction inside the closed loop (``Problem.support``; docs/model.md §8):
the loop's status and margins against the after-the-fact check of saved trajectories
(``support_check``, its own vmap over the saved states), an analytic static tip at rest,
TRACTION on a slippery floor, the check leaving the dynamics untouched, and the tuning
penalty's gradient against finite differences. Short horizons (2 s), one compiled
program per problem for the module."""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wmr_jax as W
from wmr_jax.model import distributions as D
from wmr_jax.model import payload as P
from wmr_jax.model import robot as R
from wmr_jax.model import scenario as SC
from wmr_jax.model import support as S
from wmr_jax.simulation import support_check
from wmr_jax.simulation.status import OK, TIPPED, TRACTION

T_FINAL = 2.0
DRISHTI = R.drishti()


def _scenario(mass, px, pz=0.2):
    pl = P.items([mass], [px], [0.0], [0.0], [np.inf], pz=pz)
    return SC.nominal()._replace(payload=pl)


@functools.lru_cache(maxsize=None)
def _batch():
    """0: 12 kg 0.30 m ahead of the axle (loaded COM 39.4 mm ahead of the wheels' edge:
    tips at rest); 1: 12 kg 0.20 m behind (stands); 2: no payload."""
    sc = SC.stack([_scenario(12.0, 0.30), _scenario(12.0, -0.20), _scenario(0.0, 0.0)])
    params = jax.tree_util.tree_map(lambda x: jnp.stack([x] * 3), W.RobotParams.drishti())
    return SC.Batch(params, sc)


def _problem(robot=DRISHTI, save=True):
    p = W.Problem.build(sat="hard", t_final=T_FINAL, substeps=2, save=save, support=robot)
    return p.for_batch(_batch())


@functools.lru_cache(maxsize=None)
def _runs():
    batch = _batch()
    with_s = W.simulate_batch(_problem(), W.gains(), batch)
    without = W.simulate_batch(_problem(None), W.gains(), batch)
    return with_s, without


def test_a_payload_ahead_of_the_axle_tips_the_robot_at_rest_after_tip_s():
    """Loaded COM x = (35 (-0.05) + 12 (0.30)) / 47 = +39.4 mm: outside the polygon
    (its front edge is the wheel line x = 0) from the first interval, so TIPPED after
    TIP_S = 0.2 s = 2 intervals, at t = 0.2 s; the run is frozen, its metrics finite."""
    res, _ = _runs()
    st = np.asarray(res.status)
    assert st.tolist() == [TIPPED, OK, OK]
    assert float(res.t_fail[0]) == pytest.approx(S.TIP_S, abs=1e-5)
    xc = (35.0 * -0.05 + 12.0 * 0.30) / 47.0
    # the least margin while it still ran: the static value to within what the gentle
    # start's accelerations move the zero-moment point (0.5 mm)
    assert float(res.metrics["tip_margin_min_m"][0]) == pytest.approx(-xc, abs=5e-4)
    assert np.isfinite(np.asarray(res.metrics["avg_path_err_mm"])).all()
    q = np.asarray(res.q[0])
    assert np.all(q[3:] == q[3]), "a tipped run is frozen on its last state"
    assert float(res.metrics["tip_margin_min_m"][1]) > 0, "12 kg behind the axle stands"


def test_the_loop_agrees_with_the_after_the_fact_check_of_its_saved_run():
    res, without = _runs()
    batch = _batch()
    out = support_check.check(R.support_model(DRISHTI), batch, without, 0.1)
    assert out["status"].tolist() == np.asarray(res.status).tolist()
    np.testing.assert_allclose(out["t_tip"][0], float(res.t_fail[0]), atol=1e-5)
    for i in (1, 2):  # the ones that ran to the end
        assert float(res.metrics["tip_margin_min_m"][i]) == pytest.approx(
            float(out["min_margin"][i]), abs=1e-6
        )
        assert float(res.metrics["traction_max"][i]) == pytest.approx(
            float(out["max_traction"][i]), rel=1e-5
        )


def test_the_check_changes_nothing_in_the_dynamics_of_a_run_that_stands():
    res, without = _runs()
    for k in without.metrics:
        np.testing.assert_array_equal(
            np.asarray(res.metrics[k])[1:], np.asarray(without.metrics[k])[1:], err_msg=k
        )
    assert set(res.metrics) - set(without.metrics) == {
        "tip_margin_min_m", "traction_max", "traction_s", "support_penalty",
    }  # fmt: skip
    assert np.all(np.asarray(without.status) == OK), "without supports nothing tips"


def test_a_slippery_floor_is_traction_and_the_run_goes_on():
    """mu = 0.01: the start's acceleration asks more than 1 % of the wheel load."""
    icy = dataclasses.replace(DRISHTI, mu=0.01)
    batch = _batch()
    res = W.simulate_batch(_problem(icy), W.gains(), batch)  # the same program
    st = np.asarray(res.status)
    assert st[0] == TIPPED, "TIPPED wins over TRACTION"
    assert st[1] == TRACTION and st[2] == TRACTION
    assert np.all(np.isinf(np.asarray(res.t_fail)[1:])), "TRACTION does not end a run"
    assert np.all(np.asarray(res.metrics["traction_s"])[1:] >= S.TRACTION_S)


def test_support_of_a_robot_without_casters_is_refused_by_name():
    assert R.support_model(R.Robot(W.RobotParams.drishti())) is None
    with pytest.raises(ValueError, match="support must be a wmr_jax.Robot with casters"):
        W.Problem.build(support=R.Robot(W.RobotParams.drishti()))
    with pytest.raises(ValueError, match="support must be"):
        W.Problem.build(support="drishti")


@pytest.mark.slow
def test_the_support_penalty_gradient_matches_finite_differences(x64):
    """d(mean support penalty)/d lam on a scenario near its edge (12 kg 0.07 m ahead:
    the ZMP within the safe margin), central differences in float64."""
    sc = SC.stack([_scenario(12.0, 0.07)])
    params = jax.tree_util.tree_map(lambda x: jnp.stack([x]), W.RobotParams.drishti())
    batch = SC.Batch(params, sc)
    p = W.Problem.build(sat="hard", t_final=1.0, substeps=2, support=DRISHTI).for_batch(batch)

    def pen(lam):
        g = W.gains(lam=lam)
        return jnp.mean(W.simulate_batch(p, g, batch).metrics["support_penalty"])

    lam = jnp.asarray(2.0)
    v, g = jax.value_and_grad(pen)(lam)
    assert float(v) > 0, "the scenario is inside the safe margin: a penalty to differentiate"
    h = 1e-5
    fd = (pen(lam + h) - pen(lam - h)) / (2 * h)
    assert float(g) == pytest.approx(float(fd), rel=1e-4, abs=1e-10)


def test_drishtis_default_distribution_keeps_every_corner_inside_its_margin():
    from wmr_jax.model import placement as PL

    d = R.distribution(None)
    worst = min(mg for mg, _ in PL.corners(d, DRISHTI))
    assert worst >= PL.margin_for(DRISHTI, 1.0) - 1e-12
    assert d.payload_px[1] < 0.20, "the +0.20 m of before tipped Drishti"
    assert d == D.preset("paper", 25.0), "the declared default stands: nothing narrowed"


def test_the_motor_line_bounds_the_applied_torque_by_the_wheel_speed():
    """A weak DC motor (stall 0.04 N m, no-load 12 rad/s at the wheel) gives at most
    ts (1 - w/w0) forward and -ts (1 + w/w0) braking at wheel speed w: every applied
    torque lies in the band of the wheel's speed at its control instant, and the band
    binds (the circle at constant speed asks about 0.05 N m of the default gains)."""
    batch = _batch()
    p = W.Problem.build(sat="hard", t_final=T_FINAL, substeps=2, save=True, motor=(0.04, 12.0))
    res = W.simulate_batch(p.for_batch(batch), W.gains(), batch)
    tau, w = np.asarray(res.tau), np.asarray(res.qdot)[:, :-1, 3:5]
    lo, hi = -0.04 * (1 + w / 12.0), 0.04 * (1 - w / 12.0)
    assert np.all(tau <= hi + 1e-5) and np.all(tau >= lo - 1e-5)
    assert np.any(np.isclose(tau, hi, atol=1e-5) | np.isclose(tau, lo, atol=1e-5))
    with pytest.raises(ValueError, match="motor must be"):
        W.Problem.build(motor=(3.0, -1.0))


def test_the_wheels_spin_momentum_takes_the_rotor_once_through_the_gear(tmp_path):
    """J_w = wheel_inertia + n J_rotor (the momentum), not Iw = wheel_inertia + n^2
    J_rotor (the reflected inertia the torque balance uses); kept in the gains record."""
    f = tmp_path / "r.toml"
    f.write_text(
        "[robot]\nmass = 20.0\ncom_x = -0.05\ninertia_com = 0.8\nwheel_inertia = 0.002\n"
        "rotor_inertia = 1.0e-5\ngear_ratio = 50.0\nwheel_radius = 0.08\n"
        "track_width = 0.4\ncaster_x = -0.3\n"
    )
    r = R.load(f)
    assert r.wheel_spin == pytest.approx(0.002 + 50.0 * 1e-5)
    assert float(r.params.Iw) == pytest.approx(0.002 + 2500.0 * 1e-5)
    assert float(R.support_model(r).spin) == pytest.approx(0.0025)
    assert R.Robot.from_dict(r.to_dict()).wheel_spin == r.wheel_spin
