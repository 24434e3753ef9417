"""The closed loop and the open-loop plant: pure functions over pytrees, in lax.scan.

``closed_loop`` is the pure closed loop (one scenario, one set of gains): jit, vmap and grad
it freely. ``simulate`` is the convenience entry point: it samples the path, validates
inputs eagerly, vmaps over batched scenarios and/or gains, and caches compiled functions.
"""
from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from . import controllers as _ctrl
from . import payload as _payload
from ._util import as_float, check_positive_int, check_time_step, float_dtype, is_concrete
from .controllers.base import Gains, Obs, RefSample
from .disturbances import contact_at, contact_coefficients, contact_from, friction_torque
from .dynamics import (Contact, constrained_accel, constraint_matrix, qdot, reduced,
                       reduced_qdot, reduced_wheel_accel, wheel_accel)
from .integrate import rk4_substeps, rk4_substeps_exo, rk4_substeps_tv
from .metrics import finalize, init_acc, update, with_percent
from .params import RobotParams
from .paths import Path, Reference
from .scenario import Scenario, nominal as _nominal_scenario, validate as _validate_scenario

# status codes (per scenario)
OK, NONFINITE, ERROR_BOUND = 0, 1, 2
STATUS_NAMES = {OK: "ok", NONFINITE: "non-finite state", ERROR_BOUND: "error above bound"}


class Spec(NamedTuple):
    """Static description of the closed loop (hashable: part of the compilation key)."""

    controller: str = "smctd"   # 'smc' | 'smctd' | 'tdc'
    sat: str = "smooth"         # 'smooth' | 'hard'
    alloc: str = "weighted"     # 'weighted' | 'literal'
    td: float = 0.1
    substeps: int = 10
    save: bool = True           # keep the trajectory (else metrics only)


class SimResult(NamedTuple):
    metrics: dict          # Tables I/II metrics (mm, N m, ...), each shape batch
    status: jax.Array      # int32 per scenario: 0 ok, 1 non-finite, 2 error above bound
    t_fail: jax.Array      # time of divergence (inf when none)
    t: jax.Array | None = None      # (N+1,)
    q: jax.Array | None = None      # (..., N+1, 5) at the controller instants
    qdot: jax.Array | None = None   # (..., N+1, 5)
    tau: jax.Array | None = None    # (..., N, 2) torque held over [t_k, t_k+1)
    ref: Reference | None = None

    @property
    def diverged(self):
        return self.status != OK


def plant_rhs(plant: RobotParams, scenario: Scenario, tau):
    """Right-hand side f(t, (q, eta)) of the true plant under a held torque."""
    g = plant_rhs_tv(scenario, tau)

    def f(t, y):
        return g(y, exogenous(plant, scenario, t))

    return f


def exogenous(plant: RobotParams, scenario: Scenario, t):
    """The time-varying plant at time t: (parameters with payload, wheel contact)."""
    return (_payload.apply(plant, scenario.payload, t),
            contact_at(plant.r, scenario.slip, scenario.skid, t))


def plant_rhs_tv(scenario: Scenario, tau):
    """f((q, eta), (params_t, contact_t)) of the true plant under a held torque."""

    def f(y, a):
        (q, eta), (p, c) = y, a
        tau_net = tau - friction_torque(scenario.friction, eta)
        return qdot(p, c, q, eta), wheel_accel(p, c, eta, tau_net)

    return f


_UNROLL = 1  # unroll factor of the RK4 substep loop


def _fast_plant(plant: RobotParams, scenario: Scenario):
    """The hot path's (exo(t), rhs(tau)(y, a)): the same plant as ``exogenous`` and
    ``plant_rhs_tv`` (equal to round-off), with the time-independent parts precomputed
    once per run and the state y = (x, y, phi, theta_r, theta_l, thd_r, thd_l) a tuple of
    scalars, so that a vmapped batch runs as contiguous elementwise vector code."""
    pco = _payload.coefficients(plant, scenario.payload)
    cco = contact_coefficients(plant.r, scenario.slip, scenario.skid)
    fr = scenario.friction
    vis, cou, inv_wc = (fr.viscous[0], fr.viscous[1]), (fr.coulomb[0], fr.coulomb[1]), 1.0 / fr.omega_c

    def exo(t):
        return reduced(_payload.apply_coeffs(plant, pco, t), contact_from(cco, t))

    def rhs(tau):
        tau_r, tau_l = tau[0], tau[1]

        def f(y, R):
            eta = y[5:]
            tau_net = (tau_r - (vis[0] * eta[0] + cou[0] * jnp.tanh(eta[0] * inv_wc)),
                       tau_l - (vis[1] * eta[1] + cou[1] * jnp.tanh(eta[1] * inv_wc)))
            return reduced_qdot(R, y[:5], eta) + reduced_wheel_accel(R, eta, tau_net)

        return f

    return exo, rhs


_NEST_MIN = 1024  # horizons (control steps) above which the scan is nested for memory


def _scan_remat(body, carry0, n: int):
    """lax.scan of ``body`` over k = 0 .. n-1 with rematerialisation for reverse mode.

    Up to _NEST_MIN steps: one checkpointed scan; reverse mode stores one carry per step
    (~100 B per scenario), not the substeps' intermediates, and recomputes each step once.
    Longer horizons: blocks of ~sqrt(n) steps, both levels checkpointed, so reverse mode
    stores ~2 sqrt(n) carries (one per block plus one block being recomputed) for one
    extra forward pass: memory grows like sqrt(n), not n. The last block is padded with
    masked steps that leave the carry unchanged."""
    if n <= _NEST_MIN:
        return lax.scan(jax.checkpoint(body), carry0, jnp.arange(n))
    blk = math.isqrt(n - 1) + 1
    nb = -(-n // blk)
    pad = nb * blk > n

    def step(carry, k):
        new, out = body(carry, jnp.minimum(k, n - 1) if pad else k)
        if pad:
            new = jax.tree_util.tree_map(lambda a, b: jnp.where(k < n, a, b), new, carry)
        return new, out

    def block(carry, ks):
        return lax.scan(jax.checkpoint(step), carry, ks)

    carry, outs = lax.scan(jax.checkpoint(block), carry0, jnp.arange(nb * blk).reshape(nb, blk))
    outs = jax.tree_util.tree_map(lambda a: a.reshape((nb * blk,) + a.shape[2:])[:n], outs)
    return carry, outs


def _measure(scenario: Scenario, q, qd, k):
    sn = scenario.sensing
    kq, kd = jax.random.split(jax.random.fold_in(scenario.key, k))
    qm = q + sn.noise_q * jax.random.normal(kq, (5,), jnp.float32).astype(q.dtype)
    qdm = qd + sn.noise_qd * jax.random.normal(kd, (5,), jnp.float32).astype(q.dtype)
    step = jnp.where(sn.quant_q > 0, sn.quant_q, 1.0)
    qm = jnp.where(sn.quant_q > 0, jnp.round(qm / step) * step, qm)
    return qm, qdm


def closed_loop(plant: RobotParams, nominal: RobotParams, gains: Gains, scenario: Scenario,
            ref: Reference, q0, eta0, spec: Spec, div_bound=1.0, metrics_from=0.0) -> SimResult:
    """The closed loop for one scenario: controller every td (ZOH), RK4 substeps between.

    Pure and traceable; ``spec`` must be static. Per-step work is elementwise, with no
    matrix factorisations, so vmapped batches vectorise well on CPU and GPU.
    """
    dt = q0.dtype
    td, ns = spec.td, spec.substeps
    h = td / ns
    n = ref.t.shape[0] - 1
    ctrl = _ctrl.make(spec.controller, nominal, td, sat=spec.sat, alloc=spec.alloc)
    c0 = contact_at(plant.r, scenario.slip, scenario.skid, jnp.zeros((), dt))
    p0 = _payload.apply(plant, scenario.payload, jnp.zeros((), dt))
    qd0 = qdot(p0, c0, q0, eta0)
    qm0, qdm0 = _measure(scenario, q0, qd0, 0)
    tau0 = jnp.zeros(2, dt)
    cstate0 = ctrl.init(Obs(qm0, qdm0, tau0))
    exo, rhs = _fast_plant(plant, scenario)

    def body(carry, k):
        q, eta, cstate, tau_prev, acc, status, t_fail = carry
        t = ref.t[k]
        a_t = exo(t)
        qd = jnp.stack(reduced_qdot(a_t, q, eta))
        qm, qdm = _measure(scenario, q, qd, k)
        rk = RefSample(ref.q[k], ref.qd[k], ref.qdd[k])
        tau_cmd, cstate_new = ctrl.step(cstate, Obs(qm, qdm, tau_prev), rk, gains)
        tau = jnp.clip(tau_cmd, -scenario.tau_max, scenario.tau_max)
        # the payload and contact depend on time only: evaluate them once at each of the
        # 2 ns + 1 RK4 stage times of this interval (the first is a_t above), from
        # coefficients precomputed once per run; the state is a tuple of scalars
        y = tuple(q[i] for i in range(5)) + (eta[0], eta[1])
        y = rk4_substeps_exo(rhs(tau), exo, y, t, h, ns, a0=a_t, unroll=_UNROLL)
        q1, eta1 = jnp.stack(y[:5]), jnp.stack(y[5:])
        # divergence check at t_{k+1}
        ex, ey = q1[0] - ref.q[k + 1, 0], q1[1] - ref.q[k + 1, 1]
        finite = jnp.all(jnp.isfinite(q1)) & jnp.all(jnp.isfinite(eta1)) & jnp.all(jnp.isfinite(tau))
        big = ~(ex * ex + ey * ey <= div_bound**2)
        alive = status == OK
        new_status = jnp.where(alive & ~finite, NONFINITE, jnp.where(alive & big, ERROR_BOUND, status))
        ok = new_status == OK
        t_fail = jnp.where(alive & ~ok, ref.t[k + 1], t_fail)
        # freeze a failed run on its last finite state so nothing downstream turns NaN
        q1 = jnp.where(ok, q1, q)
        eta1 = jnp.where(ok, eta1, eta)
        tau = jnp.where(ok, tau, tau_prev)
        cstate_new = jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), cstate_new, cstate)
        ex, ey = jnp.where(ok, ex, 0.0), jnp.where(ok, ey, 0.0)
        weight = jnp.where(ok & (ref.t[k + 1] >= metrics_from), 1.0, 0.0).astype(dt)
        acc = update(acc, ex, ey, tau, tau_prev, td, weight, k == 0)
        out = None
        if spec.save:
            p1 = _payload.apply(plant, scenario.payload, ref.t[k + 1])
            c1 = contact_at(plant.r, scenario.slip, scenario.skid, ref.t[k + 1])
            out = (q1, qdot(p1, c1, q1, eta1), tau)
        return (q1, eta1, cstate_new, tau, acc, new_status, t_fail), out

    carry0 = (q0, eta0, cstate0, tau0, init_acc(dt), jnp.asarray(OK, jnp.int32),
              jnp.asarray(jnp.inf, dt))
    carry, outs = _scan_remat(body, carry0, n)
    _, _, _, _, acc, status, t_fail = carry
    res = SimResult(finalize(acc), status, t_fail)
    if spec.save:
        qs, qds, taus = outs
        res = res._replace(t=ref.t, q=jnp.concatenate([q0[None], qs]),
                           qdot=jnp.concatenate([qd0[None], qds]), tau=taus, ref=ref)
    return res


# ------------------------------------------------------------------------------ simulate
def _batched(x, base_ndim):
    return x.ndim > base_ndim


@functools.lru_cache(maxsize=64)
def _compiled(spec: Spec, plant_b: bool, gains_b: bool, scen_b: bool):
    def one(plant, nominal, gains, scenario, ref, q0, eta0, div_bound, metrics_from):
        return closed_loop(plant, nominal, gains, scenario, ref, q0, eta0, spec, div_bound, metrics_from)

    f = one
    if scen_b or plant_b:
        f = jax.vmap(f, in_axes=(0 if plant_b else None, None, None, 0 if scen_b else None,
                                 None, None, None, None, None))
    if gains_b:
        f = jax.vmap(f, in_axes=(None, None, 0, None, None, None, None, None, None))
    return jax.jit(f)


def simulate(path: Path | str = "circle", controller: str = "smctd", gains: Gains | None = None,
             scenario: Scenario | None = None, *, params: RobotParams | None = None,
             nominal: RobotParams | None = None, td: float = 0.1, t_final: float | None = None,
             substeps: int = 10, sat: str = "smooth", alloc: str = "weighted",
             save: bool = True, q0=None, eta0=None, div_bound: float = 1.0,
             metrics_from: float = 0.0, literal: bool = False, ref: Reference | None = None):
    """Run the closed loop: the one entry point.

    path        a ``Path`` or 'circle' | 'lawnmower' | 'figure8' (``literal`` picks the
                paper-literal circle/lawn mower)
    controller  'smc' | 'smctd' | 'tdc';  gains: ``Gains`` (5,) or batched (G, 5)
    scenario    ``Scenario`` or a batch (leading axis S) of them; default: ideal plant
    params      true plant (default Drishti); may be batched along the scenario axis
    nominal     the controller's model (default Drishti, 35 kg)
    Returns a ``SimResult`` whose leaves have leading axes (G, S) as batched; metrics
    also carry the Table I/II percentages.
    """
    from .paths import get as _get_path

    if isinstance(path, str):
        path = _get_path(path, literal=literal)
    if not isinstance(path, Path):
        raise ValueError(f"path must be a wmr_jax.Path or a path name, got {type(path).__name__}")
    td = check_time_step("td", td)
    substeps = check_positive_int("substeps", substeps)
    t_final = path.t_final if t_final is None else check_time_step("t_final", t_final)
    if t_final < td:
        raise ValueError(f"t_final ({t_final}) must be at least td ({td})")
    div_bound = check_time_step("div_bound", div_bound)
    for name, p in (("params", params), ("nominal", nominal), ("gains", gains), ("scenario", scenario)):
        want = {"gains": Gains, "scenario": Scenario}.get(name, RobotParams)
        if p is not None and not isinstance(p, want):
            raise ValueError(f"{name} must be a wmr_jax.{want.__name__}, got {type(p).__name__}")
    params = RobotParams.drishti() if params is None else params.validate()
    nominal = RobotParams.drishti() if nominal is None else nominal.validate()
    gains = _ctrl.gains() if gains is None else _ctrl.validate_gains(gains)
    scenario = _nominal_scenario() if scenario is None else _validate_scenario(scenario)
    spec = Spec(controller, sat, alloc, td, substeps, save)
    _ctrl.make(controller, nominal, td, sat=sat, alloc=alloc)  # eager name checks
    if ref is None:
        ref = path.sample(nominal, t_final, td)
    q0 = ref.q[0] if q0 is None else as_float(q0, "q0")
    eta0 = ref.qd[0, 3:5] if eta0 is None else as_float(eta0, "eta0")
    if q0.shape != (5,) or eta0.shape != (2,):
        raise ValueError(f"q0 must have shape (5,) and eta0 shape (2,), got {q0.shape}, {eta0.shape}")
    for name, v in (("q0", q0), ("eta0", eta0)):
        if is_concrete(v) and not bool(jnp.all(jnp.isfinite(v))):
            raise ValueError(f"{name} must be finite, got {v}")
    plant_b = _batched(params.m, 0)
    gains_b = _batched(gains.lam, 1)
    scen_b = _batched(scenario.tau_max, 1)
    if plant_b and scen_b and params.m.shape[0] != scenario.tau_max.shape[0]:
        raise ValueError("batched params and scenarios must have the same batch size")
    f = _compiled(spec, plant_b, gains_b, scen_b)
    dt = float_dtype()
    res = f(params, nominal, gains, scenario, ref, q0, eta0, jnp.asarray(div_bound, dt),
            jnp.asarray(metrics_from, dt))
    return res._replace(metrics=with_percent(res.metrics, path.size_m))


# ----------------------------------------------------------------------------- open loop
class OpenLoopResult(NamedTuple):
    t: jax.Array     # (T+1,)
    q: jax.Array     # (T+1, 5)
    qdot: jax.Array  # (T+1, 5)
    lam: jax.Array   # (T+1, 3) multipliers of (9) at the sample instants (torque of the
                     # following interval; the last sample uses the last torque)
    tau: jax.Array   # (T, 2)


@functools.partial(jax.jit, static_argnames=("substeps",))
def _open_loop(params, scenario, torques, dt, q0, eta0, substeps):
    h = dt / substeps

    def body(y, k):
        tau = torques[k]
        y1 = rk4_substeps(plant_rhs(params, scenario, tau), k * dt, y, h, substeps)
        return y1, y1

    (qf, etaf), (qs, etas) = lax.scan(body, (q0, eta0), jnp.arange(torques.shape[0]))
    q = jnp.concatenate([q0[None], qs])
    eta = jnp.concatenate([eta0[None], etas])
    t = jnp.arange(torques.shape[0] + 1, dtype=q0.dtype) * dt

    def at(tk, qk, ek, tau):
        p = _payload.apply(params, scenario.payload, tk)
        c = contact_at(params.r, scenario.slip, scenario.skid, tk)
        qdk = qdot(p, c, qk, ek)
        tau_net = tau - friction_torque(scenario.friction, ek)
        _, lam = constrained_accel(p, qk, qdk, tau_net, c)
        return qdk, lam

    taus = jnp.concatenate([torques, torques[-1:]])
    qd, lam = jax.vmap(at)(t, q, eta, taus)
    return OpenLoopResult(t, q, qd, lam, torques)


def simulate_open_loop(params: RobotParams, torques, dt, *, q0=None, qdot0=None, substeps: int = 1,
                       scenario: Scenario | None = None) -> OpenLoopResult:
    """Integrate the plant under wheel torques ``torques`` (T, 2) = (tau_r, tau_l), each held
    over ``dt``. With no ``scenario`` the plant is the ideal rigid model of eq. (9).

    qdot0 must satisfy the constraints A(q0) qdot0 = 0 (only its wheel rates are used to
    build the state; the rest is checked)."""
    params = params.validate()
    dt = check_time_step("dt", dt)
    substeps = check_positive_int("substeps", substeps)
    torques = as_float(torques, "torques")
    if torques.ndim != 2 or torques.shape[1] != 2 or torques.shape[0] < 1:
        raise ValueError(f"torques must have shape (T, 2) with T >= 1, got {torques.shape}")
    if is_concrete(torques) and not bool(jnp.all(jnp.isfinite(torques))):
        raise ValueError("torques must be finite")
    fd = float_dtype()
    q0 = jnp.zeros(5, fd) if q0 is None else as_float(q0, "q0")
    qdot0 = jnp.zeros(5, fd) if qdot0 is None else as_float(qdot0, "qdot0")
    if q0.shape != (5,) or qdot0.shape != (5,):
        raise ValueError(f"q0 and qdot0 must have shape (5,), got {q0.shape} and {qdot0.shape}")
    res = constraint_matrix(params, q0) @ qdot0
    scale = 1.0 + float(jnp.max(jnp.abs(qdot0)))
    if is_concrete(res) and float(jnp.max(jnp.abs(res))) > 1e-6 * scale:
        raise ValueError(f"qdot0 violates the constraints (6)-(8): A(q0) qdot0 = {res}")
    scenario = _nominal_scenario() if scenario is None else scenario
    return _open_loop(params, scenario, torques, jnp.asarray(dt, fd), q0, qdot0[3:5], substeps)
