"""PID on the tracked-point error with feedforward: the baseline every tuned law is
compared against (docs/model.md §4; docs/extending.md builds it step by step).

The tracked point P, ``d`` ahead of the axle, is directly actuated (docs/model.md §5), so
a PID on its error e = q - q^d needs no heading loop. With the reference's acceleration
as feedforward, the desired acceleration
    a* = qdd^d - kd ed - kp e - ki int(e dt)
is allocated onto the wheel torques through the nominal model like SMC's equivalent
control, tau = alloc(a* - f_hat): a computed-torque PID. Only the x and y rows are tuned;
the heading and wheel rows default to pure feedforward (zero gains, small allocation
weights). The integral is held by rectangle rule at the control instants.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar, NamedTuple

import jax

from wmr_jax.controllers.base import DEFAULT_W, Controller, Obs, RefSample, _check_w, gain
from wmr_jax.xla._trig import wrap_angle


class PIDGains(NamedTuple):
    """PID gains per coordinate (x, y, phi, th_r, th_l), each (5,)."""

    kp: jax.Array
    ki: jax.Array
    kd: jax.Array
    w: jax.Array


class PIDState(NamedTuple):
    e_int: jax.Array  # (5,) integral of the error [m s or rad s]


_XY = (0, 1)


@dataclasses.dataclass(frozen=True)
class PID(Controller):
    """Computed-torque PID with acceleration feedforward on the tracked point."""

    name: ClassVar[str] = "pid"
    Gains: ClassVar[type] = PIDGains
    GAINS: ClassVar[tuple] = (
        gain("kp", "1/s^2", "proportional gain", (4.0, 4.0, 0.0, 0.0, 0.0),
             constraint="nonneg", tune=(1e-2, 400.0), coords=_XY),
        gain("ki", "1/s^3", "integral gain", (1.0, 1.0, 0.0, 0.0, 0.0),
             constraint="nonneg", tune=(1e-3, 200.0), coords=_XY),
        gain("kd", "1/s", "derivative gain", (4.0, 4.0, 0.0, 0.0, 0.0),
             constraint="nonneg", tune=(1e-2, 100.0), coords=_XY),
        gain("w", "-", "torque-allocation weights, relative to w_x = w_y = 1", DEFAULT_W,
             constraint="nonneg", tune=(1e-4, 10.0), coords=(2, 3, 4)),
    )  # fmt: skip
    FIXED: ClassVar[tuple] = ("w",)

    def init(self, nominal, td: float, obs0: Obs) -> PIDState:
        return PIDState(0.0 * obs0.q)

    def step(self, nominal, td: float, state: PIDState, obs: Obs, ref: RefSample, g):
        e = obs.q - ref.q
        e = e.at[2].set(wrap_angle(e[2]))
        e_int = state.e_int + td * e
        a_star = ref.qdd - g.kd * (obs.qd - ref.qd) - g.kp * e - g.ki * e_int
        drift = self.alloc.drift(nominal, obs.q, obs.qd)
        return self.alloc.apply(nominal, obs.q[2], a_star - drift, g.w), PIDState(e_int)

    def _check(self, g) -> None:
        _check_w(g)
