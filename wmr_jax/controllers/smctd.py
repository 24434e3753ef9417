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

import dataclasses
from typing import ClassVar, NamedTuple

import jax
import jax.numpy as jnp

from wmr_jax.controllers.base import Gains, Obs, RefSample, SlidingMode, sliding_target


class TDState(NamedTuple):
    qd_prev: jax.Array  # (5,) measured velocity at the previous sample


@dataclasses.dataclass(frozen=True)
class SMCTD(SlidingMode):
    """SMC-TD (37): time-delay estimation plus the switching term, nominal (constant)
    inertia from the problem's nominal model."""

    name: ClassVar[str] = "smctd"

    def init(self, nominal, td: float, obs0: Obs) -> TDState:
        return TDState(obs0.qd)

    def _switch(self, g: Gains):
        return g.psi

    def step(self, nominal, td: float, state: TDState, obs: Obs, ref: RefSample, g: Gains):
        a_star, _ = sliding_target(obs, ref, g, self.sat, self._switch(g))
        qdd_est = (obs.qd - state.qd_prev) / td
        tau = obs.tau_prev + self.alloc.apply(nominal, obs.q[2], a_star - qdd_est, g.w)
        return tau, TDState(obs.qd)


@dataclasses.dataclass(frozen=True)
class TDC(SMCTD):
    """Plain time-delay control: SMC-TD without the switching term (psi is not used, so
    the tuners keep it fixed)."""

    name: ClassVar[str] = "tdc"
    FIXED: ClassVar[tuple] = ("psi", "w")

    def _switch(self, g: Gains):
        return jnp.zeros_like(g.psi)
