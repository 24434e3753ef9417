"""Physics of the plant, tested against physics: an independent Lagrangian from the kinetic
energy, the KKT constrained form, invariants, analytic motions and RK4's order."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import plant_rhs

import wmr_jax as W
from wmr_jax.model import dynamics as D
from wmr_jax.model import payload as P
from wmr_jax.model.disturbances import Friction, friction_torque
from wmr_jax.model.integrate import rk4_step
from wmr_jax.model.scenario import nominal

pytestmark = pytest.mark.usefixtures("x64")


def _params(Ky=0.0):
    return W.RobotParams.drishti()._replace(K_y=Ky)


def _random_states(n, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-2, 2, (n, 5))
    eta = rng.uniform(-4, 4, (n, 2))
    tau = rng.uniform(-5, 5, (n, 2))
    return jnp.asarray(q), jnp.asarray(eta), jnp.asarray(tau)


def _rolling_samples(Ky, seed, n=10):
    """(params, the ideal rolling contact, n random (q, eta, tau) samples)."""
    p = _params(Ky)
    q, eta, tau = _random_states(n, seed=seed)
    return p, D.Contact.ideal(p.r), list(zip(q, eta, tau, strict=True))


def _contact(seed):
    rng = np.random.default_rng(seed)
    r = 0.096
    return D.Contact(
        *(
            jnp.asarray(v)
            for v in (
                r * rng.uniform(0.7, 1),
                r * rng.uniform(0.7, 1),
                rng.uniform(-0.1, 0.1),
                rng.uniform(-0.1, 0.1),
                rng.uniform(-0.05, 0.05),
                rng.uniform(-0.3, 0.3),
            )
        )
    )


def kinetic_energy_lagrangian(p, q, qd):
    """T of docs/model.md (with the lateral moment K_y), written from scratch."""
    _x, _y, phi = q[0], q[1], q[2]
    xd, yd, w = qd[0], qd[1], qd[2]
    return (
        0.5 * p.m * (xd**2 + yd**2)
        + w
        * (
            p.K * (xd * jnp.sin(phi) - yd * jnp.cos(phi))
            + p.K_y * (xd * jnp.cos(phi) + yd * jnp.sin(phi))
        )
        + 0.5 * p.I * w**2
        + 0.5 * p.Iw * (qd[3] ** 2 + qd[4] ** 2)
    )


@pytest.mark.parametrize("Ky", [0.0, 0.8])
def test_mass_matrix_and_coriolis_from_kinetic_energy(Ky):
    """M = d2T/dqd2 and V = (d2T/dqd dq) qd - dT/dq: the paper's M and V (eq. 9)."""
    p = _params(Ky)
    q, eta, _ = _random_states(5)
    for i in range(5):
        qd = jnp.asarray(np.random.default_rng(i).normal(size=5))

        def T(a, b):
            return kinetic_energy_lagrangian(p, a, b)

        M = jax.hessian(T, argnums=1)(q[i], qd)
        mixed = jax.jacfwd(jax.grad(T, argnums=1), argnums=0)(q[i], qd)
        V = mixed @ qd - jax.grad(T, argnums=0)(q[i], qd)
        np.testing.assert_allclose(D.mass_matrix(p, q[i]), M, atol=1e-12)
        np.testing.assert_allclose(D.coriolis(p, q[i], qd), V, atol=1e-12)


def test_null_space_annihilates_constraints():
    p = _params()
    q, _, _ = _random_states(10)
    for qi in q:
        np.testing.assert_allclose(D.constraint_matrix(p, qi) @ D.null_space(p, qi), 0, atol=1e-14)


@pytest.mark.parametrize("Ky,slip", [(0.0, False), (0.8, False), (0.0, True), (0.8, True)])
def test_reduced_equals_constrained_and_multipliers_satisfy_eq9(Ky, slip):
    """Three formulations agree: body-frame reduced form, S^T M S matrix form, KKT with lam."""
    p = _params(Ky)
    q, eta, tau = _random_states(8, seed=1)
    for i in range(8):
        c = _contact(i) if slip else D.Contact.ideal(p.r)
        etad = D.wheel_accel(p, c, eta[i], tau[i])
        etad_mat = D.reduced_accel_matrix(p, q[i], eta[i], tau[i], c)
        qd = D.qdot(p, c, q[i], eta[i])
        qdd_kkt, lam = D.constrained_accel(p, q[i], qd, tau[i], c)
        qdd_red = D.qddot(p, c, q[i], eta[i], etad)
        np.testing.assert_allclose(etad, etad_mat, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(qdd_red, qdd_kkt, rtol=1e-10, atol=1e-10)
        # eq. (9) row by row: M qdd + V = B tau - A^T lam
        A = D.constraint_matrix(p, q[i], c.a_r, c.a_l)
        lhs = D.mass_matrix(p, q[i]) @ qdd_red + D.coriolis(p, q[i], qd)
        rhs = D.input_matrix() @ tau[i] - A.T @ lam
        np.testing.assert_allclose(lhs, rhs, atol=1e-9)
        # the multipliers are the paper's closed form (docs/model.md)
        M = D.mass_matrix(p, q[i])
        if not slip:
            Adot = jax.jvp(
                lambda ph, qi=q[i]: D.constraint_matrix(p, qi.at[2].set(ph)), (q[i][2],), (qd[2],)
            )[1]
            Mi = jnp.linalg.inv(M)
            lam2 = jnp.linalg.solve(
                A @ Mi @ A.T,
                A @ Mi @ (D.input_matrix() @ tau[i] - D.coriolis(p, q[i], qd)) + Adot @ qd,
            )
            np.testing.assert_allclose(lam, lam2, rtol=1e-9, atol=1e-9)


def test_constraint_forces_do_no_work():
    p, c, samples = _rolling_samples(0.5, seed=2)
    for q, eta, tau in samples:
        qd = D.qdot(p, c, q, eta)
        _, lam = D.constrained_accel(p, q, qd, tau)
        assert abs(float(qd @ (D.constraint_matrix(p, q).T @ lam))) < 1e-10 * (
            1 + float(jnp.abs(lam).max())
        )


def _random_torques(n, seed):
    rng = np.random.default_rng(seed)
    return jnp.asarray(rng.uniform(-4, 4, (n, 2)))


@pytest.mark.slow
def test_constraint_residual_long_random_torque_rollout():
    p = _params()
    res = W.simulate_open_loop(p, _random_torques(3000, 3), 0.01, substeps=2)
    A = jax.vmap(lambda q: D.constraint_matrix(p, q))(res.q)
    resid = jnp.einsum("tij,tj->ti", A, res.qdot)
    assert float(jnp.max(jnp.linalg.norm(resid, axis=1))) <= 1e-10
    assert float(jnp.max(jnp.abs(res.q[:, 2]))) > 1.0  # it really moved and turned


def _energy_budget(p, sc, torques, hold, sub):
    """Integrate (q, eta, input work, friction loss) with RK4; return dT, work, losses."""
    h = hold / sub

    def T_of(q, eta):
        return D.kinetic_energy(p, q, D.qdot(p, D.Contact.ideal(p.r), q, eta))

    @jax.jit
    def run(y):
        def interval(y, k):
            tau = torques[k]
            f = plant_rhs(p, sc, tau)

            def g(t, yy):
                dq, de = f(t, (yy[0], yy[1]))
                return (
                    dq,
                    de,
                    jnp.sum(tau * yy[1]),
                    jnp.sum(friction_torque(sc.friction, yy[1]) * yy[1]),
                )

            for j in range(sub):
                y = rk4_step(g, k * hold + j * h, y, h)
            return y, None

        return jax.lax.scan(interval, y, jnp.arange(torques.shape[0]))[0]

    y0 = (jnp.zeros(5), jnp.asarray([1.0, -0.5]), jnp.zeros(()), jnp.zeros(()))
    y = run(y0)
    return T_of(y[0], y[1]) - T_of(y0[0], y0[1]), y[2], y[3]


@pytest.mark.slow
def test_power_balance_with_friction():
    """T(t) - T(0) equals the work of the wheel torques minus the friction losses, to
    integration accuracy (the mismatch falls at RK4's order when the step is halved)."""
    p = _params(0.3)
    sc = nominal()._replace(friction=Friction.typical())
    rng = np.random.default_rng(4)
    torques = jnp.asarray(rng.uniform(0.5, 4.0, (100, 2)))
    mism = []
    for sub in (4, 8):
        dT, work_in, losses = _energy_budget(p, sc, torques, 0.02, sub)
        assert float(dT) > 1.0 and float(losses) > 0.1 * float(dT)  # both terms matter
        mism.append(abs(float(dT - (work_in - losses))))
    assert mism[0] < 1e-6 * float(dT)
    assert mism[1] < mism[0] / 8


def test_energy_rate_is_input_power_instantaneous():
    p, c, samples = _rolling_samples(0.7, seed=5)

    def T(qq, ee):
        return D.kinetic_energy(p, qq, D.qdot(p, c, qq, ee))

    for q, eta, tau in samples:
        etad = D.wheel_accel(p, c, eta, tau)
        dq = D.qdot(p, c, q, eta)
        dT = jax.jvp(T, (q, eta), (dq, etad))[1]
        np.testing.assert_allclose(float(dT), float(tau @ eta), rtol=1e-10, atol=1e-10)


@pytest.mark.slow
def test_mirror_symmetry():
    p = _params()
    tau = _random_torques(300, 6)
    a = W.simulate_open_loop(p, tau, 0.02, substeps=2)
    b = W.simulate_open_loop(p, tau[:, ::-1], 0.02, substeps=2)
    np.testing.assert_allclose(b.q[:, 0], a.q[:, 0], atol=1e-10)
    np.testing.assert_allclose(b.q[:, 1], -a.q[:, 1], atol=1e-10)
    np.testing.assert_allclose(b.q[:, 2], -a.q[:, 2], atol=1e-10)
    np.testing.assert_allclose(b.q[:, 3:5], a.q[:, 4:2:-1], atol=1e-10)
    assert float(jnp.max(jnp.abs(a.q[:, 1]))) > 0.1


@pytest.mark.slow
def test_straight_line_analytic():
    """Equal torques from rest: phi = y = 0 and x = r thd' t^2 / 2, thd' = tau/(m r^2/2 + Iw)."""
    p = _params()
    tau = 2.0
    n, dt = 100, 0.02
    res = W.simulate_open_loop(p, jnp.full((n, 2), tau), dt)
    t = res.t
    acc = tau / (p.m * p.r**2 / 2 + p.Iw)
    np.testing.assert_allclose(res.q[:, 1], 0, atol=1e-12)
    np.testing.assert_allclose(res.q[:, 2], 0, atol=1e-12)
    np.testing.assert_allclose(res.q[:, 3], 0.5 * acc * t**2, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(res.q[:, 0], p.r * 0.5 * acc * t**2, rtol=1e-10, atol=1e-12)
    # the multipliers: no lateral force needed, rolling forces lam_2 = lam_3
    np.testing.assert_allclose(res.lam[:, 1], res.lam[:, 2], rtol=1e-9)


def test_pure_spin_analytic():
    """Opposite torques, COM on the axle (m x_G = 0): the axle midpoint stays put,
    phi'' = 2 r tau / (b (h11 - h12)) and P circles Q at radius d."""
    base = _params()
    p = base._replace(K=base.m * base.d)  # x_G = 0
    tau, n, dt = 1.5, 100, 0.02
    res = W.simulate_open_loop(p, jnp.tile(jnp.asarray([[tau, -tau]]), (n, 1)), dt, substeps=2)
    h11, h12, _ = D.reduced_inertia(p)
    phidd = 2 * p.r * tau / (p.b * (h11 - h12))
    np.testing.assert_allclose(res.q[:, 2], 0.5 * phidd * res.t**2, rtol=1e-9, atol=1e-12)
    Qx = res.q[:, 0] - p.d * jnp.cos(res.q[:, 2])
    Qy = res.q[:, 1] - p.d * jnp.sin(res.q[:, 2])
    np.testing.assert_allclose(Qx, -p.d, atol=1e-10)
    np.testing.assert_allclose(Qy, 0.0, atol=1e-10)
    assert float(res.q[-1, 2]) > 1.0


@pytest.mark.slow
def test_rk4_fourth_order_convergence():
    p = _params(0.4)
    T, coarse = 2.0, 20
    t_fine = jnp.arange(coarse) * (T / coarse)
    torques = jnp.stack([2 + jnp.sin(3 * t_fine), 1 - jnp.cos(2 * t_fine)], axis=1)
    qd0 = D.qdot(p, D.Contact.ideal(p.r), jnp.zeros(5), jnp.asarray([2.0, 0.5]))
    ref = W.simulate_open_loop(p, torques, T / coarse, qdot0=qd0, substeps=256).q[-1]
    errs = []
    for s in (1, 2, 4):
        q = W.simulate_open_loop(p, torques, T / coarse, qdot0=qd0, substeps=s).q[-1]
        errs.append(float(jnp.linalg.norm(q - ref)))
    rates = [np.log2(errs[i] / errs[i + 1]) for i in range(2)]
    assert errs[0] > 1e-9
    assert all(3.7 < r < 4.3 for r in rates), (errs, rates)


def test_payload_parallel_axis_matches_from_com():
    """A point payload composes like rigid bodies: same as building the combined robot."""
    base = W.RobotParams.drishti()
    mp, px, py = 6.0, 0.15, 0.05
    pl = P.items([mp], [px], [py], [0.0], [jnp.inf])
    got = P.apply(base, pl, jnp.asarray(1.0))
    m = base.m + mp
    xg0 = base.d - base.K / base.m  # chassis COM ahead of the axle
    xg = (base.m * xg0 + mp * px) / m
    yg = mp * py / m
    Icom0 = base.I - base.m * (xg0 - base.d) ** 2
    Icom = Icom0 + base.m * ((xg0 - xg) ** 2 + yg**2) + mp * ((px - xg) ** 2 + (py - yg) ** 2)
    want = W.RobotParams.from_com(
        m=m, x_com=xg, y_com=yg, I_com=Icom, Iw=base.Iw, d=base.d, b=base.b, r=base.r
    )
    for f in ("m", "K", "I", "K_y"):
        np.testing.assert_allclose(getattr(got, f), getattr(want, f), rtol=1e-12, err_msg=f)
    # the payload is absent before t_on
    pl2 = P.items([mp], [px], [py], [2.0], [3.0])
    np.testing.assert_allclose(P.apply(base, pl2, jnp.asarray(1.0)).m, base.m)
    np.testing.assert_allclose(P.apply(base, pl2, jnp.asarray(2.5)).m, m)


def test_params_validation_names_field():
    with pytest.raises(ValueError, match="RobotParams.m"):
        W.RobotParams.drishti()._replace(m=-1.0)
    with pytest.raises(ValueError, match="RobotParams.r"):
        W.RobotParams.drishti()._replace(r=0.0)
    with pytest.raises(ValueError, match="RobotParams.Iw"):
        W.RobotParams.drishti()._replace(Iw=float("nan"))
    with pytest.raises(ValueError, match=r"m\*I"):
        W.RobotParams.drishti()._replace(K=100.0)
