"""SMC-TD (33)/(37) and plain TDC (psi = 0) with time-delay estimation from sampled data
(docs/model.md §4).

Time-delay estimation (31): xi(t) ~ qdd(t - td) - g_hat u(t - td). qdd(t - td) is not
measured: it is estimated from the sampled velocities, (qd_k - qd_{k-1}) / td, which is
the mean acceleration over the last hold interval, the one over which u(t - td) acted.
The law (37), with the sign of e = q - q^d kept consistent,
    tau_k = tau_{k-1} + alloc(a*_k - qdd_est),   a* = qdd^d - Lambda ed - psi sat(s / eps)
is the least-squares solution of G tau + xi_hat = a*. The first step has no history:
qdd_est = 0 and tau_{-1} = 0 (xi_hat = 0).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from wmr_jax.controllers import allocation
from wmr_jax.controllers.base import Controller, Gains, Obs, RefSample, saturation, sliding_target
from wmr_jax.model.params import RobotParams


class TDState(NamedTuple):
    qd_prev: jax.Array  # (5,) measured velocity at the previous sample


def smctd(
    nominal: RobotParams, td: float, *, sat="smooth", alloc="weighted", tdc: bool = False
) -> Controller:
    """SMC-TD with nominal (constant) inertia from ``nominal``; ``tdc=True`` drops the
    switching term (plain time-delay control). ``sat``/``alloc``: names or objects."""
    satf = saturation(sat)
    allo = allocation.get(alloc)

    def init(obs0: Obs) -> TDState:
        return TDState(obs0.qd)

    def step(state: TDState, obs: Obs, ref: RefSample, g: Gains):
        k = jnp.zeros_like(g.psi) if tdc else g.psi
        a_star, _ = sliding_target(obs, ref, g, satf, k)
        qdd_est = (obs.qd - state.qd_prev) / td
        tau = obs.tau_prev + allo.apply(nominal, obs.q[2], a_star - qdd_est, g.w)
        return tau, TDState(obs.qd)

    return Controller("tdc" if tdc else "smctd", init, step)


def tdc(nominal: RobotParams, td: float, **kw) -> Controller:
    return smctd(nominal, td, tdc=True, **kw)
