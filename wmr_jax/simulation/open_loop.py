"""The plant under given torques: ``simulate_open_loop``. docs/model.md: the plant,
eq. (9); the multipliers from the matrix form."""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from wmr_jax._util import as_float, check_positive_int, check_time_step, float_dtype, is_concrete
from wmr_jax.model.actuator import check_delay, is_active
from wmr_jax.model.disturbances import contact_at, friction_torque
from wmr_jax.model.dynamics import constrained_accel, constraint_matrix
from wmr_jax.model.integrate import rk4_substeps_exo
from wmr_jax.model.params import RobotParams
from wmr_jax.model.payload import apply as _with_payload
from wmr_jax.model.plant import actuated_interval, make_plant, qdot_at
from wmr_jax.model.scenario import Scenario
from wmr_jax.model.scenario import nominal as _nominal_scenario
from wmr_jax.model.scenario import validate as _validate_scenario


class OpenLoopResult(NamedTuple):
    """The plant under given torques (``simulate_open_loop``).

    Attributes:
        t: (T+1,) the sample instants [s].
        q: (T+1, 5) the configuration.
        qdot: (T+1, 5) its velocity.
        lam: (T+1, 3) the multipliers of (9) at the sample instants (with the torque of
            the following interval; the last sample uses the last torque; behind an
            actuator: the applied torque at the instant).
        tau: (T, 2) the given torques (commands) [N m].
    """

    t: jax.Array
    q: jax.Array
    qdot: jax.Array
    lam: jax.Array
    tau: jax.Array


def _interval(plant, scenario, torques, h, substeps, actuated):
    """The scan body of one sample interval of the open loop: the plant under the held
    command ``torques[k]`` (behind the actuator: through its delay and lag from the
    command before, zero before the first). Carry: (state tuple, command, applied)."""

    def body(carry, k):
        y, u_prev, applied = carry
        t = k * (substeps * h)
        if actuated:
            y1, applied1 = actuated_interval(
                plant, scenario.actuator, y, t, h, substeps, u_prev, torques[k], applied
            )
        else:
            tau = (torques[k][0], torques[k][1])
            y1 = rk4_substeps_exo(plant.rhs(tau), plant.exo, y, t, h, substeps)
            applied1 = applied
        return (y1, torques[k], applied1), (jnp.stack(y1[:5]), jnp.stack(y1[5:]), applied)

    return body


@functools.partial(jax.jit, static_argnames=("substeps", "actuated"))
def _open_loop(params, scenario, torques, dt, q0, eta0, substeps, actuated=False):
    plant = make_plant(params, scenario)
    zero = jnp.zeros(2, q0.dtype)
    y0 = tuple(q0[i] for i in range(5)) + (eta0[0], eta0[1])
    body = _interval(plant, scenario, torques, dt / substeps, substeps, actuated)
    (_, _, last), (qs, etas, applied) = lax.scan(
        body, (y0, zero, zero), jnp.arange(torques.shape[0])
    )
    if actuated:  # the torque at each sample instant is the applied one
        taus = jnp.concatenate([zero[None], applied[1:], last[None]])
    else:
        taus = jnp.concatenate([torques, torques[-1:]])
    q = jnp.concatenate([q0[None], qs])
    eta = jnp.concatenate([eta0[None], etas])
    t = jnp.arange(torques.shape[0] + 1, dtype=q0.dtype) * dt

    def at(tk, qk, ek, tau):
        qdk = qdot_at(plant, tk, qk, ek)
        # the multipliers from the matrix form (the reference formulation)
        p = _with_payload(params, scenario.payload, tk)
        c = contact_at(params.r, scenario.slip, scenario.skid, tk)
        tau_net = tau - friction_torque(scenario.friction, ek)
        _, lam = constrained_accel(p, qk, qdk, tau_net, c)
        return qdk, lam

    qd, lam = jax.vmap(at)(t, q, eta, taus)
    return OpenLoopResult(t, q, qd, lam, torques)


def simulate_open_loop(
    params: RobotParams,
    torques,
    dt,
    *,
    q0=None,
    qdot0=None,
    substeps: int = 1,
    scenario: Scenario | None = None,
) -> OpenLoopResult:
    """Integrate the plant under wheel torques ``torques`` (T, 2) = (tau_r, tau_l), each held
    over ``dt``. With no ``scenario`` the plant is the ideal rigid model of eq. (9). With
    an active ``scenario.actuator`` the torques are commands through its delay (in [0,
    dt]) and lag (docs/actuator.md), the command before the first being zero.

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
    scenario = _nominal_scenario() if scenario is None else _validate_scenario(scenario)
    actuated = not all(is_concrete(x) for x in jax.tree_util.tree_leaves(scenario.actuator))
    if not actuated:
        check_delay(scenario.actuator, dt)
        actuated = is_active(scenario.actuator)
    return _open_loop(
        params, scenario, torques, jnp.asarray(dt, fd), q0, qdot0[3:5], substeps, actuated
    )
