"""Support normal forces, tip-over, traction and the motor band (wmr_jax/model/support.py)
against hand-derived statics and an independent Newton-Euler formulation (NumPy cross
products), in float64; the slow tier against MuJoCo's contact forces."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from wmr_jax.model import support as S

G = S.G


@pytest.fixture(autouse=True)
def _x64():
    with jax.enable_x64(True):
        yield


def _np(*a):
    return [np.asarray(x) for x in a]


def _at_rest(b, casters, mass, x, y, z):
    sup = S.supports(b, casters)
    zero = np.zeros(2)
    mo = S.motion(0.1, b, zero, zero)
    ld = S.load(np.asarray(mass), np.asarray(x), np.asarray(y), np.asarray(z), mo, 0.0, zero, zero)
    return sup, ld


def test_three_supports_at_rest_by_hand():
    """b = 0.4 m, caster at (-0.3, 0.05); 10 kg at (-0.05, 0.01, 0.12) and 2 kg at
    (0.1, -0.05, 0.3). W = 12 g; sum x N = g (-0.5 + 0.2) = -0.3 g so N_c = g; sum y N =
    g (0.1 - 0.1) = 0: 0.2 (N_l - N_r) + 0.05 g = 0 and N_r + N_l = 11 g, so
    N_r = 5.625 g, N_l = 5.375 g. Heights do not matter at rest."""
    sup, ld = _at_rest(0.4, [(-0.3, 0.05)], [10.0, 2.0], [-0.05, 0.1], [0.01, -0.05], [0.12, 0.3])
    n = np.asarray(S.normal_forces(sup, ld))
    np.testing.assert_allclose(n, [5.625 * G, 5.375 * G, G], rtol=1e-13)
    assert not bool(S.tipped(sup, ld))
    px, py = _np(*S.zmp(ld))  # (-0.3 g / 12 g, 0): 0.025 m behind the wheel-wheel edge
    assert px == pytest.approx(-0.025, rel=1e-13) and py == pytest.approx(0.0, abs=1e-15)


def test_braking_tips_the_robot_over_its_wheels_at_the_hand_derived_deceleration():
    """One mass M at (x_G, 0, h) behind the axle, a caster behind at c, wheel spin
    momentum J each, braking at a = -dv/dt: sum x N = M (g x_G + h a) + 2 J a / r, so the
    caster unloads at a* = -M g x_G / (M h + 2 J / r): the margin crosses 0 there."""
    M, xg, h, c, J, r, b = 20.0, -0.04, 0.25, -0.3, 0.01, 0.08, 0.35
    a_star = -M * G * xg / (M * h + 2 * J / r)
    sup = S.supports(b, [(c, 0.0)])
    for a, tips in ((0.99 * a_star, False), (1.01 * a_star, True)):
        thdd = np.full(2, -a / r)
        mo = S.motion(r, b, np.full(2, 5.0), thdd)
        ld = S.load(np.array([M]), np.array([xg]), np.array([0.0]), np.array([h]), mo, J,
                    np.full(2, 5.0), thdd)  # fmt: skip
        n = np.asarray(S.normal_forces(sup, ld))
        assert n[2] == pytest.approx((M * (G * xg + h * a) + 2 * J * a / r) / c, rel=1e-12)
        assert bool(S.tipped(sup, ld)) is tips and bool(n[2] < 0) is tips
    mo = S.motion(r, b, np.full(2, 5.0), np.full(2, -a_star / r))
    ld = S.load(np.array([M]), np.array([xg]), np.array([0.0]), np.array([h]), mo, J,
                np.full(2, 5.0), np.full(2, -a_star / r))  # fmt: skip
    assert float(S.tip_margin(sup, ld)) == pytest.approx(0.0, abs=1e-14)


def test_turning_in_place_moves_the_zmp_outward():
    """v = 0, w constant: a mass at (x, y, z) accelerates by -w^2 (x, y), so the ZMP of
    one mass is (x, y) (1 + z w^2 / g)."""
    x, y, z, w, b, r = -0.1, 0.05, 0.4, 2.0, 0.4, 0.1
    thd = np.array([w * b / (2 * r), -w * b / (2 * r)])
    mo = S.motion(r, b, thd, np.zeros(2))
    assert float(mo.w) == pytest.approx(w) and float(mo.v) == 0.0
    ld = S.load(np.array([3.0]), np.array([x]), np.array([y]), np.array([z]), mo, 0.0, thd,
                np.zeros(2))  # fmt: skip
    np.testing.assert_allclose(_np(*S.zmp(ld)), np.array([x, y]) * (1 + z * w**2 / G), rtol=1e-13)


def _random_state(rng, n_mass=4):
    m = rng.uniform(0.0, 10.0, n_mass)
    pos = rng.uniform([-0.3, -0.2, 0.05], [0.3, 0.2, 0.6], (n_mass, 3))
    thd, thdd = rng.normal(0, 5, 2), rng.normal(0, 10, 2)
    return m, pos, thd, thdd


def _newton_euler(m, pos, thd, thdd, r, b, J):
    """The floor's required vertical force and roll/pitch moments about the floor point
    under Q, from r x m (a - g) and the wheels' dH/dt = J thdd y + w z x J thd y with the
    accelerations a = a_Q + dw/dt z x p + w z x (w z x p) (NumPy cross products)."""
    v, w = r * thd.sum() / 2, r * (thd[0] - thd[1]) / b
    vdot, wdot = r * thdd.sum() / 2, r * (thdd[0] - thdd[1]) / b
    ez, ey = np.array([0, 0, 1.0]), np.array([0, 1.0, 0])
    a_q = np.array([vdot, v * w, 0.0])
    acc = a_q + np.cross(wdot * ez, pos) + np.cross(w * ez, np.cross(w * ez, pos))
    grav = np.array([0, 0, -G])
    # the supports' moment sum r_k x N_k ez must equal sum r x m (a - grav) + dH/dt
    need = np.sum(np.cross(pos, m[:, None] * (acc - grav)), axis=0)
    need += J * thdd.sum() * ey + np.cross(w * ez, J * thd.sum() * ey)
    return np.sum(m) * G, need, acc


@pytest.mark.parametrize("casters", [[(-0.3, 0.02)], [(-0.3, 0.15), (-0.3, -0.15)],
                                     [(-0.25, 0.1), (-0.3, -0.1), (0.2, 0.0)]])  # fmt: skip
def test_force_and_moment_balance_against_newton_euler(casters):
    """For random masses and motions the normal forces carry the weight and the
    roll/pitch moments that an independent Newton-Euler formulation requires, the wheel
    forces the lateral force; with three supports tip_margin = min_k N_k h_k / W; with
    more, N is the minimum-norm solution (NumPy's pseudo-inverse)."""
    rng = np.random.default_rng(len(casters))
    r, b, J = 0.08, 0.36, 0.004
    sup = S.supports(b, casters)
    xy = np.asarray(sup.xy)
    a = np.stack([np.ones(len(xy)), xy[:, 1], xy[:, 0]])
    for _ in range(20):
        m, pos, thd, thdd = _random_state(rng)
        mo = S.motion(r, b, thd, thdd)
        ld = S.load(m, *pos.T, mo, J, thd, thdd)
        n = np.asarray(S.normal_forces(sup, ld))
        w_need, mom, acc = _newton_euler(m, pos, thd, thdd, r, b, J)
        # supports at z = 0: r_k x (N_k ez) = (y_k N_k, -x_k N_k, 0)
        np.testing.assert_allclose(
            [n.sum(), xy[:, 1] @ n, -(xy[:, 0] @ n)], [w_need, mom[0], mom[1]],
            rtol=1e-11, atol=1e-9,
        )  # fmt: skip
        np.testing.assert_allclose(n, np.linalg.pinv(a) @ a @ n, atol=1e-9)  # row space
        np.testing.assert_allclose(n, np.linalg.pinv(a) @ np.array([ld.weight, ld.mx, ld.my]),
                                   rtol=1e-10, atol=1e-9)  # fmt: skip
        fx, fy = _np(*S.wheel_forces(ld, n[:2], np.zeros(2), thdd, 0.1, r))
        assert fy.sum() == pytest.approx(float(m @ acc[:, 1]), rel=1e-11, abs=1e-9)
        if n[0] + n[1] > 0:
            assert fy[0] * n[1] == pytest.approx(fy[1] * n[0], rel=1e-9, abs=1e-9)
        if len(casters) == 1:  # three supports: N_k = W d_k / h_k
            h = [_distance_to_line(xy[k], *np.delete(xy, k, axis=0)) for k in range(3)]
            want = min(n[k] * h[k] / float(ld.weight) for k in range(3))
            assert float(S.tip_margin(sup, ld)) == pytest.approx(want, abs=1e-12)


def _distance_to_line(p, q1, q2):
    d = q2 - q1
    return abs(d[0] * (p[1] - q1[1]) - d[1] * (p[0] - q1[0])) / np.hypot(*d)


def test_four_supports_margin_is_the_polygon_not_the_equal_compliance_sign():
    """Two casters behind: the ZMP just inside the polygon near a caster edge can give
    that corner's equal-compliance force a negative value while the robot stands."""
    sup = S.supports(0.4, [(-0.3, 0.2), (-0.3, -0.2)])  # a 0.3 x 0.4 rectangle
    _, ld = _at_rest(0.4, [(-0.3, 0.2), (-0.3, -0.2)], [1.0], [-0.01], [0.19], [0.1])
    n = np.asarray(S.normal_forces(sup, ld))
    assert float(S.tip_margin(sup, ld)) == pytest.approx(0.01, abs=1e-12)
    assert n.min() < 0 and not bool(S.tipped(sup, ld))
    _, out = _at_rest(0.4, [(-0.3, 0.2), (-0.3, -0.2)], [1.0], [0.01], [0.0], [0.1])
    assert float(S.tip_margin(sup, out)) == pytest.approx(-0.01, abs=1e-12)
    assert bool(S.tipped(sup, out)) and not bool(S.tipped(sup, out, tolerance=0.02))


def test_traction_cone_and_torque_band():
    ld = S.Load(*(np.float64(v) for v in (100.0, 0.0, 0.0, 0.0, 30.0)))
    n = np.array([40.0, 20.0])
    fx, fy = _np(*S.wheel_forces(ld, n, np.array([2.0, 1.0]), np.array([10.0, 0.0]), 0.05, 0.1))
    np.testing.assert_allclose(fx, [(2.0 - 0.5) / 0.1, 1.0 / 0.1])
    np.testing.assert_allclose(fy, [20.0, 10.0])
    ratio = np.asarray(S.traction_ratio(fx, fy, n, 0.5))
    np.testing.assert_allclose(ratio, [np.hypot(15, 20) / 20, np.hypot(10, 10) / 10])
    assert (
        np.asarray(S.traction_ratio(np.array([1.0]), np.array([0.0]), np.array([0.0]), 1.0))[0]
        == np.inf
    )
    ts, w0 = 4.0, 10.0
    for w, lo, hi in ((0.0, -3.0, 3.0), (5.0, -3.0, 2.0), (10.0, -3.0, 0.0), (-15.0, 2.0, 3.0)):
        got = _np(*S.torque_band(np.float64(w), ts, w0, 3.0))
        np.testing.assert_allclose(got, [lo, hi])
    np.testing.assert_allclose(_np(*S.torque_band(np.float64(5.0), ts, w0)), [-6.0, 2.0])
    np.testing.assert_allclose(_np(*S.torque_band(np.float64(50.0), np.inf, np.inf, 3.0)), [-3, 3])


def test_bad_supports_are_refused():
    with pytest.raises(ValueError, match="collinear"):
        S.supports(0.4, [(0.0, 0.5)])
    with pytest.raises(ValueError, match="at least one finite caster"):
        S.supports(0.4, [])


@pytest.mark.slow  # MuJoCo; about 1 s
def test_normal_forces_agree_with_mujoco_standing_and_braking():
    """The exported robot (Drishti with K_y = 0.35 kg m, COM 0.3 m high, one caster at
    (-0.374, 0.05)) in MuJoCo: contact normal forces at rest and 0.3 s into a -3 N m
    brake from 1.5 m/s, against ours from the same masses and MuJoCo's wheel rates and
    accelerations (wheel spin J = the wheel body's own inertia: MuJoCo's armature has no
    momentum). Measured within 4.5e-4 W (the soft contacts tilt the chassis); bound 1e-3 W.
    A -6 N m brake lifts MuJoCo's caster (its force 0) where ours is negative (tipped)."""
    mujoco = pytest.importorskip("mujoco")
    import wmr_jax
    from wmr_jax.io import export_mjcf as E

    p = wmr_jax.RobotParams.drishti()._replace(K_y=0.35)
    casters, com_z = [(-0.374, 0.05)], 0.3
    m = E.model(p, casters=casters, com_z=com_z, timestep=0.002)
    m.opt.gravity[:] = [0.0, 0.0, -G]
    d = mujoco.MjData(m)
    lay = E.mass_layout(p)
    wh, b, r = lay["wheel"], lay["b"], lay["r"]
    v = p.to_dict()
    mass = np.array([v["m"]])  # the whole robot at its COM (straight motion: exact)
    pos = np.array([[v["d"] - v["K"] / v["m"], -v["K_y"] / v["m"], com_z]])
    sup = S.supports(b, casters)
    ids = [m.geom(n).id for n in ("right_tyre", "left_tyre", "caster")]

    def mujoco_forces():
        out, f = np.zeros(3), np.zeros(6)
        for i in range(d.ncon):
            mujoco.mj_contactForce(m, d, i, f)
            c = d.contact[i]
            out += [f[0] * (g in (c.geom1, c.geom2)) for g in ids]
        return out

    def ours():
        thd, thdd = d.qvel[6:8].copy(), d.qacc[6:8].copy()
        ld = S.load(mass, *pos.T, S.motion(r, b, thd, thdd), wh["spin"], thd, thdd)
        return np.asarray(S.normal_forces(sup, ld)), float(ld.weight), ld

    for _ in range(1000):
        mujoco.mj_step(m, d)
    mujoco.mj_forward(m, d)
    n, w, _ = ours()
    np.testing.assert_allclose(mujoco_forces(), n, atol=1e-3 * w)
    assert n.min() > 0.1 * w
    d.qvel[0], d.qvel[6:8] = 1.5, 1.5 / r
    for tau, steps in ((-3.0, 150), (-6.0, 150)):
        for _ in range(steps):
            d.ctrl[:] = tau
            mujoco.mj_step(m, d)
        mujoco.mj_forward(m, d)
        assert d.qvel[0] > 0.3  # still moving forward, braking
        n, w, ld = ours()
        mj = mujoco_forces()
        if tau == -3.0:
            np.testing.assert_allclose(mj, n, atol=1e-3 * w)
            assert 0 < n[2] < 0.5 * w / 3  # the caster unloads under the brake
        else:
            assert mj[2] == 0.0 and n[2] < 0 and bool(S.tipped(sup, ld))


@pytest.mark.slow  # the closed loop compiles (about 10 s)
def test_the_check_of_saved_runs_finds_tipping_and_traction():
    """Drishti as a robot file with its COM 0.3 m high, the paper distribution without
    payloads, 2 s of the circle: with 40 kg carried 0.3 m ahead of the axle (its caster is
    behind) the run is TIPPED from the first intervals; the same runs with mu = 0.01
    lose traction; the unloaded robot with mu = 0.8 is OK."""
    import dataclasses

    import wmr_jax as W
    from wmr_jax.model import distributions as D
    from wmr_jax.model import robot as R
    from wmr_jax.model.scenario import Batch
    from wmr_jax.simulation import support_check as SC
    from wmr_jax.simulation.status import OK, TIPPED, TRACTION

    p = W.RobotParams.drishti()
    dist = D.preset("none", 2.0)
    batch, _ = D.sample(dist, jax.random.PRNGKey(0), 2)
    pl = batch.scenario.payload
    pl = pl._replace(mass=pl.mass.at[1, 0].set(40.0), px=pl.px.at[1, 0].set(0.3),
                     t_off=pl.t_off.at[1, 0].set(np.inf))  # fmt: skip
    batch = Batch(batch.params, batch.scenario._replace(payload=pl))
    res = W.simulate("circle", "smctd", scenario=batch.scenario, params=batch.params,
                     nominal=p, t_final=2.0, save=True, sat="hard")  # fmt: skip
    robot = R.Robot(p, caster_x=-0.374, com_z=0.3)
    out = SC.check(R.support_model(robot, spin=0.0069), batch, res, 0.1)
    assert out["status"].tolist() == [OK, TIPPED], out
    assert out["t_tip"][1] <= 0.3 and out["min_margin"][0] > 0.02
    slippery = dataclasses.replace(robot, mu=0.01)
    out = SC.check(R.support_model(slippery, spin=0.0069), batch, res, 0.1)
    assert out["status"][0] == TRACTION and out["traction_s"][0] >= SC.DWELL
    assert out["max_traction"][0] > 1
