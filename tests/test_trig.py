"""The hot path's sin / cos (wmr_jax.xla._trig) against float64 NumPy: accuracy in ulp over
the documented ranges, the quadrants, nan and inf, exact-formula derivatives against
central differences, and the heading wrap against atan2(sin, cos)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wmr_jax.xla import _trig

RANGES = {np.float32: 1e4, np.float64: 1e6}


def _points(dtype):
    rng = np.random.default_rng(0)
    big = RANGES[dtype]
    x = np.concatenate(
        [
            rng.uniform(-4, 4, 20000),
            rng.uniform(-big, big, 20000),
            np.arange(-64, 65) * (np.pi / 4),  # the quadrant boundaries
            [0.0, -0.0, 1e-30, -1e-30, big, -big],
        ]
    )
    return x.astype(dtype)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_sin_and_cos_are_within_two_ulp(dtype):
    with jax.enable_x64(dtype == np.float64):
        x = _points(dtype)
        s, c = jax.jit(_trig.sincos)(jnp.asarray(x))
        ulp = np.finfo(dtype).eps  # ulp of 1: the results lie in [-1, 1]
        xd = x.astype(np.float64)  # the argument as given, exactly
        err_s = np.max(np.abs(np.asarray(s, np.float64) - np.sin(xd)))
        err_c = np.max(np.abs(np.asarray(c, np.float64) - np.cos(xd)))
        assert err_s <= 2 * ulp and err_c <= 2 * ulp, (err_s / ulp, err_c / ulp)
        assert s.dtype == dtype and c.dtype == dtype
        # odd and even, exactly (the same compiled program on -x)
        s2, c2 = jax.jit(_trig.sincos)(jnp.asarray(-x))
        np.testing.assert_array_equal(np.asarray(s2), -np.asarray(s))
        np.testing.assert_array_equal(np.asarray(c2), np.asarray(c))


def test_nan_and_inf_give_nan():
    s, c = _trig.sincos(jnp.asarray([np.nan, np.inf, -np.inf], jnp.float32))
    assert np.all(np.isnan(np.asarray(s))) and np.all(np.isnan(np.asarray(c)))


@pytest.mark.usefixtures("x64")
def test_derivatives_are_the_formulas_and_match_central_differences():
    x = jnp.asarray([-7.3, -1.0, 0.0, 0.4, 2.9, 1000.25])
    ds = jax.vmap(jax.grad(_trig.sin))(x)
    dc = jax.vmap(jax.grad(lambda v: _trig.sincos(v)[1]))(x)
    s, c = _trig.sincos(x)
    np.testing.assert_array_equal(np.asarray(ds), np.asarray(c))
    np.testing.assert_array_equal(np.asarray(dc), -np.asarray(s))
    h = 1e-6
    fd = (np.sin(np.asarray(x) + h) - np.sin(np.asarray(x) - h)) / (2 * h)
    np.testing.assert_allclose(np.asarray(ds), fd, rtol=0, atol=1e-9)
    # second order through the custom rule
    d2 = jax.vmap(jax.grad(jax.grad(_trig.sin)))(x)
    np.testing.assert_allclose(np.asarray(d2), -np.sin(np.asarray(x)), rtol=0, atol=1e-15)


@pytest.mark.usefixtures("x64")
def test_wrap_angle_is_atan2_of_sin_and_cos():
    x = np.linspace(-60.0, 60.0, 100001)
    w = np.asarray(_trig.wrap_angle(jnp.asarray(x)))
    ref = np.arctan2(np.sin(x), np.cos(x))
    assert np.all(np.abs(w) <= np.pi)
    d = np.abs(w - ref)
    d = np.minimum(d, np.abs(d - 2 * np.pi))  # +pi and -pi are the same heading
    assert np.max(d) < 1e-13
    small = np.linspace(-3.1, 3.1, 1001)
    np.testing.assert_array_equal(np.asarray(_trig.wrap_angle(jnp.asarray(small))), small)
