"""Conventional SMC (22)-(24) with a nominal model.

The equivalent control inverts the nominal reduced model qdd = f_hat(q, qd) + G(q) tau
(ideal contact, no friction, nominal mass): tau = alloc(a* - f_hat) with
a* = qdd^d - Lambda ed - G sat(s / eps) (the switching gain is ``gains.psi``, expressed
at the acceleration level like SMC-TD's psi so that both use the same units).
"""
from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from ..dynamics import Contact, qddot, wheel_accel
from ..params import RobotParams
from . import allocation
from .base import Controller, Gains, Obs, RefSample, sat_fn, sliding_target


class SMCState(NamedTuple):
    pass


def drift(p: RobotParams, q, qd):
    """f_hat: nominal acceleration with zero torque at the measured wheel rates."""
    eta = qd[3:5]
    c = Contact.ideal(p.r)
    etad0 = wheel_accel(p, c, eta, jnp.zeros_like(eta))
    return qddot(p, c, q, eta, etad0)


def smc(nominal: RobotParams, td: float, *, sat: str = "smooth", alloc: str = "weighted") -> Controller:
    del td
    satf = sat_fn(sat)
    allocf = allocation.get(alloc)

    def init(obs0: Obs) -> SMCState:
        return SMCState()

    def step(state: SMCState, obs: Obs, ref: RefSample, g: Gains):
        a_star, _ = sliding_target(obs, ref, g, satf, g.psi)
        if alloc == "literal":
            # rows 4-5 of u = M_hat a* + V_hat: V_hat has zero wheel rows
            tau = allocf(nominal, obs.q[2], a_star, g.w)
        else:
            tau = allocf(nominal, obs.q[2], a_star - drift(nominal, obs.q, obs.qd), g.w)
        return tau, state

    return Controller("smc", init, step)
