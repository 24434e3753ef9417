"""The MuJoCo peer of the benchmark (benchmarks/mujoco_peer.py) is the robot of wmr_jax's
default parameters: total mass, centre of mass, yaw inertia about P, wheel spin inertia,
wheel radius and separation computed by MuJoCo from the compiled model match
RobotParams.drishti() (docs/model.md §1); under open-loop wheel torques its contact model
moves as the reduced constrained model does (wmr_jax.simulate_open_loop, float64): equal
torques drive it straight ahead, opposite torques turn it, to within the softness of
MuJoCo's contacts; and the benchmark's physics check rejects non-finite or lifted states.

Skipped without mujoco (an optional benchmark extra: pip install "wmr-jax[bench]").
MuJoCo runs in this process: its native library (libmujoco) brings no LLVM or OpenMP
runtime of its own, unlike numba (tests/test_numba_peer.py runs that in a subprocess)."""

import math
import os
import sys

import numpy as np
import pytest

import wmr_jax

mujoco = pytest.importorskip("mujoco")
sys.path.insert(
    0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks")
)
import mujoco_peer as MP  # noqa: E402

pytestmark = pytest.mark.slow  # spawns processes / runs the notebooks or a peer: the slow tier

P = wmr_jax.RobotParams.drishti()
T, TD = 1.0, 0.1


@pytest.fixture(scope="module")
def mj():
    return MP.model()


def test_the_model_is_the_default_robot(mj):
    """Mass properties from MuJoCo's own kinematics (xipos, ximat at qpos0), not from the
    MJCF's arithmetic; RobotParams' float32 fields enter the export as their decimals
    (``to_dict``)."""
    assert mj.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4 and mj.opt.timestep == 0.01
    d = mujoco.MjData(mj)
    mujoco.mj_forward(mj, d)
    v = P.to_dict()
    m_i, com = mj.body_mass, d.xipos  # per body (world body 0 has none)
    assert mujoco.mj_getTotalmass(mj) == pytest.approx(v["m"], rel=1e-12)
    q = d.xpos[mj.body("chassis").id]  # axle midpoint Q
    x_g = (m_i @ com)[0] / m_i.sum() - q[0]
    assert x_g == pytest.approx(v["d"] - v["K"] / v["m"], abs=1e-12)  # -0.05 m
    p_pt = q + np.array([v["d"], 0.0, 0.0])  # the tracked point P
    izz = sum(
        (d.ximat[i].reshape(3, 3) @ np.diag(mj.body_inertia[i]) @ d.ximat[i].reshape(3, 3).T)[2, 2]
        + m_i[i] * np.sum((com[i, :2] - p_pt[:2]) ** 2)
        for i in range(1, mj.nbody)
    )
    assert izz == pytest.approx(v["I"], rel=1e-12)
    wr, wl = d.xpos[mj.body("right_wheel").id], d.xpos[mj.body("left_wheel").id]
    assert wl[1] - wr[1] == pytest.approx(v["b"], rel=1e-12) and wl[0] == wr[0] == q[0]
    for side in ("right", "left"):
        assert mj.geom(f"{side}_tyre").size[0] == pytest.approx(v["r"], rel=1e-12)
        spin = (
            mj.body_inertia[mj.body(f"{side}_wheel").id][1]
            + mj.dof_armature[mj.joint(f"{side}_wheel").dofadr[0]]
        )
        assert spin == pytest.approx(v["Iw"], rel=1e-12)
    assert mj.geom("caster").condim == 1  # frictionless


def _mujoco_pose(mj, taus):
    """P = (x_c, y_c) and phi after T under constant torques, one scenario per row of
    ``taus``, from rest with P at the origin, heading 0 (Q at (-d, 0))."""
    s0 = MP.initial_state(mj, np.zeros(5), np.zeros(2), params=P)
    ctrl = np.asarray(taus, np.float64)[:, None, :]
    with MP.mj_rollout.Rollout(nthread=0) as pool:
        final = MP.run(
            mj, np.tile(s0, (len(taus), 1)), ctrl, round(T / 0.01), pool, [mujoco.MjData(mj)]
        )
    MP.check(mj, final, T, np.zeros(2))
    q = MP.qpos(mj, final)
    phi = 2 * np.arctan2(q[:, 6], q[:, 3])  # yaw of a level chassis (quaternion w, z)
    return np.stack([q[:, 0] + P.d * np.cos(phi), q[:, 1] + P.d * np.sin(phi), phi], axis=1)


def _reduced_pose(tau):
    r = wmr_jax.simulate_open_loop(P, np.tile(tau, (round(T / TD), 1)), TD, substeps=10)
    return np.asarray(r.q[-1, :3])


TAUS = [(0.5, 0.5), (0.5, -0.5), (1.0, 0.3)]


def test_torques_move_it_as_the_reduced_model(mj, x64):
    """Tolerances: MuJoCo's soft contacts let each tyre sink ~0.3 mm under its load (rolling
    radius 0.3 % under r) and creep under traction; over 1 s that moves P by well under
    2 mm and the heading by under 3 mrad (measured: 0.1-0.5 mm, 0.04-0.6 mrad)."""
    mjp = _mujoco_pose(mj, TAUS)
    straight, spin, _ = mjp
    assert straight[0] > 0.05 and abs(straight[1]) < 1e-9 and abs(straight[2]) < 1e-9
    assert spin[2] > 0.3  # right wheel forward, left back: counter-clockwise
    for tau, got in zip(TAUS, mjp, strict=True):
        want = _reduced_pose(np.asarray(tau))
        assert np.hypot(*(got[:2] - want[:2])) < 2e-3, (tau, got, want)
        assert abs(got[2] - want[2]) < 3e-3, (tau, got, want)
    # the closed form of the straight run: vd = tau / (r m / 2 + Iw / r) (docs/model.md §2)
    a = 0.5 / (float(P.r * P.m) / 2 + float(P.Iw / P.r))
    assert straight[0] == pytest.approx(a * T**2 / 2, rel=0.01)


def test_the_benchmark_rollout_and_its_physics_check(mj):
    rate, t_warm = MP.rollout_rate(8, 0.5, 2, repeat=1)
    assert math.isfinite(rate) and rate > 0 and t_warm > 0
    q0, eta0 = MP.circle_start(t_final=1.0)
    s = MP.initial_state(mj, q0, eta0)[None]
    ok = s.copy()
    ok[0, 8:10] = eta0 * 1.0  # wheels turned as the reference rates for 1 s
    MP.check(mj, ok, 1.0, eta0)
    with pytest.raises(RuntimeError, match="wheels turned"):
        MP.check(mj, s, 1.0, eta0)
    lifted = ok.copy()
    lifted[0, 3] += 0.05  # qpos z (state: time, qpos ...)
    with pytest.raises(RuntimeError, match="axle height"):
        MP.check(mj, lifted, 1.0, eta0)
    bad = ok.copy()
    bad[0, 12] = np.nan
    with pytest.raises(RuntimeError, match="non-finite"):
        MP.check(mj, bad, 1.0, eta0)
