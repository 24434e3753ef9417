"""The hand-written Numba closed loop of the benchmark (benchmarks/numba_loop.py) is the
same closed loop as wmr_jax.closed_loop: final state and mean path error agree to
round-off in float64 on the circle, SMC-TD, |sin| payload and wheel friction varied.

Skipped without numba (an optional benchmark extra: pip install "wmr-jax[bench]"). The
Numba loop runs in a subprocess: numba's LLVM (llvmlite) is never loaded into the test
process, where XLA compiles with its own LLVM (the suite's process aborted inside an XLA
compilation after this test had imported numba in it)."""

import importlib.util
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wmr_jax
from wmr_jax.model import scenario as S
from wmr_jax.model.disturbances import Friction

pytestmark = pytest.mark.slow  # spawns processes / runs the notebooks or a peer: the slow tier

if importlib.util.find_spec("numba") is None:
    pytest.skip("numba is not installed", allow_module_level=True)
BENCH = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks")
PEER = """
import sys
from types import SimpleNamespace as NS
import numpy as np
sys.path.insert(0, sys.argv[1])
import numba_loop as NL
a = dict(np.load(sys.argv[2]))
p = NS(**{k[2:]: a[k] for k in a if k.startswith("p_")})
g = NS(**{k[2:]: a[k] for k in a if k.startswith("g_")})
err, final, status = NL.closed_loop(
    NL.params_array(p), NL.gains_array(g), a["t"], a["q"], a["qd"], a["qdd"],
    float(a["td"]), int(a["sub"]),
    a["sin_amp"], a["sin_freq"], a["sin_px"], a["sin_py"], a["viscous"], a["coulomb"],
    a["omega_c"],
)
np.savez(sys.argv[3], err=err, final=final, status=status)
"""


def _numba_closed_loop(tmp_path, **arrays):
    """benchmarks/numba_loop.closed_loop on ``arrays``, in a fresh Python process."""
    src, dst = tmp_path / "in.npz", tmp_path / "out.npz"
    np.savez(src, **arrays)
    r = subprocess.run(
        [sys.executable, "-c", PEER, BENCH, str(src), str(dst)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    out = np.load(dst)
    return out["err"], out["final"], out["status"]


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


def test_numba_loop_agrees_with_jax_closed_loop(x64, tmp_path):
    nominal = wmr_jax.RobotParams.drishti()
    ref = wmr_jax.paths.get("circle").sample(nominal, T, TD)
    scb = _scenarios()
    assert scb.payload.sin_amp.dtype == jnp.float64
    # save=True: the trajectory's last sample is the final state the peer returns
    spec = wmr_jax.Spec.for_scenario(scb, controller="smctd", td=TD, substeps=SUB, save=True)
    g = wmr_jax.gains()

    def one(sc):
        return wmr_jax.closed_loop(
            wmr_jax.Problem.from_reference(ref, nominal, spec), nominal, g, sc
        )

    r = jax.jit(jax.vmap(one))(scb)
    assert np.all(np.asarray(r.status) == 0)
    final_jax = np.concatenate([np.asarray(r.q[:, -1]), np.asarray(r.qdot[:, -1, 3:5])], axis=1)
    err_jax = np.asarray(r.metrics["avg_path_err_mm"])

    pl, fr = scb.payload, scb.friction
    f64 = {
        "t": ref.t,
        "q": ref.q,
        "qd": ref.qd,
        "qdd": ref.qdd,
        "sin_amp": pl.sin_amp,
        "sin_freq": pl.sin_freq,
        "sin_px": pl.sin_px,
        "sin_py": pl.sin_py,
        "viscous": fr.viscous,
        "coulomb": fr.coulomb,
        "omega_c": fr.omega_c,
    }
    err, final, status = _numba_closed_loop(
        tmp_path,
        **{"p_" + k: np.asarray(v, np.float64) for k, v in nominal.to_dict().items()},
        **{"g_" + k: np.asarray(getattr(g, k), np.float64) for k in ("lam", "psi", "eps", "w")},
        td=np.float64(TD),
        sub=np.int64(SUB),
        **{k: np.asarray(v, np.float64) for k, v in f64.items()},
    )
    assert np.all(status == 0)
    # the cases differ from each other: the comparison below is not between constants
    assert np.min(np.abs(np.diff(err_jax))) > 1e-3 * np.max(err_jax)
    # measured: relative 6e-15 on the error, 4e-16 of the scale on the state (3 s)
    np.testing.assert_allclose(err, err_jax, rtol=1e-10, atol=0)
    # each state component to 1e-10 of its largest magnitude over the cases
    scale = np.max(np.abs(final_jax), axis=0)
    assert np.all(np.abs(final - final_jax) <= 1e-10 * scale), (final - final_jax) / scale
