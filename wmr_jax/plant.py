"""The true plant of the closed loop: its right-hand side and the hot path's fast twin.

The reference form (``exogenous`` + ``plant_rhs_tv``) builds the time-varying parameters
and contact from the scenario at every call; ``fast_plant`` is the same plant with the
time-independent parts precomputed once per run (tests/test_hot_path.py pins the two
together). Dynamics: docs/model.md, eq. (9) in reduced form.
"""

from __future__ import annotations

import jax.numpy as jnp

from . import payload as _payload
from ._util import materialize
from .actuator import Actuator, response
from .disturbances import contact_at, contact_coefficients, contact_from, friction_torque
from .dynamics import qdot, reduced, reduced_qdot, reduced_wheel_accel, wheel_accel
from .integrate import rk4_split_exo
from .params import RobotParams
from .scenario import ALL_SLOTS, Scenario


def plant_rhs(plant: RobotParams, scenario: Scenario, tau):
    """Right-hand side f(t, (q, eta)) of the true plant under a held torque."""
    g = plant_rhs_tv(scenario, tau)

    def f(t, y):
        return g(y, exogenous(plant, scenario, t))

    return f


def exogenous(plant: RobotParams, scenario: Scenario, t):
    """The time-varying plant at time t: (parameters with payload, wheel contact)."""
    return (
        _payload.apply(plant, scenario.payload, t),
        contact_at(plant.r, scenario.slip, scenario.skid, t),
    )


def plant_rhs_tv(scenario: Scenario, tau):
    """f((q, eta), (params_t, contact_t)) of the true plant under a held torque."""

    def f(y, a):
        (q, eta), (p, c) = y, a
        tau_net = tau - friction_torque(scenario.friction, eta)
        return qdot(p, c, q, eta), wheel_accel(p, c, eta, tau_net)

    return f


def fast_plant(plant: RobotParams, scenario: Scenario, slots=None):
    """The hot path's (exo(t), rhs(tau)(y, R)): the same plant as ``exogenous`` and
    ``plant_rhs_tv`` (equal to round-off), with the time-independent parts precomputed
    once per run and the state y = (x, y, phi, theta_r, theta_l, thd_r, thd_l) a tuple of
    scalars, so that a vmapped batch runs as contiguous elementwise vector code.

    exo(t, token=None) returns the reduced coefficients ``dynamics.Reduced`` at time t
    (``token``: ``_util.materialize``); rhs(tau, token=None) takes
    the applied torque as a pair of scalars (tau_r, tau_l) or a (2,) array.

    ``slots`` (``Spec.slots``): (payload items, slip events, skid events), how many
    leading slots of each the plant evaluates; the caller guarantees that the others are
    empty (zero mass, slip ratio, skid velocity), whose terms are exact zeros. None: all."""
    n_items, n_slip, n_skid = ALL_SLOTS if slots is None else slots
    pco = _payload.coefficients(plant, scenario.payload, n_items)
    cco = contact_coefficients(plant.r, scenario.slip, scenario.skid, n_slip, n_skid)
    fr = scenario.friction
    vis, cou = (fr.viscous[0], fr.viscous[1]), (fr.coulomb[0], fr.coulomb[1])
    inv_wc = 1.0 / fr.omega_c

    def exo(t, token=None):
        # the plant and contact at t, stored once before the 18 coefficients read them
        pc = materialize((_payload.apply_coeffs(plant, pco, t, token), contact_from(cco, t)), token)
        return reduced(*pc)

    def rhs(tau, token=None):
        tau_r, tau_l = tau[0], tau[1]

        def f(y, R):
            eta = y[5:]
            tau_net = (
                tau_r - (vis[0] * eta[0] + cou[0] * jnp.tanh(eta[0] * inv_wc)),
                tau_l - (vis[1] * eta[1] + cou[1] * jnp.tanh(eta[1] * inv_wc)),
            )
            return reduced_qdot(R, y[:5], eta, token) + reduced_wheel_accel(R, eta, tau_net)

        return f

    return exo, rhs


_fast_plant = fast_plant  # the name used before the split of rollout.py


def qdot_at(plant: RobotParams, scenario: Scenario, t, q, eta):
    """Generalized velocity of the true plant at time t (reference form)."""
    p, c = exogenous(plant, scenario, t)
    return qdot(p, c, q, eta)


def actuated_interval(
    exo, rhs, act: Actuator, y, t, h, substeps: int, u_prev, u, applied, a0=None, token=None
):
    """One control interval [t, t + substeps h] of the fast plant behind the actuator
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
        return rhs(tau, token)(y, R)

    y = rk4_split_exo(f, exo, u_of, y, t, h, substeps, delay, a0=a0, token=token)
    return y, response(act, u, a_mid, substeps * h - delay)
