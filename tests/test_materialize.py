"""``_util.materialize``: the stores that keep XLA's CPU fusion from recomputing the RK4
stages and the time-varying
plant (docs/performance_log.md#stores-against-recomputation) change no number.

The closed loop with the stores (the CPU default) and without them (``store_for``
returning the identity, the GPU path) must agree to round-off, forward and in the gradient, with
every effect of the plant switched on. Not bit for bit: the stores move XLA's fusion
boundaries, and with them where LLVM contracts a multiply and an add into one FMA and
the order in which reverse mode sums cotangents (measured, 1 s horizon: float32 up to
3.5e-5 relative in the closed loop's outputs, float64 8e-15). The test is in float64,
where a real change of the physics could not hide. And the stores must be in the
compiled program (fewer arithmetic instructions per substep, conditionals present)."""

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wmr_jax as W
from wmr_jax import _util
from wmr_jax.model.distributions import Distribution, sample
from wmr_jax.simulation import loop as L

T_FINAL, SUB = 1.0, 3


def _setup():
    p = W.RobotParams.drishti()
    ref = W.paths.get("circle").sample(p, T_FINAL, 0.1)
    dist = Distribution(delay=(0.0, 0.03), tau_lag=(0.0, 0.03), t_final=T_FINAL)
    batch, _ = sample(dist, jax.random.PRNGKey(3), 4)
    return p, ref, batch.scenario


def _run(setup, stores: bool, monkeypatch, actuator=True):
    p, ref, sc = setup
    if not stores:
        monkeypatch.setattr(L, "store_for", lambda i: _util.identity)
    spec = W.Spec(td=0.1, substeps=SUB, save=True, noise=True, actuator=actuator)

    def loss(lam, sc):
        def one(s):
            return W.closed_loop(
                W.Problem.from_reference(ref, p, spec), p, W.gains()._replace(lam=lam), s
            )

        r = jax.vmap(one)(sc)
        return jnp.mean(r.metrics["avg_path_err_mm"]), r

    (v, r), g = jax.jit(jax.value_and_grad(loss, has_aux=True))(W.gains().lam, sc)
    monkeypatch.undo()
    return v, r, g


@pytest.mark.slow
@pytest.mark.parametrize("actuator", [True, False])
def test_stores_change_nothing_but_round_off(monkeypatch, actuator, x64):
    if jax.default_backend() != "cpu":
        pytest.skip("the stores exist on CPU only")
    setup = _setup()
    v1, r1, g1 = _run(setup, True, monkeypatch, actuator)
    v0, r0, g0 = _run(setup, False, monkeypatch, actuator)
    assert np.isfinite(float(v1))
    leaves1 = [v1, g1] + jax.tree_util.tree_leaves(r1)
    leaves0 = [v0, g0] + jax.tree_util.tree_leaves(r0)
    for a, b in zip(leaves1, leaves0, strict=True):
        a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
        np.testing.assert_array_equal(np.isfinite(a), np.isfinite(b))
        ok = np.isfinite(b)
        a, b = a[ok], b[ok]
        np.testing.assert_array_less(np.abs(a - b), 1e-12 * (np.abs(b) + 1e-3))


def test_materialize_is_the_identity_with_its_gradient():
    x = (jnp.linspace(0.0, 1.0, 5), jnp.float32(2.0))

    def f(x, tok):
        a, b = _util.materialize((jnp.sin(x[0]) * x[1], x[1] ** 2), tok)
        return jnp.sum(a) + b

    tok = jnp.asarray(True)
    assert float(f(x, tok)) == float(f(x, None))
    g1, g0 = jax.grad(f)(x, tok), jax.grad(f)(x, None)
    for a, b in zip(jax.tree_util.tree_leaves(g1), jax.tree_util.tree_leaves(g0), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def _arith_ops(hlo: str) -> int:
    return len(re.findall(r"= \S+ (?:multiply|add|subtract|divide|sine|cosine|select)\(", hlo))


@pytest.mark.slow
def test_the_stores_are_in_the_compiled_loop(monkeypatch):
    """Deterministic for a given XLA: the program with the stores has conditionals and
    clearly fewer arithmetic instructions (XLA recomputed the stages several times)."""
    if jax.default_backend() != "cpu":
        pytest.skip("the stores exist on CPU only")
    p, ref, sc = _setup()
    spec = W.Spec(td=0.1, substeps=SUB, save=False, noise=False, actuator=False)
    n = sc.tau_max.shape[0]
    off = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (n,) + a.shape), W.Actuator.off())
    sc = sc._replace(actuator=off)

    def text():
        f = jax.jit(
            jax.vmap(
                lambda s: (
                    W.closed_loop(W.Problem.from_reference(ref, p, spec), p, W.gains(), s).metrics
                )
            )
        )
        return f.lower(sc._replace(sensing=jax.tree_util.tree_map(jnp.zeros_like, sc.sensing)))

    with_stores = text().compile().as_text()
    monkeypatch.setattr(L, "store_for", lambda i: _util.identity)
    without = text().compile().as_text()
    assert " conditional(" in with_stores and " conditional(" not in without
    assert _arith_ops(with_stores) < 0.7 * _arith_ops(without)
