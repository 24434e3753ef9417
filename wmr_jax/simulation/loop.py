"""The closed loop: controller every td (zero-order hold), RK4 substeps of the true plant
between, metrics and per-scenario status reduced inside one lax.scan.

``closed_loop(problem, plant, gains, scenario)`` is the only closed loop: pure (one
scenario, one set of gains), jit, vmap and grad it freely; ``wmr_jax.simulate_batch`` is
its vmap over a batch. docs/model.md: the loop, eqs. (24) and (37) for the controllers.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from wmr_jax._util import store_for
from wmr_jax.controllers.base import Controller, Obs, RefSample
from wmr_jax.model import support as _sup
from wmr_jax.model.disturbances import measure
from wmr_jax.model.dynamics import reduced_qdot
from wmr_jax.model.integrate import rk4_substeps_exo
from wmr_jax.model.params import RobotParams
from wmr_jax.model.plant import actuated_interval, make_plant, qdot_at
from wmr_jax.model.scenario import Scenario, slot_masks
from wmr_jax.paths import Reference
from wmr_jax.simulation.metrics import finalize, init_acc, update
from wmr_jax.simulation.problem import Problem
from wmr_jax.simulation.spec import resolve
from wmr_jax.simulation.status import ERROR_BOUND, NONFINITE, OK, TIPPED, TRACTION, UNSIMULATED
from wmr_jax.xla._trig import sincos


class SimResult(NamedTuple):
    """One closed-loop run, or a batch of them (leading batch axes on the leaves). The
    trajectories (``t`` .. ``ref``) are None unless ``Spec.save``.

    Attributes:
        metrics: the Tables I/II metrics (mm, N m, ...), each of the batch's shape.
        status: int32 per scenario, a ``wmr_jax.Status`` (0 ok, 1 non-finite, 2 beyond
            the divergence bound, 3 an effect beyond ``spec.slots``, not simulated).
        t_fail: the time of divergence [s] (inf when none).
        t: (N+1,) the controller instants [s].
        q: (..., N+1, 5) the configuration at the controller instants.
        qdot: (..., N+1, 5) its velocity.
        tau: (..., N, 2) the commanded torque [N m] held over [t_k, t_k+1).
        ref: the ``Reference`` the run tracked.
    """

    metrics: dict
    status: jax.Array
    t_fail: jax.Array
    t: jax.Array | None = None
    q: jax.Array | None = None
    qdot: jax.Array | None = None
    tau: jax.Array | None = None
    ref: Reference | None = None

    @property
    def diverged(self):
        """Per scenario: whether the run did not finish (``status != OK``)."""
        return self.status != OK


def scan_remat(body, carry0, n: int, remat: bool = True, nest_min: int = 1024):
    """lax.scan of ``body`` over k = 0 .. n-1 with rematerialisation for reverse mode
    (``remat=False``: a plain scan; reverse mode then stores every step's intermediates,
    ~0.7 KB per RK4 substep and scenario in float32, and skips the recomputation).

    Up to ``nest_min`` steps: one checkpointed scan; reverse mode stores one carry per step
    (~100 B per scenario), not the substeps' intermediates, and recomputes each step once.
    Longer horizons: blocks of ~sqrt(n) steps, both levels checkpointed, so reverse mode
    stores ~2 sqrt(n) carries (one per block plus one block being recomputed) for one
    extra forward pass: memory grows like sqrt(n), not n. The last block is padded with
    masked steps that leave the carry unchanged."""
    if not remat:
        return lax.scan(body, carry0, jnp.arange(n))
    if n <= nest_min:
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


def _carry_start(carry0, gains, b):
    """``carry0`` unchanged in value, each leaf made to depend on the gains and on ``b`` (a
    scenario leaf). The scan rules of vmap and of differentiation find which carries are
    batched / have a tangent by a fixed point: a carry that starts unbatched or
    tangent-free but leaves the body batched or with a tangent makes them trace the body
    again, and each nested scan (substeps, the sqrt-nested checkpoint) once more per trace
    of its parent. Starting every carry batched and tangent-carrying when the scenario or
    the gains are, the body is traced once (half the tracing time of vmap(value_and_grad)).
    Costs one select and one add per leaf per run."""
    floats = [x for x in jax.tree_util.tree_leaves(gains) if jnp.issubdtype(x.dtype, jnp.floating)]
    g = sum(jnp.ravel(x)[0] for x in floats) if floats else jnp.zeros(())
    zero = jnp.where(b == b, g, g) * 0  # 0 for finite gains; batched if b or the gains are

    def start(x):
        return x + zero.astype(x.dtype) if x.dtype != jnp.bool_ else x

    return jax.tree_util.tree_map(start, carry0)


def _beyond_slots(scenario: Scenario, slots):
    """Whether the scenario has an effect in a slot that ``slots`` leaves out (False when
    all are kept). Concrete scenarios were refused by ``resolve``; a traced one is marked
    ``UNSIMULATED`` (never simulated without it, never silently)."""
    out = jnp.zeros((), bool)
    for mask, n in zip(slot_masks(scenario, jnp), slots, strict=True):
        out = out | jnp.any(mask[..., n:])
    return out


def _check_status(status, t_fail, tau, y1, ref_q1, t1, div_bound):
    """Per-scenario divergence check at t_{k+1} on the new state y1 (a tuple of scalars):
    (new status, t_fail, ok, ex, ey)."""
    ex, ey = y1[0] - ref_q1[0], y1[1] - ref_q1[1]
    finite = jnp.all(jnp.isfinite(tau))
    for v in y1:
        finite = finite & jnp.isfinite(v)
    big = ~(ex * ex + ey * ey <= div_bound**2)
    alive = status == OK
    new = jnp.where(alive & ~finite, NONFINITE, jnp.where(alive & big, ERROR_BOUND, status))
    ok = new == OK
    t_fail = jnp.where(alive & ~ok, t1, t_fail)
    return new, t_fail, ok, jnp.where(ok, ex, 0.0), jnp.where(ok, ey, 0.0)


class SupportAcc(NamedTuple):
    """The support check's carry (``Problem.support``): consecutive control intervals with
    the zero-moment point outside the polygon, intervals over the friction cone, the least
    margin [m] and the largest traction ratio so far, the tuning penalty's sum."""

    run: jax.Array
    slip: jax.Array
    min_margin: jax.Array
    max_ratio: jax.Array
    pen: jax.Array


def _support_acc0(dt) -> SupportAcc:
    z = jnp.zeros((), dt)
    return SupportAcc(jnp.zeros((), jnp.int32), z, jnp.full((), jnp.inf, dt), z, z)


def _support_step(sup, plant, scenario, sacc, status, t_fail, ok, y, y1, tau, t, td, n_items):
    """The support check of the interval [t, t + td) (docs/model.md §8): its motion at the
    midpoint (wheel rates the mean of the two instants', accelerations their difference
    over td, the held torque), the payload present then. A run whose zero-moment point
    stays outside the polygon (beyond ``support.TIP_TOLERANCE``) for ``support.TIP_S``
    in a row is TIPPED at the interval's end: it ends like a divergence. ``n_items``: the
    payload slots the plant evaluates (``Spec.slots``). Returns the carry (its penalty sum
    untouched), status, t_fail, ok and this interval's penalty."""
    thd = 0.5 * jnp.stack([y[5] + y1[5], y[6] + y1[6]])
    thdd = jnp.stack([y1[5] - y[5], y1[6] - y[6]]) / td
    margin, ratio = _sup.interval(
        sup, plant, scenario.payload, t + 0.5 * td, thd, thdd, tau, n_items
    )
    k_tip = max(1, round(_sup.TIP_S / td))
    outside = ok & (margin < -_sup.TIP_TOLERANCE)
    run = jnp.where(outside, sacc.run + 1, 0)
    tip = ok & (run >= k_tip)
    status = jnp.where(tip, TIPPED, status)
    t_fail = jnp.where(tip, t + td, t_fail)
    pen = jnp.where(ok, _sup.penalty(sup, margin, ratio), 0.0)
    ok = ok & ~tip
    return (
        SupportAcc(
            run=run,
            slip=sacc.slip + jnp.where(ok & (ratio > 1.0), 1.0, 0.0),
            min_margin=jnp.minimum(sacc.min_margin, jnp.where(ok, margin, jnp.inf)),
            max_ratio=jnp.maximum(sacc.max_ratio, jnp.where(ok, ratio, 0.0)),
            pen=sacc.pen,
        ),
        status,
        t_fail,
        ok,
        pen,
    )


def _support_final(sacc: SupportAcc, status, td, n):
    """(status with TRACTION for a finished run over the cone for ``support.TRACTION_S``
    in all, the support metrics)."""
    slip_s = sacc.slip * td
    status = jnp.where((status == OK) & (slip_s >= _sup.TRACTION_S), TRACTION, status)
    return status, {
        "tip_margin_min_m": sacc.min_margin,
        "traction_max": sacc.max_ratio,
        "traction_s": slip_s,
        "support_penalty": sacc.pen / jnp.maximum(n, 1.0),
    }


def closed_loop(problem: Problem, plant: RobotParams, gains, scenario: Scenario) -> SimResult:
    """The closed loop of one scenario: controller every td (ZOH), RK4 substeps between.

    Args:
      problem: the reference, nominal model, initial state, bounds and static ``Spec``.
      plant: the true robot (its parameters before the scenario's payload).
      gains (NamedTuple): the controller's gains (its ``Gains`` type, e.g.
        ``wmr_jax.Gains``).
      scenario: what the controller does not know (payload, friction, slip, sensing, ...).

    Pure and traceable. Per-step work is elementwise, with no matrix factorisations, so
    vmapped batches vectorise well on CPU and GPU. (Over 60 lines: the scan body and the
    interval helper are closures over the run's precomputed plant, controller and flags,
    and read best in one place.)
    """
    spec = resolve(problem.spec, scenario)
    ref, nominal, q0, eta0 = problem.ref, problem.nominal, problem.q0, problem.eta0
    div_bound, metrics_from = problem.div_bound, problem.metrics_from
    dt = q0.dtype
    td, ns = spec.td, spec.substeps
    h = td / ns
    n = ref.t.shape[0] - 1
    ctrl: Controller = spec.controller  # type: ignore[assignment]  # resolve made it one
    sup = problem.support
    fast = make_plant(plant, scenario, spec.slots)
    qd0 = qdot_at(fast, jnp.zeros((), dt), q0, eta0)

    def sense(q, qd, k):
        return measure(scenario.sensing, scenario.key, q, qd, k, spec.noise)

    qm0, qdm0 = sense(q0, qd0, 0)
    tau0 = jnp.zeros(2, dt)
    cstate0 = ctrl.init(nominal, td, Obs(qm0, qdm0, tau0))
    act = scenario.actuator

    def advance(y, t, tau_prev, tau, applied, a_t, store):
        # the payload and contact depend on time only: evaluate them once at each of the
        # 2 ns + 1 RK4 stage times of this interval (the first is a_t), from coefficients
        # precomputed once per run; the state is a tuple of scalars
        if spec.actuator:
            return actuated_interval(
                fast, act, y, t, h, ns, tau_prev, tau, applied, a_t, store=store
            )
        # the torque enters the stages as two scalars materialised by a barrier, not as
        # slices of the controller's output (docs/performance_log.md#the-one-substep-cliff)
        tau = lax.optimization_barrier((tau[0], tau[1]))
        y1 = rk4_substeps_exo(
            fast.rhs(tau, store), fast.exo, y, t, h, ns, a0=a_t, unroll=spec.unroll, store=store
        )
        return y1, None

    def body(carry, k):
        # the plant state is carried as a tuple of scalars (x, y, phi, th_r, th_l, thd_r,
        # thd_l): under vmap each is a contiguous batch vector, and the RK4 stages never
        # read from or write into a stacked (batch, 7) array
        y, cstate, tau_prev, applied, acc, status, t_fail, sacc = carry
        q, _eta = jnp.stack(y[:5]), jnp.stack(y[5:])
        t = ref.t[k]
        store = store_for(k)  # compute once what XLA's CPU fusion would repeat
        a_t = fast.exo(t, store)
        qd = jnp.stack(reduced_qdot(a_t, y[:5], y[5:], store(sincos(y[2]))))
        qm, qdm = sense(q, qd, k)
        rk = RefSample(ref.q[k], ref.qd[k], ref.qdd[k])
        tau_cmd, cstate_new = ctrl.step(nominal, td, cstate, Obs(qm, qdm, tau_prev), rk, gains)
        tau = jnp.clip(tau_cmd, -scenario.tau_max, scenario.tau_max)
        if problem.motor is not None:  # what the motor gives at this wheel speed
            lo, hi = _sup.torque_band(jnp.stack(y[5:7]), problem.motor[0], problem.motor[1])
            tau = jnp.clip(tau, lo, hi)
        y1, applied1 = advance(y, t, tau_prev, tau, applied, a_t, store)
        status, t_fail, ok, ex, ey = _check_status(
            status, t_fail, tau, y1, ref.q[k + 1], ref.t[k + 1], div_bound
        )
        if sup is not None:
            sacc, status, t_fail, ok, pen = _support_step(
                sup, plant, scenario, sacc, status, t_fail, ok, y, y1, tau, t, td, spec.slots[0]
            )
            ex, ey = jnp.where(ok, ex, 0.0), jnp.where(ok, ey, 0.0)
        # freeze a failed run on its last finite state so nothing downstream turns NaN
        y1 = tuple(jnp.where(ok, a, b) for a, b in zip(y1, y, strict=False))
        tau = jnp.where(ok, tau, tau_prev)
        applied1 = jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), applied1, applied)
        cstate_new = jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), cstate_new, cstate)
        weight = jnp.where(ok & (ref.t[k + 1] >= metrics_from), 1.0, 0.0).astype(dt)
        acc = update(acc, ex, ey, tau, tau_prev, td, weight, k == 0)
        if sup is not None:
            sacc = sacc._replace(pen=sacc.pen + weight * pen)
        out = None
        if spec.save:
            q1, eta1 = jnp.stack(y1[:5]), jnp.stack(y1[5:])
            out = (q1, qdot_at(fast, ref.t[k + 1], q1, eta1), tau)
        return (y1, cstate_new, tau, applied1, acc, status, t_fail, sacc), out

    # the applied torque at t_0 is zero, like the command before t_0
    y0 = tuple(q0[i] for i in range(5)) + (eta0[0], eta0[1])
    beyond = _beyond_slots(scenario, spec.slots)
    carry0 = (
        y0,
        cstate0,
        tau0,
        tau0 if spec.actuator else None,
        init_acc(dt),
        jnp.where(beyond, UNSIMULATED, OK).astype(jnp.int32),
        jnp.where(beyond, 0.0, jnp.inf).astype(dt),
        None if sup is None else _support_acc0(dt),
    )
    carry0 = _carry_start(carry0, gains, scenario.tau_max[0])
    carry, outs = scan_remat(body, carry0, n, spec.remat, spec.nest_min)
    acc, status, t_fail, sacc = carry[-4:]
    metrics = finalize(acc)
    if sup is not None:
        status, more = _support_final(sacc, status, td, acc.n)
        metrics.update(more)
    res = SimResult(metrics, status, t_fail)
    if spec.save:
        qs, qds, taus = outs
        res = res._replace(
            t=ref.t,
            q=jnp.concatenate([q0[None], qs]),
            qdot=jnp.concatenate([qd0[None], qds]),
            tau=taus,
            ref=ref,
        )
    return res
