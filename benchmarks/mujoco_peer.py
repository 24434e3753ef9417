"""The MuJoCo peer of benchmarks/bench_closed_loop.py: the default robot (wmr_jax's Drishti,
``wmr_jax.RobotParams.drishti()``, the nominal of ``wmr_jax.Problem.build()``) as an MJCF
model, rolled out by ``mujoco.rollout`` over a batch of scenarios with MuJoCo's threads.

The model (``model()``: the MJCF of ``wmr_jax.io.export_mjcf.to_mjcf``): a chassis free body on a
ground plane, two hinge-jointed wheels (b apart on the axle) driven by torque motors
(``<motor>``: the torque acts between chassis and wheel, as tau in eq. (9) of
docs/model.md §2), and one frictionless caster sphere 0.374 m behind the axle (the paper's
caster position). The tyres collide as spheres of radius r: one contact point under the
axle, as in the rolling constraints (7)-(8); a cylinder's line contact across its width
adds a scrub torque against turning that the reduced model has not got (under the
circle's 0.04 N m torques it stopped the robot turning: heading unchanged after 5 s).
Masses and inertias reproduce RobotParams (docs/model.md §1): total mass m, centre of mass
x_G = d - K/m ahead of the axle, yaw inertia I about P (parallel axis), wheel spin inertia
Iw = solid 1.5 kg wheel + the gearbox-reflected rotor as the hinge's ``armature``.
Integrator RK4, timestep h = td / substeps = 0.01 s, the JAX loop's RK4 substep; everything
else (contact solver, soft contacts, friction 1) is MuJoCo's default, as a new user would leave it.

The open-loop controls are the steady-state torques of the benchmark's circle (R = 1.5 m,
omega = 0.25 rad/s, ``wmr_jax.paths.circle``): from docs/model.md §2 with vd = wd = 0,
    F_f = -m x_G w^2,  N_Q = m x_G w v,  tau_(r,l) = (r/2) F_f +- (r/b) N_Q,
which is what the JAX loop's SMC-TD commands on the ideal plant once it has converged
(about -0.033 and 0.043 N m), held constant; every scenario starts on the circle at the
reference speed (the JAX loop's q0, eta0), after the robot has settled on its contacts.

What is and is not comparable with the JAX closed loop and the Numba peer:
- the same robot (masses, inertias, geometry), float64, one physics step = one RK4 step of
  h = 0.01 s with four evaluations of the dynamics, the same batch of scenarios;
- but MuJoCo integrates a different model: generalised coordinates of a free body and two
  hinges (nq = 9, nv = 8) with soft wheel-ground and caster-ground contacts (collision
  detection and a constraint solve at every RK4 stage), where wmr_jax integrates the
  reduced constrained-Lagrangian model (7 states, rolling and no-skid are exact);
- no controller in the loop: ``mujoco.rollout`` takes a control sequence (open loop), so
  there is no SMC-TD, no reference, no path-error metric; no payload, no wheel friction
  (the benchmark's JAX and Numba runs have the |sin| payload and typical friction);
- ``rollout`` writes the full physics state of every step to an output array (the JAX
  loop with save=False keeps only metrics); the horizon is rolled out in segments of
  ``SEGMENT`` steps so that array stays small, each segment starting from the last state
  of the one before (the solver's warm start is not carried across segments).
So the MuJoCo rate is a plant-only rate of a general contact simulator on the same robot,
not the same computation: the ratio says what a user gets from the off-the-shelf tool.
"""

from __future__ import annotations

import math
import os
import time

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

import wmr_jax
from wmr_jax.io.export_mjcf import to_mjcf

H = 0.01  # timestep [s]: td / substeps of the benchmark (0.1 s / 10)
SEGMENT = 100  # physics steps per rollout call
WHEEL_MASS = 1.5  # each wheel [kg] (its inertia)
CHASSIS_BOX = (0.60, 0.50, 0.20)  # for the roll/pitch inertias only [m]


def model(params=None) -> mujoco.MjModel:
    """The MjModel of the robot ``params`` (default: wmr_jax's default, Drishti): the MJCF
    of ``wmr export --format mjcf`` (wmr_jax/io/export_mjcf.py), no torque limit."""
    p = wmr_jax.RobotParams.drishti() if params is None else params
    if float(p.K_y) != 0.0:
        raise ValueError(f"RobotParams.K_y must be 0 for the MuJoCo peer, got {float(p.K_y)}")
    xml = to_mjcf(p, wheel_mass=WHEEL_MASS, chassis_box=CHASSIS_BOX, timestep=H)
    return mujoco.MjModel.from_xml_string(xml)


def circle_start(params=None, t_final=25.0):
    """(q0, eta0) of the benchmark's circle, as the JAX loop starts: P = (x_c, y_c), phi,
    wheel angles, wheel rates (wmr_jax.paths.circle sampled at td = 0.1 s)."""
    p = wmr_jax.RobotParams.drishti() if params is None else params
    ref = wmr_jax.paths.get("circle").sample(p, t_final, 0.1)
    return np.asarray(ref.q[0], np.float64), np.asarray(ref.qd[0, 3:5], np.float64)


def circle_torques(params=None, R=1.5, omega=0.25):
    """Steady-state (tau_r, tau_l) on the circle of the tracked point (radius R, rate omega):
    docs/model.md §2 with vd = wd = 0 (module docstring)."""
    p = wmr_jax.RobotParams.drishti() if params is None else params
    m, K, d, b, r = (float(getattr(p, f)) for f in ("m", "K", "d", "b", "r"))
    mx = m * d - K  # m x_G
    v = omega * math.sqrt(R**2 - d**2)  # speed of the axle midpoint Q
    f, n = -mx * omega**2, mx * omega * v
    return np.array([r / 2 * f + r / b * n, r / 2 * f - r / b * n])


def initial_state(m: mujoco.MjModel, q0, eta0, params=None, settle_s=1.0) -> np.ndarray:
    """The full physics state (mjSTATE_FULLPHYSICS) of the robot ``params`` (model ``m``) at
    planar pose and wheel rates (q0, eta0) = ((x_c, y_c, phi, theta_r, theta_l),
    (thd_r, thd_l)): first settled on its contacts at rest for ``settle_s``, then placed
    with Q = P - d (cos phi, sin phi), turned by phi, and given the rolling velocities
    v = r (thd_r + thd_l) / 2, w = r (thd_r - thd_l) / b (docs/model.md §2)."""
    from tuning.studies.mujoco_plant import place

    p = wmr_jax.RobotParams.drishti() if params is None else params
    data = mujoco.MjData(m)
    for _ in range(round(settle_s / m.opt.timestep)):
        mujoco.mj_step(m, data)
    place(data, p, q0, eta0)
    data.time = 0.0
    return get_state(m, data)


FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS


def get_state(m, data) -> np.ndarray:
    state = np.empty(mujoco.mj_stateSize(m, FULL))
    mujoco.mj_getState(m, data, state, FULL)
    return state


def run(m, state0, ctrl, nstep, pool, datas) -> np.ndarray:
    """Roll out ``nstep`` steps from the states ``state0`` (batch, nstate) under the
    controls ``ctrl`` ((batch or 1), (nstep or 1), 2), in segments of SEGMENT steps with
    the thread pool ``pool`` (mujoco.rollout.Rollout) and one MjData per thread. Returns
    the final states (batch, nstate)."""
    state = np.ascontiguousarray(state0, np.float64)
    ctrl = np.asarray(ctrl, np.float64)
    done = 0
    while done < nstep:
        k = min(SEGMENT, nstep - done)
        c = ctrl if ctrl.shape[1] == 1 else ctrl[:, done : done + k]
        out, _ = pool.rollout(m, datas, state, c, nstep=k)
        state = np.ascontiguousarray(out[:, -1])
        done += k
    return state


def qpos(m, states) -> np.ndarray:
    """qpos (batch, nq) of full physics states: time comes first, then qpos."""
    return states[:, 1 : 1 + m.nq]


def check(m, states, t_final, eta0):
    """Raise RuntimeError unless every final state is finite, the chassis still stands on
    the plane (axle height r within 1 cm, roll and pitch under 0.1 rad) and the wheels have
    turned through at least half the angle of the reference rates."""
    if not np.all(np.isfinite(states)):
        raise RuntimeError(f"MuJoCo peer: {int(np.sum(~np.isfinite(states)))} non-finite values")
    q = qpos(m, states)
    r = float(m.geom("right_tyre").size[0])
    bad = []
    if np.any(np.abs(q[:, 2] - r) > 0.01):
        bad.append(f"axle height {q[:, 2].min():.4f}..{q[:, 2].max():.4f} m, r = {r} m")
    tilt = 2 * np.arcsin(np.clip(np.hypot(q[:, 4], q[:, 5]), 0, 1))  # quaternion x, y
    if np.any(tilt > 0.1):
        bad.append(f"chassis tilted by up to {tilt.max():.3f} rad")
    turned = np.abs(q[:, 7:9]).min(axis=1)
    need = 0.5 * np.abs(np.asarray(eta0)).min() * t_final
    if np.any(turned < need):
        bad.append(f"wheels turned {turned.min():.2f} rad, expected at least {need:.2f}")
    if bad:
        raise RuntimeError("MuJoCo peer: implausible physics: " + "; ".join(bad))


def rollout_rate(batch, t_final, nthread, repeat=3):
    """Physics steps per second of ``mujoco.rollout`` on ``batch`` copies of the circle
    start under the circle's steady-state torques (module docstring), ``nthread`` threads
    (a persistent ``rollout.Rollout`` pool; 1 runs on the calling thread), horizon
    ``t_final``: batch * steps / best wall time of ``repeat`` runs after one warm-up run.
    Returns (steps/s, warm-up seconds); checks the physics of the warm-up (``check``)."""
    m = model()
    q0, eta0 = circle_start(t_final=t_final)
    s0 = np.tile(initial_state(m, q0, eta0), (batch, 1))
    ctrl = circle_torques()[None, None, :]
    nstep = round(t_final / m.opt.timestep)
    datas = [mujoco.MjData(m) for _ in range(max(1, nthread))]
    with mj_rollout.Rollout(nthread=nthread if nthread > 1 else 0) as pool:
        t0 = time.perf_counter()
        final = run(m, s0, ctrl, nstep, pool, datas)
        t_warm = time.perf_counter() - t0
        check(m, final, t_final, eta0)
        best = float("inf")
        for _ in range(repeat):
            t0 = time.perf_counter()
            run(m, s0, ctrl, nstep, pool, datas)
            best = min(best, time.perf_counter() - t0)
    return batch * nstep / best, t_warm


MJ_T = 2.5  # horizon [s] of the main table's row at most: the per-step cost does not depend
# on the horizon (nothing compiles), and batch 4096 over 25 s (10 M steps) takes minutes


def table_rows(row, batch, t_final, repeat, fwd=None, best_dn=None, quick=False):
    """Rows of benchmarks/bench_closed_loop.py (``row(what, value, note)``). With ``fwd``
    (the main table's JAX forward rates by (dtype, devices)): the rate with all cores as
    threads over min(t_final, MJ_T) and the JAX / MuJoCo ratios against ``fwd[(dtype,
    best_dn)]``. Without (--mujoco): a header, then 1 thread and all cores over t_final
    (default MJ_T; quick: batch at most 256, 1 s)."""
    ncpu = os.cpu_count() or 1
    if fwd is None:
        batch = min(batch, 256) if quick else batch
        t_final = t_final or (1.0 if quick else MJ_T)
        print(f"mujoco {mujoco.__version__}, {ncpu} cores; load average {os.getloadavg()}")
        print(f"{'measurement':58s} {'value':>14s}  note")
    else:
        t_final = min(t_final, MJ_T)
    for th in sorted({1, ncpu}) if fwd is None else (ncpu,):
        rate, tw = rollout_rate(batch, t_final, th, repeat=repeat)
        row(
            f"MuJoCo rollout, float64, batch {batch}, {th} threads",
            f"{rate / 1e6:.3f} M/s",
            f"mujoco {mujoco.__version__}; horizon {t_final:g} s; warm-up {tw:.1f} s; "
            "plant only, open-loop controls",
        )
    for name in ("float64", "float32") if fwd is not None else ():
        row(
            f"JAX {name} ({best_dn}) / MuJoCo",
            f"{fwd[(name, best_dn)] / rate:.1f}x",
            "closed-loop RK4 substeps / MuJoCo RK4 steps (h = 0.01 s), same process",
        )
