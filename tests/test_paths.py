"""References: constraint consistency, exact derivatives, the paper's geometry."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wmr_jax as W
from wmr_jax import dynamics as D
from wmr_jax import paths

pytestmark = pytest.mark.usefixtures("x64")

P = W.RobotParams.drishti


def _residual(p, ref):
    A = jax.vmap(lambda q: D.constraint_matrix(p, q))(ref.q)
    return float(jnp.max(jnp.abs(jnp.einsum("tij,tj->ti", A, ref.qd))))


@pytest.mark.parametrize("make", [paths.circle, paths.lawnmower, paths.figure8])
def test_consistent_references_satisfy_constraints_and_derivatives(make):
    p = P()
    path = make()
    td = 0.05
    ref = path.sample(p, path.t_final, td)
    assert ref.q.shape == (int(round(path.t_final / td)) + 1, 5)
    assert _residual(p, ref) < 1e-12
    # qd and qdd are the time derivatives of q and qd (central differences, O(td^2))
    fd_q = (ref.q[2:] - ref.q[:-2]) / (2 * td)
    fd_qd = (ref.qd[2:] - ref.qd[:-2]) / (2 * td)
    scale_q = float(jnp.max(jnp.abs(ref.qd))) + 1
    scale_qd = float(jnp.max(jnp.abs(ref.qdd))) + 1
    assert float(jnp.max(jnp.abs(fd_q - ref.qd[1:-1]))) < 2e-3 * scale_q
    assert float(jnp.max(jnp.abs(fd_qd - ref.qdd[1:-1]))) < 5e-3 * scale_qd


def test_circle_geometry():
    p = P()
    ref = paths.circle().sample(p, 25.0, 0.1)
    # the reference point rides the R = 1.5 circle centred at (0, 1.5), starting at (1.5, 1.5)
    rad = jnp.hypot(ref.q[:, 0], ref.q[:, 1] - 1.5)
    np.testing.assert_allclose(rad, 1.5, atol=1e-12)
    np.testing.assert_allclose(ref.q[0, :2], [1.5, 1.5], atol=1e-12)
    # heading phi = w t + pi/2 - asin(d/R), constant wheel rates
    np.testing.assert_allclose(ref.q[:, 2], 0.25 * ref.t + np.pi / 2 - np.arcsin(0.1 / 1.5), atol=1e-9)
    np.testing.assert_allclose(ref.qd[:, 3], ref.qd[0, 3], atol=1e-12)
    assert float(ref.qd[0, 3]) > float(ref.qd[0, 4]) > 0  # turning left, both forward


def test_literal_circle_violates_constraints():
    """The printed circle faces +x while it leaves (1.5, 1.5) along +y (MODEL.md 3)."""
    p = P()
    ref = paths.circle(literal=True).sample(p, 25.0, 0.1)
    np.testing.assert_allclose(ref.q[0], [1.5, 1.5, 0, 0, 0], atol=1e-12)
    assert _residual(p, ref) > 0.3


def test_lawnmower_wheel_rates_are_the_square_wave():
    p = P()
    ref = paths.lawnmower().sample(p, 50.0, 0.1)
    t = ref.t
    np.testing.assert_allclose(ref.qd[:, 3], paths.square_wave(t), atol=1e-12)
    np.testing.assert_allclose(ref.qd[:, 4], paths.square_wave(t - 12.5), atol=1e-12)
    np.testing.assert_allclose(ref.q[0], 0, atol=1e-12)
    # phi = (r/b) int (wr - wl) dt
    wr = lambda s: paths.square_wave(s)
    ts = jnp.linspace(0, 50, 20001)
    integrand = p.r / p.b * (wr(ts) - wr(ts - 12.5))
    phi = jnp.concatenate([jnp.zeros(1), jnp.cumsum(0.5 * (integrand[1:] + integrand[:-1]) * (ts[1] - ts[0]))])
    np.testing.assert_allclose(ref.q[:, 2], jnp.interp(t, ts, phi), atol=1e-6)
    # the square wave swings between c = 1.6 and a = 3 rad/s (Fourier ringing aside)
    sq = paths.square_wave(jnp.asarray([0.0, 12.5]))
    np.testing.assert_allclose(sq, [3.0, 1.6], atol=0.1)


def test_user_planar_path_follows_the_curve():
    p = P()
    path = paths.planar(lambda t: (0.3 * t, 0.5 * jnp.sin(0.2 * t)), size_m=1.0, t_final=20.0)
    ref = path.sample(p, 20.0, 0.1)
    np.testing.assert_allclose(ref.q[:, 0], 0.3 * ref.t, atol=1e-12)
    assert _residual(p, ref) < 1e-12


def test_unknown_path_name():
    with pytest.raises(ValueError, match="unknown path 'square'"):
        paths.get("square")
