"""Derivatives of the closed loop against central finite differences, in float64, for the
gains AND plant parameters (payload mass and COM offset px through the scenario's payload
pytree, wheel radius of the true plant).

One flat parameter vector theta = (lam, psi, eps, w, payload mass, payload px, r) drives a
short closed loop (smooth sat, |sin| payload plus one point mass). Forward-mode JVPs along
every coordinate direction and a random one are compared with central differences, each
set computed by one vmapped call; reverse mode is compared with forward mode."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wmr_jax as W
from wmr_jax.model import scenario as S

T_FINAL, TD, NS = 1.5, 0.1, 2
NAMES = (
    [f"lam{i}" for i in range(5)]
    + [f"psi{i}" for i in range(5)]
    + [f"eps{i}" for i in range(5)]
    + [f"w{i}" for i in range(5)]
    + ["payload_mass", "payload_px", "r"]
)


def _setup(remat=True):
    nom = W.RobotParams.drishti()
    ref = W.paths.get("circle").sample(nom, T_FINAL, TD)
    spec = W.Spec(controller="smctd", sat="smooth", td=TD, substeps=NS, save=False, remat=remat)
    base = S.paper()
    theta0 = jnp.concatenate(
        [
            jnp.full(5, 2.0),
            jnp.full(5, 0.5),
            jnp.full(5, 0.5),
            jnp.asarray(W.controllers.DEFAULT_W),
            jnp.asarray([6.0, 0.15, 0.096]),
        ]
    )

    def loss(theta):
        g = W.Gains(theta[0:5], theta[5:10], theta[10:15], theta[15:20])
        pl = base.payload._replace(
            mass=base.payload.mass.at[0].set(theta[20]),
            px=base.payload.px.at[0].set(theta[21]),
            t_off=base.payload.t_off.at[0].set(jnp.inf),
        )
        plant = nom._replace(r=theta[22])
        r = W.closed_loop(
            W.Problem.from_reference(ref, nom, spec), plant, g, base._replace(payload=pl)
        )
        m = r.metrics
        # smooth in theta: rms path error [mm] plus a little control energy
        return m["rms_path_err_mm"] + 0.1 * m["control_energy"] + 0.0 * r.status

    return loss, theta0


@pytest.fixture(scope="module")
def x64_loss():
    with jax.enable_x64(True):
        loss, theta0 = _setup()
        rng = np.random.default_rng(0)
        dirs = np.eye(theta0.shape[0])
        v = rng.normal(size=theta0.shape[0])
        dirs = jnp.asarray(np.vstack([dirs, v / np.linalg.norm(v)]))
        yield loss, theta0, dirs


def _fd(loss, theta0, dirs, h):
    """Central differences along each direction, all in one vmapped call."""
    scale = jnp.maximum(jnp.abs(theta0), 0.1)
    steps = h * dirs * scale[None, :]
    pts = jnp.concatenate([theta0[None] + steps, theta0[None] - steps])
    vals = jax.jit(jax.vmap(loss))(pts)
    n = dirs.shape[0]
    hn = jnp.linalg.norm(steps, axis=1)
    return np.asarray((vals[:n] - vals[n:]) / (2 * hn)), np.asarray(hn)


@pytest.mark.slow
def test_jvp_matches_central_differences_gains_and_plant(x64_loss):
    loss, theta0, dirs = x64_loss
    assert theta0.dtype == jnp.float64
    # directional derivative per unit step in the scaled direction
    scale = jnp.maximum(jnp.abs(theta0), 0.1)
    sdirs = dirs * scale[None, :]
    sdirs = sdirs / jnp.linalg.norm(sdirs, axis=1, keepdims=True)
    jv = jax.jit(jax.vmap(lambda d: jax.jvp(loss, (theta0,), (d,))[1]))(sdirs)
    jv = np.asarray(jv)
    fd, _ = _fd(loss, theta0, dirs, 1e-5)
    assert np.all(np.isfinite(jv)) and np.all(np.isfinite(fd))
    # the plant parameters really matter (the test is not comparing zeros)
    for name in ("payload_mass", "payload_px", "r", "lam0", "psi1", "eps0", "w0"):
        i = NAMES.index(name)
        assert abs(jv[i]) > 1e-4, (name, jv[i])
    tol = 1e-5 * np.max(np.abs(fd)) + 1e-4 * np.abs(fd)
    bad = [
        (n, jv[i], fd[i]) for i, n in enumerate(NAMES + ["random"]) if abs(jv[i] - fd[i]) > tol[i]
    ]
    assert not bad, bad


@pytest.mark.slow
def test_reverse_mode_matches_forward_mode(x64_loss):
    loss, theta0, dirs = x64_loss
    g = np.asarray(jax.jit(jax.grad(loss))(theta0))
    jv = np.asarray(jax.jit(jax.vmap(lambda d: jax.jvp(loss, (theta0,), (d,))[1]))(dirs))
    np.testing.assert_allclose(g, jv[:-1], rtol=1e-8, atol=1e-10 * np.max(np.abs(g)))
    np.testing.assert_allclose(g @ np.asarray(dirs[-1]), jv[-1], rtol=1e-8)


@pytest.mark.slow
def test_reverse_mode_storing_every_step_is_the_same_gradient(x64_loss):
    """Spec.remat=False (reverse mode stores each control step instead of recomputing it)
    is the same derivative, and the compiled gradient really holds more temporaries."""
    loss, theta0, _ = x64_loss
    with jax.enable_x64(True):
        stored, _ = _setup(remat=False)
        f_re, f_st = jax.jit(jax.grad(loss)), jax.jit(jax.grad(stored))
        g_re, g_st = np.asarray(f_re(theta0)), np.asarray(f_st(theta0))
        mem = [f.lower(theta0).compile().memory_analysis().temp_size_in_bytes for f in (f_re, f_st)]
    assert np.linalg.norm(g_re) > 0
    np.testing.assert_allclose(g_st, g_re, rtol=1e-10, atol=1e-12 * np.max(np.abs(g_re)))
    assert mem[1] > 2 * mem[0], mem


def test_for_batch_stores_the_steps_of_small_batches_only(monkeypatch):
    prob = W.Problem.build("circle", "smctd", t_final=2.0)
    batch, _ = W.model.distributions.sample(W.Distribution(t_final=2.0), jax.random.PRNGKey(0), 4)
    assert prob.for_batch(batch).spec.remat is False
    # 4 scenarios x 20 steps x 10 substeps x 1 KiB (float32) = 800 KiB
    monkeypatch.setattr(W.simulation.problem, "STORE_BYTES", 700 * 1024)
    assert prob.for_batch(batch).spec.remat is True
