"""The true plant of the closed loop: one expression of its right-hand side.

``make_plant(params, scenario, slots)`` precomputes the time-independent parts of the
payload, contact and friction once per run and returns the plant as two closures: the
time-varying coefficients ``exo(t)`` (``dynamics.Reduced``: they depend on time only) and
the right-hand side ``rhs(tau)(y, R)`` of the state y = (x, y, phi, theta_r, theta_l,
thd_r, thd_l), a tuple of scalars so that a vmapped batch runs as contiguous elementwise
vector code. Every caller (closed loop, open loop, actuator) uses these; the NumPy
reference (tests/numpy_reference.py) and the matrix form of ``dynamics`` are the
independent checks. Dynamics: docs/model.md, eq. (9) in reduced form.

``store`` arguments: a callable returning its argument unchanged, computed once into
buffers where XLA's CPU fusion would recompute it (``_util.store_for``); the identity by
default. The closed loop builds one per control step.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax.numpy as jnp

from wmr_jax._util import identity
from wmr_jax.model import payload as _payload
from wmr_jax.model.actuator import Actuator, response
from wmr_jax.model.disturbances import contact_coefficients, contact_from
from wmr_jax.model.dynamics import reduced, reduced_qdot, reduced_wheel_accel
from wmr_jax.model.integrate import rk4_split_exo
from wmr_jax.model.params import RobotParams
from wmr_jax.model.scenario import ALL_SLOTS, Scenario
from wmr_jax.xla._trig import sincos


class Plant(NamedTuple):
    """The plant of one run: ``exo(t, store)`` -> ``dynamics.Reduced`` at time t;
    ``rhs(tau, store)`` -> f(y, R), the state derivative under the held torque ``tau``
    (a pair of scalars or a (2,) array) as a tuple of 7 scalars."""

    exo: Callable
    rhs: Callable


def make_plant(params: RobotParams, scenario: Scenario, slots=None) -> Plant:
    """The plant ``params`` under ``scenario`` (payload, slip/skid, friction).

    ``slots`` (``Spec.slots``): (payload items, slip events, skid events), how many
    leading slots of each the plant evaluates; the caller guarantees that the others are
    empty (zero mass, slip ratio, skid velocity), whose terms are exact zeros. None: all."""
    n_items, n_slip, n_skid = ALL_SLOTS if slots is None else slots
    pco = _payload.coefficients(params, scenario.payload, n_items)
    cco = contact_coefficients(params.r, scenario.slip, scenario.skid, n_slip, n_skid)
    fr = scenario.friction
    vis, cou = (fr.viscous[0], fr.viscous[1]), (fr.coulomb[0], fr.coulomb[1])
    inv_wc = 1.0 / fr.omega_c

    def exo(t, store=identity):
        # the |sin| mass is read by four fields and the plant and contact by the 18
        # coefficients: each stored once
        p_t = _payload.at(params, pco, t, store(_payload.sin_mass(pco, t)))
        return reduced(*store((p_t, contact_from(cco, t))))

    def rhs(tau, store=identity):
        tau_r, tau_l = tau[0], tau[1]

        def f(y, R):
            eta = y[5:]
            tau_net = (
                tau_r - (vis[0] * eta[0] + cou[0] * jnp.tanh(eta[0] * inv_wc)),
                tau_l - (vis[1] * eta[1] + cou[1] * jnp.tanh(eta[1] * inv_wc)),
            )
            heading = store(sincos(y[2]))
            return reduced_qdot(R, y[:5], eta, heading) + reduced_wheel_accel(R, eta, tau_net)

        return f

    return Plant(exo, rhs)


def qdot_at(plant: Plant, t, q, eta):
    """Generalized velocity (5,) of the plant at time t in configuration q (5,) with
    wheel rates eta (2,)."""
    return jnp.stack(reduced_qdot(plant.exo(t), q, eta))


def actuated_interval(
    plant: Plant,
    act: Actuator,
    y,
    t,
    h,
    substeps: int,
    u_prev,
    u,
    applied,
    a0=None,
    store=identity,
):
    """One control interval [t, t + substeps h] of the plant behind the actuator
    (docs/actuator.md): the command u_prev acts on [t, t + delay), u after, each through
    the lag/rate limit from the applied torque ``applied`` at t. RK4 substeps of size h,
    the one holding t + delay split there. Returns (y at the end, applied torque there)."""
    delay = act.delay
    a_mid = response(act, u_prev, applied, delay)

    def u_of(after, s):
        return response(
            act,
            jnp.where(after, u, u_prev),
            jnp.where(after, a_mid, applied),
            jnp.where(after, s - delay, s),
        )

    def f(y, a):
        R, tau = a
        return plant.rhs(tau, store)(y, R)

    y = rk4_split_exo(f, plant.exo, u_of, y, t, h, substeps, delay, a0=a0, store=store)
    return y, response(act, u, a_mid, substeps * h - delay)
