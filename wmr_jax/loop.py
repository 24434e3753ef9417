"""The closed loop: controller every td (zero-order hold), RK4 substeps of the true plant
between, metrics and per-scenario status reduced inside one lax.scan.

``closed_loop`` is pure (one scenario, one set of gains): jit, vmap and grad it freely.
docs/model.md: the loop, eqs. (24) and (37) for the controllers.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from . import controllers as _ctrl
from ._util import is_concrete
from .actuator import check_delay, is_active
from .controllers.base import Gains, Obs, RefSample
from .disturbances import has_noise, measure
from .dynamics import reduced_qdot
from .integrate import rk4_substeps_exo, store_token
from .metrics import finalize, init_acc, update
from .params import RobotParams
from .paths import Reference
from .plant import actuated_interval, fast_plant, qdot_at
from .scenario import ALL_SLOTS, Scenario, active_slots, slot_masks
from .status import ERROR_BOUND, NONFINITE, OK, UNSIMULATED


class Spec(NamedTuple):
    """Static description of the closed loop (hashable: part of the compilation key).

    Model flags (static): ``noise`` (the sensing path: noise draws and quantisation of
    ``scenario.sensing``) and ``actuator`` (input delay, torque lag, rate limit of
    ``scenario.actuator``). None (default) decides from concrete scenario values and takes
    the general path for traced ones; False drops the effect from the compiled code (no
    PRNG work or quantisation; today's loop without the actuator), and a
    scenario that has the effect then raises where its values are concrete.
    ``Spec.for_scenario`` sets the flags from a concrete (batch of) scenario(s).

    ``slots`` (static): (payload items, slip events, skid events), how many leading slots
    of each the plant evaluates at its 2 substeps + 1 stage times per control step. None
    decides from concrete values (``scenario.active_slots``) and evaluates all slots for
    traced ones. The slots left out must be empty (zero mass, slip ratio, skid velocity):
    their terms are exact zeros, so the results are those of all slots to round-off
    (tests/test_slots.py); a concrete scenario with an effect in a left-out slot raises.
    A traced scenario cannot be checked when the program is built: one with an effect in a
    left-out slot (e.g. a payload mass made a traced argument, on a problem whose slots
    came from a scenario without items) is not simulated and gets the status
    ``Status.UNSIMULATED``. To vary or differentiate such values, leave ``slots`` None (all
    slots for traced scenarios) or set enough of them."""

    controller: str = "smctd"  # 'smc' | 'smctd' | 'tdc'
    sat: str = "smooth"  # 'smooth' | 'hard'
    alloc: str = "weighted"  # 'weighted' | 'literal'
    td: float = 0.1
    substeps: int = 10
    save: bool = True  # keep the trajectory (else metrics only)
    noise: bool | None = None  # sensing path: noise, quantisation (None: from the scenario)
    actuator: bool | None = None  # actuator path (None: decide from the scenario)
    remat: bool = True  # reverse mode recomputes each control step (False: stores them)
    slots: tuple | None = None  # (payload items, slip events, skid events) evaluated

    @classmethod
    def for_scenario(cls, scenario: Scenario, **fields) -> "Spec":
        """A Spec with ``fields`` and the model flags set from the concrete values of
        ``scenario`` (batched or not): the fastest code path that still simulates every
        effect the scenario holds. Traced scenarios leave the flags at None."""
        spec = cls(**fields)
        if not all(is_concrete(x) for x in jax.tree_util.tree_leaves(scenario)):
            return spec
        return spec._replace(
            noise=has_noise(scenario.sensing),
            actuator=is_active(scenario.actuator),
            slots=active_slots(scenario),
        )


def _flag(value, part, present, field, flag):
    concrete = all(is_concrete(x) for x in jax.tree_util.tree_leaves(part))
    if value is None:
        return present(part) if concrete else True
    if not value and concrete and present(part):
        raise ValueError(
            f"scenario.{field} is active (non-zero) but spec.{flag} is False; "
            "use Spec.for_scenario(scenario, ...)"
        )
    return bool(value)


def resolve(spec: Spec, scenario: Scenario) -> Spec:
    """Spec with its None flags decided (concrete scenario: from its values; traced: the
    general path), checking that a False flag does not drop an effect the scenario has
    and that a concrete delay is at most td."""
    act = scenario.actuator
    if all(is_concrete(x) for x in jax.tree_util.tree_leaves(act)):
        check_delay(act, spec.td)
    return spec._replace(
        noise=_flag(spec.noise, scenario.sensing, has_noise, "sensing", "noise"),
        actuator=_flag(spec.actuator, act, is_active, "actuator", "actuator"),
        slots=_slots(spec.slots, scenario),
    )


_SLOT_NAMES = ("payload items", "slip events", "skid events")


def check_slots(slots) -> tuple:
    """``slots`` as a tuple of 3 ints in [0, ALL_SLOTS]; ValueError naming it otherwise."""
    try:
        ok = len(slots) == 3 and all(
            isinstance(n, int | np.integer) and not isinstance(n, bool) and 0 <= n <= m
            for n, m in zip(slots, ALL_SLOTS, strict=True)
        )
    except TypeError:
        ok = False
    if not ok:
        raise ValueError(
            "spec.slots must be (payload items, slip events, skid events), integers from "
            f"0 to {ALL_SLOTS}, got {slots!r}"
        )
    return tuple(int(n) for n in slots)


def _slots(value, scenario):
    concrete = all(is_concrete(x) for x in jax.tree_util.tree_leaves(scenario))
    if value is None:
        return active_slots(scenario) if concrete else ALL_SLOTS
    value = check_slots(value)
    if concrete:
        need = active_slots(scenario)
        for name, n, m in zip(_SLOT_NAMES, value, need, strict=True):
            if m > n:
                raise ValueError(
                    f"the scenario uses {m} {name} but spec.slots evaluates {n}; "
                    "use Spec.for_scenario(scenario, ...) or slots=None"
                )
    return value


class SimResult(NamedTuple):
    metrics: dict  # Tables I/II metrics (mm, N m, ...), each shape batch
    status: jax.Array  # int32 per scenario: wmr_jax.Status (0 ok, 1 non-finite, 2 bound,
    # 3 an effect beyond spec.slots, not simulated)
    t_fail: jax.Array  # time of divergence (inf when none)
    t: jax.Array | None = None  # (N+1,)
    q: jax.Array | None = None  # (..., N+1, 5) at the controller instants
    qdot: jax.Array | None = None  # (..., N+1, 5)
    tau: jax.Array | None = None  # (..., N, 2) commanded torque held over [t_k, t_k+1)
    ref: Reference | None = None

    @property
    def diverged(self):
        return self.status != OK


_UNROLL = 1  # unroll factor of the RK4 substep loop
_NEST_MIN = 1024  # horizons (control steps) above which the scan is nested for memory


def scan_remat(body, carry0, n: int, remat: bool = True):
    """lax.scan of ``body`` over k = 0 .. n-1 with rematerialisation for reverse mode
    (``remat=False``: a plain scan; reverse mode then stores every step's intermediates,
    ~0.7 KB per RK4 substep and scenario in float32, and skips the recomputation).

    Up to _NEST_MIN steps: one checkpointed scan; reverse mode stores one carry per step
    (~100 B per scenario), not the substeps' intermediates, and recomputes each step once.
    Longer horizons: blocks of ~sqrt(n) steps, both levels checkpointed, so reverse mode
    stores ~2 sqrt(n) carries (one per block plus one block being recomputed) for one
    extra forward pass: memory grows like sqrt(n), not n. The last block is padded with
    masked steps that leave the carry unchanged."""
    if not remat:
        return lax.scan(body, carry0, jnp.arange(n))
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


_scan_remat = scan_remat  # the name used before the split of rollout.py


def _carry_start(carry0, gains, b):
    """``carry0`` unchanged in value, each leaf made to depend on the gains and on ``b`` (a
    scenario leaf). The scan rules of vmap and of differentiation find which carries are
    batched / have a tangent by a fixed point: a carry that starts unbatched or
    tangent-free but leaves the body batched or with a tangent makes them trace the body
    again, and each nested scan (substeps, the sqrt-nested checkpoint) once more per trace
    of its parent. Starting every carry batched and tangent-carrying when the scenario or
    the gains are, the body is traced once: vmap(value_and_grad) traces in 2.3 s instead of
    5.3 s (docs/performance.md, 5.). Costs one select and one add per leaf per run."""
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


def _accept_legacy(fn):
    """Accept the pre-split positional form closed_loop(plant, nominal, gains, scenario,
    ref, q0, eta0, spec, div_bound=1.0, metrics_from=0.0) for today's callers."""

    @functools.wraps(fn)
    def wrapper(plant, nominal, gains, scenario, ref, spec=Spec(), *legacy, **kw):
        if legacy or not isinstance(spec, Spec):
            names = ("eta0", "spec", "div_bound", "metrics_from")
            kw = dict(kw, q0=spec, **dict(zip(names, legacy, strict=False)))
            spec = kw.pop("spec", Spec())
        return fn(plant, nominal, gains, scenario, ref, spec, **kw)

    return wrapper


@_accept_legacy
def closed_loop(
    plant: RobotParams,
    nominal: RobotParams,
    gains: Gains,
    scenario: Scenario,
    ref: Reference,
    spec: Spec = Spec(),
    *,
    q0=None,
    eta0=None,
    div_bound=1.0,
    metrics_from=0.0,
) -> SimResult:
    """The closed loop for one scenario: controller every td (ZOH), RK4 substeps between.

    Pure and traceable; ``spec`` must be static. q0, eta0 default to the reference's
    start, ref.q[0] and ref.qd[0, 3:5]. Per-step work is elementwise, with no matrix
    factorisations, so vmapped batches vectorise well on CPU and GPU. (Over 60 lines: the
    scan body and the interval helper are closures over the run's precomputed plant,
    controller and flags, and read best in one place.)
    """
    spec = resolve(spec, scenario)
    q0 = ref.q[0] if q0 is None else q0
    eta0 = ref.qd[0, 3:5] if eta0 is None else eta0
    dt = q0.dtype
    td, ns = spec.td, spec.substeps
    h = td / ns
    n = ref.t.shape[0] - 1
    ctrl = _ctrl.make(spec.controller, nominal, td, sat=spec.sat, alloc=spec.alloc)
    qd0 = qdot_at(plant, scenario, jnp.zeros((), dt), q0, eta0)

    def sense(q, qd, k):
        return measure(scenario.sensing, scenario.key, q, qd, k, spec.noise)

    qm0, qdm0 = sense(q0, qd0, 0)
    tau0 = jnp.zeros(2, dt)
    cstate0 = ctrl.init(Obs(qm0, qdm0, tau0))
    exo, rhs = fast_plant(plant, scenario, spec.slots)
    act = scenario.actuator

    def advance(y, t, tau_prev, tau, applied, a_t, tok):
        # the payload and contact depend on time only: evaluate them once at each of the
        # 2 ns + 1 RK4 stage times of this interval (the first is a_t), from coefficients
        # precomputed once per run; the state is a tuple of scalars
        if spec.actuator:
            return actuated_interval(
                exo, rhs, act, y, t, h, ns, tau_prev, tau, applied, a_t, token=tok
            )
        # the torque enters the stages as two scalars materialised by a barrier, not as
        # slices of the controller's output (docs/performance.md, 1.)
        tau = lax.optimization_barrier((tau[0], tau[1]))
        return rk4_substeps_exo(
            rhs(tau, tok), exo, y, t, h, ns, a0=a_t, unroll=_UNROLL, token=tok if ns == 1 else None
        ), None

    def body(carry, k):
        # the plant state is carried as a tuple of scalars (x, y, phi, th_r, th_l, thd_r,
        # thd_l): under vmap each is a contiguous batch vector, and the RK4 stages never
        # read from or write into a stacked (batch, 7) array (docs/performance.md, 1.)
        y, cstate, tau_prev, applied, acc, status, t_fail = carry
        q, _eta = jnp.stack(y[:5]), jnp.stack(y[5:])
        t = ref.t[k]
        tok = store_token(k)  # integrate.materialize: compute once what XLA would repeat
        a_t = exo(t, tok)
        qd = jnp.stack(reduced_qdot(a_t, y[:5], y[5:], tok))
        qm, qdm = sense(q, qd, k)
        rk = RefSample(ref.q[k], ref.qd[k], ref.qdd[k])
        tau_cmd, cstate_new = ctrl.step(cstate, Obs(qm, qdm, tau_prev), rk, gains)
        tau = jnp.clip(tau_cmd, -scenario.tau_max, scenario.tau_max)
        y1, applied1 = advance(y, t, tau_prev, tau, applied, a_t, tok)
        status, t_fail, ok, ex, ey = _check_status(
            status, t_fail, tau, y1, ref.q[k + 1], ref.t[k + 1], div_bound
        )
        # freeze a failed run on its last finite state so nothing downstream turns NaN
        y1 = tuple(jnp.where(ok, a, b) for a, b in zip(y1, y, strict=False))
        tau = jnp.where(ok, tau, tau_prev)
        applied1 = jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), applied1, applied)
        cstate_new = jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), cstate_new, cstate)
        weight = jnp.where(ok & (ref.t[k + 1] >= metrics_from), 1.0, 0.0).astype(dt)
        acc = update(acc, ex, ey, tau, tau_prev, td, weight, k == 0)
        out = None
        if spec.save:
            q1, eta1 = jnp.stack(y1[:5]), jnp.stack(y1[5:])
            out = (q1, qdot_at(plant, scenario, ref.t[k + 1], q1, eta1), tau)
        return (y1, cstate_new, tau, applied1, acc, status, t_fail), out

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
    )
    carry, outs = scan_remat(body, _carry_start(carry0, gains, scenario.tau_max[0]), n, spec.remat)
    acc, status, t_fail = carry[-3:]
    res = SimResult(finalize(acc), status, t_fail)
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
