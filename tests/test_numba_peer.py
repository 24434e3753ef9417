"""The hand-written Numba closed loop of the benchmark (benchmarks/numba_loop.py) is the
same closed loop as wmr_jax.closed_loop: final state and mean path error agree to
round-off in float64 on the circle, SMC-TD, |sin| payload and wheel friction varied.

Skipped without numba (an optional benchmark extra: pip install "wmr-jax[bench]")."""

import os
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wmr_jax
from wmr_jax import scenario as S
from wmr_jax.disturbances import Friction

pytest.importorskip("numba")
sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(__file__)), "benchmarks"))
import numba_loop as NL  # noqa: E402

TD, SUB, T = 0.1, 10, 3.0
# (sin_amp kg, sin_freq Hz, sin_px m, sin_py m, viscous (r, l), coulomb (r, l), omega_c)
CASES = [
    (10.0, 0.05, -0.05, 0.0, (0.0, 0.0), (0.0, 0.0), 0.05),  # the paper's payload
    (10.0, 0.05, -0.05, 0.0, (0.5, 0.5), (0.6, 0.6), 0.05),  # + typical friction
    (25.0, 0.20, 0.10, 0.05, (0.3, 0.8), (0.2, 0.9), 0.10),  # off-axis, asymmetric
    (0.0, 0.05, -0.05, 0.0, (1.0, 0.2), (0.0, 1.2), 0.02),  # friction only
]


def _scenarios():
    out = []
    for amp, freq, px, py, vis, cou, wc in CASES:
        sc = S.paper()
        dt = sc.payload.sin_amp.dtype
        sc = sc._replace(
            payload=sc.payload._replace(
                sin_amp=jnp.asarray(amp, dt),
                sin_freq=jnp.asarray(freq, dt),
                sin_px=jnp.asarray(px, dt),
                sin_py=jnp.asarray(py, dt),
            ),
            friction=Friction(jnp.asarray(vis, dt), jnp.asarray(cou, dt), jnp.asarray(wc, dt)),
        )
        out.append(sc)
    return S.stack(out)


def test_numba_loop_agrees_with_jax_closed_loop(x64):
    nominal = wmr_jax.RobotParams.drishti()
    ref = wmr_jax.paths.get("circle").sample(nominal, T, TD)
    scb = _scenarios()
    assert scb.payload.sin_amp.dtype == jnp.float64
    # save=True: the trajectory's last sample is the final state the peer returns
    spec = wmr_jax.Spec.for_scenario(scb, controller="smctd", td=TD, substeps=SUB, save=True)
    g = wmr_jax.gains()

    def one(sc):
        return wmr_jax.closed_loop(nominal, nominal, g, sc, ref, spec)

    r = jax.jit(jax.vmap(one))(scb)
    assert np.all(np.asarray(r.status) == 0)
    final_jax = np.concatenate([np.asarray(r.q[:, -1]), np.asarray(r.qdot[:, -1, 3:5])], axis=1)
    err_jax = np.asarray(r.metrics["avg_path_err_mm"])

    pl, fr = scb.payload, scb.friction
    err, final, status = NL.closed_loop(
        NL.params_array(nominal),
        NL.gains_array(g),
        *(np.asarray(a, np.float64) for a in (ref.t, ref.q, ref.qd, ref.qdd)),
        TD,
        SUB,
        *(np.asarray(a, np.float64) for a in (pl.sin_amp, pl.sin_freq, pl.sin_px, pl.sin_py)),
        *(np.asarray(a, np.float64) for a in (fr.viscous, fr.coulomb, fr.omega_c)),
    )
    assert np.all(status == 0)
    # the cases differ from each other: the comparison below is not between constants
    assert np.min(np.abs(np.diff(err_jax))) > 1e-3 * np.max(err_jax)
    # measured: relative 6e-15 on the error, 4e-16 of the scale on the state (3 s)
    np.testing.assert_allclose(err, err_jax, rtol=1e-10, atol=0)
    # each state component to 1e-10 of its largest magnitude over the cases
    scale = np.max(np.abs(final_jax), axis=0)
    assert np.all(np.abs(final - final_jax) <= 1e-10 * scale), (final - final_jax) / scale
