"""Conventional SMC (22)-(24) with a nominal model (docs/model.md §4).

The equivalent control inverts the nominal reduced model qdd = f_hat(q, qd) + G(q) tau
(ideal contact, no friction, nominal mass): tau = alloc(a* - f_hat) with
a* = qdd^d - Lambda ed - G sat(s / eps) (the switching gain is ``gains.psi``, expressed
at the acceleration level like SMC-TD's psi so that both use the same units). The
allocation object brings its own nominal drift: the reduced model's f_hat for
``weighted``, zero wheel rows (block-diagonal M_hat of (9)) for ``literal``.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar, NamedTuple

from wmr_jax.controllers.allocation import reduced_drift as drift  # noqa: F401  (public name kept)
from wmr_jax.controllers.base import Gains, Obs, RefSample, SlidingMode, sliding_target


class SMCState(NamedTuple):
    pass


@dataclasses.dataclass(frozen=True)
class SMC(SlidingMode):
    """SMC (24): computed torque on the nominal model plus the switching term."""

    name: ClassVar[str] = "smc"

    def init(self, nominal, td: float, obs0: Obs) -> SMCState:
        return SMCState()

    def step(self, nominal, td: float, state: SMCState, obs: Obs, ref: RefSample, g: Gains):
        a_star, _ = sliding_target(obs, ref, g, self.sat, g.psi)
        drift_ = self.alloc.drift(nominal, obs.q, obs.qd)
        return self.alloc.apply(nominal, obs.q[2], a_star - drift_, g.w), state
