"""Property tests (hypothesis) over random valid robots, states and torques, in float64:
the dynamics invariants hold for every draw, not only for Drishti.

- the reduced form (wheel_accel, body frame) equals the matrix reduced form
  (reduced_accel_matrix) and the KKT constrained form (constrained_accel);
- the KKT multipliers satisfy eq. (9) row by row: M qdd + V = B tau - A^T lam;
- A(q) qdot = a (0 for the ideal contact, the skid velocity otherwise), A S = 0;
- M(q) is symmetric positive definite;
- the kinetic-energy rate equals the input power tau . eta (constraint forces do no work).
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import wmr_jax as W
from wmr_jax.model import dynamics as D

SETTINGS = settings(
    max_examples=30, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)


def fl(lo, hi):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


@st.composite
def robots(draw):
    """Valid robots from a COM and an inertia about it (so m I - K^2 - K_y^2 = m I_com > 0)."""
    return dict(
        m=draw(fl(2.0, 150.0)),
        x_com=draw(fl(-0.4, 0.4)),
        y_com=draw(fl(-0.2, 0.2)),
        I_com=draw(fl(0.05, 20.0)),
        Iw=draw(fl(1e-3, 0.5)),
        d=draw(fl(0.0, 0.4)),
        b=draw(fl(0.15, 1.0)),
        r=draw(fl(0.02, 0.4)),
    )


@st.composite
def states(draw):
    q = (
        [draw(fl(-5.0, 5.0)) for _ in range(2)]
        + [draw(fl(-np.pi, np.pi))]
        + [draw(fl(-50.0, 50.0)) for _ in range(2)]
    )
    eta = [draw(fl(-10.0, 10.0)) for _ in range(2)]
    tau = [draw(fl(-20.0, 20.0)) for _ in range(2)]
    return np.asarray(q), np.asarray(eta), np.asarray(tau)


@st.composite
def contacts(draw):
    """None (ideal) or a slipping/skidding contact with rates."""
    if draw(st.booleans()):
        return None
    return (
        draw(fl(0.5, 1.0)),
        draw(fl(0.5, 1.0)),
        draw(fl(-0.2, 0.2)),
        draw(fl(-0.2, 0.2)),
        draw(fl(-0.1, 0.1)),
        draw(fl(-0.5, 0.5)),
    )


def _contact(p, c):
    if c is None:
        return D.Contact.ideal(p.r)
    fr, fl_, dr, dl, vsk, vskd = (jnp.asarray(x) for x in c)
    return D.Contact(p.r * fr, p.r * fl_, p.r * dr, p.r * dl, vsk, vskd)


class Forms(NamedTuple):
    """Every form of the dynamics at one state (the scale of (9)'s terms last)."""

    qd: jax.Array
    etad: jax.Array
    etad_mat: jax.Array
    qdd_red: jax.Array
    qdd_kkt: jax.Array
    lam: jax.Array
    M: jax.Array
    V: jax.Array
    A: jax.Array
    S: jax.Array
    eq9: jax.Array
    Tdot: jax.Array
    scale9: jax.Array


@jax.jit
def _all_forms(p, c, q, eta, tau):
    qd = D.qdot(p, c, q, eta)
    etad = D.wheel_accel(p, c, eta, tau)
    etad_mat = D.reduced_accel_matrix(p, q, eta, tau, c)
    qdd_red = D.qddot(p, c, q, eta, etad)
    qdd_kkt, lam = D.constrained_accel(p, q, qd, tau, c)
    M, V = D.mass_matrix(p, q), D.coriolis(p, q, qd)
    A = D.constraint_matrix(p, q, c.a_r, c.a_l)
    S = D.null_space(p, q, c.a_r, c.a_l)
    eq9 = M @ qdd_kkt + V - (D.input_matrix(M.dtype) @ tau - A.T @ lam)
    # dT/dt along the motion: d/ds T(q + s qd, qd + s qdd) at s = 0
    _, Tdot = jax.jvp(lambda a, b: D.kinetic_energy(p, a, b), (q, qd), (qd, qdd_red))
    scale9 = jnp.abs(M) @ jnp.abs(qdd_kkt) + jnp.abs(V) + jnp.abs(A.T) @ jnp.abs(lam)
    scale9 = scale9 + jnp.sum(jnp.abs(tau))
    return Forms(qd, etad, etad_mat, qdd_red, qdd_kkt, lam, M, V, A, S, eq9, Tdot, scale9)


def _eval(robot, state, contact):
    with jax.enable_x64(True):
        p = W.RobotParams.from_com(**robot)
        q, eta, tau = (jnp.asarray(x, jnp.float64) for x in state)
        c = _contact(p, contact)
        out = Forms(*(np.asarray(v) for v in _all_forms(p, c, q, eta, tau)))
        return p, c, (np.asarray(q), np.asarray(eta), np.asarray(tau)), out


@SETTINGS
@given(robots(), states(), contacts())
def test_reduced_equals_matrix_and_kkt_forms(robot, state, contact):
    _, _, _, o = _eval(robot, state, contact)
    scale = 1.0 + np.max(np.abs(o.etad))
    np.testing.assert_allclose(o.etad, o.etad_mat, rtol=1e-9, atol=1e-9 * scale)
    np.testing.assert_allclose(o.qdd_kkt[3:5], o.etad, rtol=1e-8, atol=1e-8 * scale)
    qscale = 1.0 + np.max(np.abs(o.qdd_red))
    np.testing.assert_allclose(o.qdd_kkt, o.qdd_red, rtol=1e-8, atol=1e-8 * qscale)


@SETTINGS
@given(robots(), states(), contacts())
def test_multipliers_satisfy_eq9_row_by_row(robot, state, contact):
    _, _, _, o = _eval(robot, state, contact)
    assert np.all(np.isfinite(o.lam))
    # each of the five rows of (9), relative to the size of its own terms
    assert np.all(np.abs(o.eq9) <= 1e-9 * (1.0 + o.scale9)), (o.eq9, o.scale9)


@SETTINGS
@given(robots(), states(), contacts())
def test_constraints_hold_and_null_space(robot, state, contact):
    p, c, _, o = _eval(robot, state, contact)
    a = np.asarray([float(c.v_sk), 0.0, 0.0])  # (6) carries the skid velocity
    np.testing.assert_allclose(o.A @ o.qd, a, atol=1e-10 * (1 + np.max(np.abs(o.qd))))
    np.testing.assert_allclose(o.A @ o.S, 0.0, atol=1e-12)
    np.testing.assert_allclose(o.S[3:5], np.eye(2), atol=0)


@SETTINGS
@given(robots(), states())
def test_mass_matrix_symmetric_positive_definite(robot, state):
    _, _, _, o = _eval(robot, state, None)
    M = o.M
    np.testing.assert_array_equal(M, M.T)
    ev = np.linalg.eigvalsh(M)
    assert ev.min() > 0, ev
    # the reduced inertia H = S^T M S is positive definite too
    assert np.linalg.eigvalsh(o.S.T @ M @ o.S).min() > 0


@SETTINGS
@given(robots(), states())
def test_energy_rate_equals_input_power(robot, state):
    """Ideal contact, no friction: dT/dt = tau . eta (the constraint forces do no work)."""
    _, _, (q, eta, tau), o = _eval(robot, state, None)
    power = float(tau @ eta)
    scale = 1.0 + float(np.abs(tau) @ np.abs(eta)) + abs(float(o.Tdot))
    assert abs(float(o.Tdot) - power) <= 1e-9 * scale, (float(o.Tdot), power)
