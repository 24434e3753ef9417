"""Conventional SMC (22)-(24) with a nominal model (docs/model.md §4).

The equivalent control inverts the nominal reduced model qdd = f_hat(q, qd) + G(q) tau
(ideal contact, no friction, nominal mass): tau = alloc(a* - f_hat) with
a* = qdd^d - Lambda ed - G sat(s / eps) (the switching gain is ``gains.psi``, expressed
at the acceleration level like SMC-TD's psi so that both use the same units). The
allocation object brings its own nominal drift: the reduced model's f_hat for
``weighted``, zero wheel rows (block-diagonal M_hat of (9)) for ``literal``.
"""

from __future__ import annotations

from typing import NamedTuple

from wmr_jax.controllers import allocation
from wmr_jax.controllers.allocation import reduced_drift as drift  # noqa: F401  (public name kept)
from wmr_jax.controllers.base import Controller, Gains, Obs, RefSample, saturation, sliding_target
from wmr_jax.model.params import RobotParams


class SMCState(NamedTuple):
    pass


def smc(nominal: RobotParams, td: float, *, sat="smooth", alloc="weighted") -> Controller:
    """SMC (24); ``sat``/``alloc`` are names or ``Saturation``/``Allocation`` objects."""
    del td
    satf = saturation(sat)
    allo = allocation.get(alloc)

    def init(obs0: Obs) -> SMCState:
        return SMCState()

    def step(state: SMCState, obs: Obs, ref: RefSample, g: Gains):
        a_star, _ = sliding_target(obs, ref, g, satf, g.psi)
        tau = allo.apply(nominal, obs.q[2], a_star - allo.drift(nominal, obs.q, obs.qd), g.w)
        return tau, state

    return Controller("smc", init, step)
