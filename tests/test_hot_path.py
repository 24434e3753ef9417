"""The one JAX expression of each time-varying effect pinned to the independent NumPy
reference (tests/numpy_reference.py) on random inputs, to round-off (float64): the
payload (``payload.apply``), the contact (``contact_at``), the plant's right-hand side
(``plant.make_plant``); and the noise-free measurement vs the noisy one at zero noise
(bit for bit)."""

import jax
import jax.numpy as jnp
import numpy as np
import numpy_reference as NR  # tests/numpy_reference.py
import pytest

import wmr_jax as W
from wmr_jax.model import payload as P
from wmr_jax.model.disturbances import (
    N_EVENTS,
    Friction,
    Sensing,
    Skid,
    Slip,
    contact_at,
    has_noise,
    measure,
)
from wmr_jax.model.plant import make_plant
from wmr_jax.model.scenario import nominal

pytestmark = pytest.mark.usefixtures("x64")
TIMES = np.linspace(-0.5, 12.0, 97)


def _payload(rng):
    n = P.N_ITEMS
    t_on = rng.uniform(0, 8, n)
    return P.Payload(
        jnp.asarray(rng.uniform(0, 5, n)),
        jnp.asarray(rng.uniform(-0.3, 0.2, n)),
        jnp.asarray(rng.uniform(-0.15, 0.15, n)),
        jnp.asarray(t_on),
        jnp.asarray(t_on + rng.uniform(0.5, 4, n)),
        jnp.asarray(rng.uniform(0, 10)),
        jnp.asarray(rng.uniform(0, 0.3)),
        jnp.asarray(rng.uniform(-0.1, 0.1)),
        jnp.asarray(rng.uniform(-0.1, 0.1)),
    )


def _events(rng):
    e = N_EVENTS
    slip = Slip(
        jnp.asarray(rng.uniform(0, 10, e)),
        jnp.asarray(rng.uniform(0.2, 2, e)),
        jnp.asarray(rng.uniform(0, 0.6, e)),
        jnp.asarray(rng.uniform(0, 0.6, e)),
        jnp.asarray(rng.uniform(-0.05, 0.05, 2)),
    )
    skid = Skid(
        jnp.asarray(rng.uniform(0, 10, e)),
        jnp.asarray(rng.uniform(0.2, 2, e)),
        jnp.asarray(rng.uniform(-0.2, 0.2, e)),
    )
    return slip, skid


def _params(rng):
    p = W.RobotParams.drishti()
    return p._replace(
        m=p.m * rng.uniform(0.8, 1.2),
        I=p.I * rng.uniform(0.8, 1.2),
        K=p.K + rng.uniform(-0.5, 0.5),
        K_y=rng.uniform(-0.3, 0.3),
    )


def _close(a, b, rtol=1e-13):
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b), strict=False):
        x, y = np.asarray(x), np.asarray(y)
        np.testing.assert_allclose(x, y, rtol=rtol, atol=rtol * (1.0 + np.max(np.abs(y))))


def _np(tree) -> dict:
    return {k: np.asarray(v, np.float64) for k, v in tree._asdict().items()}


@pytest.mark.parametrize("seed", range(4))
def test_payload_equals_the_numpy_reference(seed):
    rng = np.random.default_rng(seed)
    p, pl = _params(rng), _payload(rng)
    got = jax.vmap(lambda t: P.apply(p, pl, t))(jnp.asarray(TIMES))
    for i, t in enumerate(TIMES):
        want = NR.with_payload(NR.params_dict(p), _np(pl), float(t))
        for k in ("m", "K", "I", "K_y"):
            np.testing.assert_allclose(float(getattr(got, k)[i]), want[k], rtol=1e-12, atol=1e-12)
    # the payload really varies over these times (the comparison is not of constants)
    assert float(jnp.std(got.m)) > 0.1 and float(jnp.std(got.I)) > 0
    total = jax.vmap(lambda t: P.total_mass(pl, t))(jnp.asarray(TIMES))
    np.testing.assert_allclose(np.asarray(total), np.asarray(got.m) - float(p.m), rtol=1e-12)


@pytest.mark.parametrize("seed", range(4))
def test_contact_equals_the_numpy_reference(seed):
    rng = np.random.default_rng(seed)
    slip, skid = _events(rng)
    r = 0.096 * rng.uniform(0.9, 1.1)
    got = jax.vmap(lambda t: contact_at(r, slip, skid, t))(jnp.asarray(TIMES))
    for i, t in enumerate(TIMES):
        want = NR.contact(r, _np(slip), _np(skid), float(t))
        np.testing.assert_allclose([float(x[i]) for x in got], want, rtol=1e-12, atol=1e-12)
    assert float(jnp.std(got.a_r)) > 0 and float(jnp.max(jnp.abs(got.v_sk_dot))) > 0


@pytest.mark.parametrize("seed", range(4))
def test_plant_equals_the_numpy_reference(seed):
    rng = np.random.default_rng(seed)
    p = _params(rng)
    slip, skid = _events(rng)
    fr = Friction(
        jnp.asarray(rng.uniform(0, 1, 2)),
        jnp.asarray(rng.uniform(0, 1, 2)),
        jnp.asarray(rng.uniform(0.02, 0.2)),
    )
    sc = nominal()._replace(payload=_payload(rng), friction=fr, slip=slip, skid=skid)
    plant = make_plant(p, sc)
    for t in rng.uniform(0, 12, 8):
        q = jnp.asarray(rng.uniform(-2, 2, 5))
        eta = jnp.asarray(rng.uniform(-5, 5, 2))
        tau = jnp.asarray(rng.uniform(-10, 10, 2))
        y = tuple(q[i] for i in range(5)) + (eta[0], eta[1])
        got = jnp.stack(plant.rhs(tau)(y, plant.exo(jnp.asarray(t))))
        pt = NR.with_payload(NR.params_dict(p), _np(sc.payload), float(t))
        c = NR.contact(float(p.r), _np(slip), _np(skid), float(t))
        qd, etad = NR.plant(pt, c, _np(fr), np.asarray(tau), np.asarray(q), np.asarray(eta))
        _close(got, jnp.asarray(np.concatenate([qd, etad])), rtol=1e-11)


def test_noise_free_measurement_is_the_noisy_one_at_zero_noise():
    rng = np.random.default_rng(0)
    sn = Sensing.drishti()
    quiet = sn._replace(noise_q=jnp.zeros(5), noise_qd=jnp.zeros(5), quant_q=jnp.zeros(5))
    assert not has_noise(quiet)
    key = jax.random.PRNGKey(3)
    for k in range(5):
        q, qd = jnp.asarray(rng.normal(size=5)), jnp.asarray(rng.normal(size=5))
        a = measure(quiet, key, q, qd, k, noise=True)
        b = measure(quiet, key, q, qd, k, noise=False)
        for x, y in zip(a, b, strict=True):
            assert np.array_equal(np.asarray(x), np.asarray(y))
    # noise, or quantisation alone (the encoders), makes the sensing path active: the flag
    # then matters, and has_noise says so (Spec.for_scenario keeps the path)
    quant_only = sn._replace(noise_q=jnp.zeros(5), noise_qd=jnp.zeros(5))
    for active in (Sensing.drishti(), quant_only):
        assert has_noise(active)
        a = measure(active, key, q, qd, 0, noise=True)
        b = measure(active, key, q, qd, 0, noise=False)
        assert not np.array_equal(np.asarray(a[0]), np.asarray(b[0]))
    # quantisation alone: no noise added, q on the encoder grid
    a = measure(quant_only, key, q, qd, 0, noise=True)
    step = np.asarray(quant_only.quant_q)
    grid = step > 0
    np.testing.assert_allclose(
        np.asarray(a[0])[grid] / step[grid],
        np.round(np.asarray(a[0])[grid] / step[grid]),
        atol=1e-9,
    )
    np.testing.assert_array_equal(np.asarray(a[1]), np.asarray(qd))
