"""One scenario of wmr_jax's distributions as a MuJoCo plant (docs/mujoco.md).

``Plant(params, scenario, td, substeps)`` builds the model of ``wmr_jax.io.export_mjcf``
for the scenario's true robot (``params``: the drawn extra yaw inertia included) and maps
the scenario onto it:

- payload slots and the |sin| profile: welded bodies at (px, py) on the axle's height,
  their ``body_mass`` set before every physics step from the slot's [t_on, t_off) and the
  profile (quasi-static, as the reduced model: velocities are continuous across a mass
  change). ``body_subtreemass`` is updated with them (``mj_comPos`` divides by it); the
  constraint solver's ``invweight0`` (only a scaling of contact softness) stays the one
  of the empty robot: no ``mj_setConst``, which would re-run the model at qpos0;
- wheel friction: viscous as joint ``damping``, Coulomb as ``frictionloss`` (MuJoCo's dry
  friction constraint where the reduced model has coulomb tanh(thd / 0.05 rad/s));
- the wheel radius error as the tyre radii; the actuator's input delay as a shift of the
  zero-order hold (the previous command acts for ``delay`` s of each interval: the
  physics steps are split at that instant) and its lag filtered here, exactly: the
  applied torque a follows the held command u as u - (u - a) exp(-s / tau_lag), and each
  physics step gets that torque's mean over the step as its ``ctrl`` (MuJoCo's own
  ``dyntype="filter"`` integrates the lag with the integrator's step, unstable under RK4
  for tau_lag < h / 2.8, and ``filterexact`` is not exact under RK4: measured in MuJoCo
  4.2, 0.395 after one step of h = tau where 1 - 1/e = 0.632); the torque limit as
  ``ctrlrange``/``forcerange``;
- not mapped: slip and skid events (MuJoCo's own soft contacts slip instead), the
  actuator's rate limit (distributions draw none).

The physics step is h = td / substeps with RK4, the reduced model's RK4 substep.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from wmr_jax.io import export_mjcf
from wmr_jax.model.params import RobotParams
from wmr_jax.simulation.status import NONFINITE, TIPPED

FALL_ANGLE = 0.35  # rad (20 deg): a chassis rolled or pitched further has fallen (TIPPED)
WHEEL_OFF_S = 0.1  # s: a tyre out of contact with the floor this long has fallen (TIPPED)
_WARNINGS = [  # the warnings that mean the physics went wrong (a full contact buffer does not)
    (n, int(v))
    for n, v in mujoco.mjtWarning.__members__.items()
    if n not in ("mjWARN_CONTACTFULL", "mjNWARNING")
]


def _wrap(x: float) -> float:
    return x - 2.0 * math.pi * round(x / (2.0 * math.pi))


def place(data, params: RobotParams, q0, eta0) -> float:
    """Put the settled robot of ``data`` at planar pose and wheel rates (q0, eta0) =
    ((x_c, y_c, phi, theta_r, theta_l), (thd_r, thd_l)): Q = P - d (cos phi, sin phi),
    turned by phi on top of its settled attitude, with the rolling velocities
    v = r (thd_r + thd_l) / 2, w = r (thd_r - thd_l) / b (docs/model.md). Returns phi."""
    dd, b, r = (float(getattr(params, f)) for f in ("d", "b", "r"))
    x, y, phi, th_r, th_l = (float(v) for v in q0)
    v, w = r * (eta0[0] + eta0[1]) / 2, r * (eta0[0] - eta0[1]) / b
    yaw, quat = np.array([math.cos(phi / 2), 0, 0, math.sin(phi / 2)]), np.empty(4)
    mujoco.mju_mulQuat(quat, yaw, data.qpos[3:7].copy())
    c, s = math.cos(phi), math.sin(phi)
    data.qpos[:] = [x - dd * c, y - dd * s, data.qpos[2], *quat, th_r, th_l]
    data.qvel[:] = [v * c, v * s, 0.0, 0.0, 0.0, w, eta0[0], eta0[1]]
    return phi


class Plant:
    """The MuJoCo model and data of one scenario (module docstring); ``reset``, then
    ``observe`` and ``advance`` every control interval."""

    def __init__(self, params: RobotParams, sc, td: float, substeps: int, **mjcf):
        self.p, self.td, self.h = params, float(td), float(td) / int(substeps)
        r = float(params.r)
        pl = sc.payload
        self.pl = {k: np.asarray(getattr(pl, k), float) for k in pl._fields}
        used = np.flatnonzero(self.pl["mass"] != 0)
        self.slots = used
        self.sin = float(self.pl["sin_amp"]) != 0.0
        act = sc.actuator
        if np.isfinite(float(np.asarray(act.rate_max))):
            raise ValueError("the MuJoCo plant has no torque rate limit (scenario rate_max)")
        self.delay, self.lag = float(np.asarray(act.delay)), float(np.asarray(act.tau_lag))
        if not 0 <= self.delay <= self.td * (1 + 1e-12):
            raise ValueError(f"actuator delay {self.delay} s outside [0, td = {self.td}]")
        tmax = float(np.min(np.asarray(sc.tau_max)))
        fr = sc.friction
        self.m = export_mjcf.model(
            params,
            torque_max=None if math.isinf(tmax) else tmax,
            timestep=self.h,
            payload_slots=len(used) + int(self.sin),
            damping=tuple(np.asarray(fr.viscous, float)),
            frictionloss=tuple(np.asarray(fr.coulomb, float)),
            tyre_radius=tuple(r * (1.0 + np.asarray(sc.slip.r_err, float))),
            **mjcf,
        )
        self.d = mujoco.MjData(self.m)
        self.ids = [self.m.body(f"payload{k}").id for k in range(len(used) + int(self.sin))]
        pz = self.pl["pz"] if np.ndim(self.pl["pz"]) else np.full_like(self.pl["px"], r)
        pos = [(self.pl["px"][i], self.pl["py"][i], pz[i]) for i in used]
        if self.sin:
            sz = float(self.pl["sin_pz"]) if np.isfinite(self.pl["sin_pz"]) else r
            pos.append((float(self.pl["sin_px"]), float(self.pl["sin_py"]), sz))
        for bid, (x, y, z) in zip(self.ids, pos, strict=True):
            self.m.body_pos[bid] = (x, y, z - r)  # the chassis frame is at the axle's height
        self.chassis = self.m.body("chassis").id
        self.tyres = [self.m.geom(f"{side}_tyre").id for side in ("right", "left")]
        self.off_since = [None, None]  # when each tyre lost the floor (None: on it)
        self.base_mass = self.m.body_mass.copy()
        self.u_prev, self.applied = np.zeros(2), np.zeros(2)
        self.phi = 0.0

    def masses(self, t: float) -> np.ndarray:
        """The payload bodies' masses at time t."""
        pl = self.pl
        on = (pl["t_on"][self.slots] <= t) & (t < pl["t_off"][self.slots])
        m = np.where(on, pl["mass"][self.slots], 0.0)
        if self.sin:
            amp, f = float(pl["sin_amp"]), float(pl["sin_freq"])
            m = np.append(m, amp * abs(math.sin(2.0 * math.pi * f * t)))
        return m

    def set_masses(self, t: float) -> None:
        if not self.ids:
            return
        bm = self.base_mass.copy()
        bm[self.ids] = self.masses(t)
        self.m.body_mass[:] = bm
        sub = bm.copy()  # subtree masses: children after parents in MuJoCo's order
        for i in range(self.m.nbody - 1, 0, -1):
            sub[self.m.body_parentid[i]] += sub[i]
        self.m.body_subtreemass[:] = sub

    def reset(self, q0, eta0, settle_s: float = 1.0) -> None:
        """At rest on the contacts for ``settle_s`` (payload of t = 0 on), then placed at
        q0 = (x_c, y_c, phi, theta_r, theta_l) with wheel rates eta0 and the rolling
        velocities v = r (thd_r + thd_l) / 2, w = r (thd_r - thd_l) / b; time 0."""
        m, d = self.m, self.d
        mujoco.mj_resetData(m, d)
        self.set_masses(0.0)
        for _ in range(round(settle_s / m.opt.timestep)):
            mujoco.mj_step(m, d)
        phi = place(d, self.p, q0, eta0)
        d.act[:] = 0.0
        d.ctrl[:] = 0.0
        d.time = 0.0
        for wn in d.warning:
            wn.number = 0
        mujoco.mj_forward(m, d)
        self.phi, self.u_prev, self.applied = phi, np.zeros(2), np.zeros(2)
        self.off_since = [None, None]

    def observe(self):
        """(q, qd) of the reduced model's coordinates: the tracked point P, the heading
        (unwrapped continuously), the wheel angles, and their rates."""
        d, dd = self.d, float(self.p.d)
        w, qx, qy, qz = d.qpos[3:7]
        self.phi += _wrap(
            math.atan2(2 * (w * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz)) - self.phi
        )
        c, s = math.cos(self.phi), math.sin(self.phi)
        rot = d.xmat[self.chassis].reshape(3, 3)
        wz = float(rot[2] @ d.qvel[3:6])  # world yaw rate (qvel: body-frame angular velocity)
        q = np.array([d.qpos[0] + dd * c, d.qpos[1] + dd * s, self.phi, d.qpos[7], d.qpos[8]])
        qd = np.array([d.qvel[0] - wz * dd * s, d.qvel[1] + wz * dd * c, wz, d.qvel[6], d.qvel[7]])
        return q, qd

    def advance(self, u) -> tuple[int, str] | None:
        """One control interval under the command u (held; the previous one for the
        delay first). Returns None, or ``failure()``'s (status, why)."""
        m, d = self.m, self.d
        pieces = ((self.delay, self.u_prev), (self.td - self.delay, np.asarray(u, float)))
        for span, cmd in pieces:
            if span <= 1e-12:
                continue
            n = max(1, math.ceil(span / self.h - 1e-9))
            hs = m.opt.timestep = span / n
            decay = math.exp(-hs / self.lag) if self.lag > 0 else 0.0
            mean = self.lag / hs * (1.0 - decay) if self.lag > 0 else 0.0
            for _ in range(n):
                d.ctrl[:] = cmd - (cmd - self.applied) * mean  # the lagged torque's mean
                self.applied = cmd - (cmd - self.applied) * decay
                self.set_masses(d.time + 0.5 * hs)
                mujoco.mj_step(m, d)
                self._track_contacts()
        self.u_prev = np.asarray(u, float).copy()
        return self.failure()

    def _track_contacts(self) -> None:
        """Note when each tyre leaves the floor (its contacts after a physics step)."""
        d = self.d
        touching = set(d.contact.geom1.tolist()) | set(d.contact.geom2.tolist())
        for i, g in enumerate(self.tyres):
            if g in touching:
                self.off_since[i] = None
            elif self.off_since[i] is None:
                self.off_since[i] = d.time

    def attitude(self) -> tuple[float, float]:
        """(roll, pitch) [rad] of the chassis: the elevation of its y and x axes."""
        rot = self.d.xmat[self.chassis].reshape(3, 3)
        return math.asin(max(-1.0, min(1.0, rot[2, 1]))), -math.asin(max(-1.0, min(1.0, rot[2, 0])))

    def failure(self) -> tuple[int, str] | None:
        """None, or (status, why): NONFINITE for a non-finite state or MuJoCo's warnings,
        TIPPED when the chassis rolled or pitched beyond ``FALL_ANGLE`` or a tyre was off
        the floor for ``WHEEL_OFF_S``."""
        d = self.d
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            return NONFINITE, "non-finite state"
        warned = [n for n, i in _WARNINGS if d.warning[i].number > 0]
        if warned:
            return NONFINITE, "MuJoCo warning " + ", ".join(warned)
        roll, pitch = self.attitude()
        if max(abs(roll), abs(pitch)) > FALL_ANGLE:
            return TIPPED, f"fell: roll {roll:.2f} rad, pitch {pitch:.2f} rad"
        for side, t0 in zip(("right", "left"), self.off_since, strict=True):
            if t0 is not None and d.time - t0 >= WHEEL_OFF_S:
                return TIPPED, f"fell: the {side} wheel off the floor for {WHEEL_OFF_S:g} s"
        return None
