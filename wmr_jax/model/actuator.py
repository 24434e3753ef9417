"""Actuator model between the controller's command and the wheel torque (docs/actuator.md).

The command u_k computed at t_k is clipped to the torque limit and reaches the drive
after an input delay: the previous command u_{k-1} still acts on [t_k, t_k + delay), u_k
on [t_k + delay, t_k+1). The drive follows its (piecewise constant) command through a
first-order lag with time constant tau_lag, optionally rate limited:
    d tau_a / dt = clip((u - tau_a) / tau_lag, -rate_max, rate_max)
(tau_lag = 0: tau_a follows u at the rate limit, or at once without one). Because u is
constant on each piece, this ODE has a closed form (``response``), used at every RK4 stage
time: exact for any tau_lag (no stiffness for tau_lag << the RK4 step) and smooth in delay
and tau_lag. The applied torque at t_k is a state carried by the closed loop.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from wmr_jax._util import _fmt, float_dtype


class Actuator(NamedTuple):
    """The drive between the controller's command and the wheel torque (a pytree; leaves
    may carry a leading scenario axis).

    Attributes:
        delay: () input delay [s], in [0, td].
        tau_lag: () first-order torque lag time constant [s]; 0: none.
        rate_max: () torque rate limit [N m/s], > 0; inf: none.
    """

    delay: jax.Array
    tau_lag: jax.Array
    rate_max: jax.Array

    @classmethod
    def off(cls) -> "Actuator":
        """No delay, no lag, no rate limit: the command is the applied torque."""
        dt = float_dtype()
        z = jnp.zeros((), dt)
        return cls(z, z, jnp.asarray(jnp.inf, dt))

    @classmethod
    def make(cls, delay=0.0, tau_lag=0.0, rate_max=float("inf")) -> "Actuator":
        """An actuator from numbers (or arrays) in the working float dtype; not validated
        here (``scenario.validate`` checks it with the scenario)."""
        dt = float_dtype()
        return cls(jnp.asarray(delay, dt), jnp.asarray(tau_lag, dt), jnp.asarray(rate_max, dt))


def is_active(act: Actuator) -> bool:
    """Whether concrete actuator values (batched or not) do anything at all."""
    return bool(
        np.any(np.asarray(act.delay) != 0)
        or np.any(np.asarray(act.tau_lag) != 0)
        or np.any(np.isfinite(np.asarray(act.rate_max)))
    )


def check_delay(act: Actuator, td: float) -> None:
    """ValueError naming the field when a concrete delay exceeds the control period."""
    d = np.asarray(act.delay, dtype=float)
    if np.any(d > td * (1.0 + 1e-12)):
        raise ValueError(f"scenario.actuator.delay must be in [0, td] = [0, {td}], got {_fmt(d)}")


def response(act: Actuator, u, a0, s):
    """Applied torque s >= 0 seconds after a piece starts with applied torque a0 under the
    constant command u (arrays of the same shape): the closed form of the module's ODE.

    With e0 = u - a0 and e_lin = rate_max tau_lag, the rate limit acts while |u - tau_a|
    > e_lin: a linear ramp at rate_max for T1 = (|e0| - e_lin)^+ / rate_max, then the
    exponential u - sign(e0) min(|e0|, e_lin) exp(-(s - T1) / tau_lag)."""
    lag, rate = act.tau_lag, act.rate_max
    s = jnp.maximum(s, 0.0)
    lag_pos, rate_fin = lag > 0, jnp.isfinite(rate)
    r = jnp.where(rate_fin, rate, 1.0)
    e0 = u - a0
    mag, sgn = jnp.abs(e0), jnp.sign(e0)
    e_lin = jnp.where(rate_fin, r * lag, jnp.inf)
    t1 = jnp.where(rate_fin, jnp.maximum(mag - e_lin, 0.0) / r, 0.0)
    e1 = jnp.minimum(mag, e_lin)
    lag_s = jnp.where(lag_pos, lag, 1.0)
    tail = jnp.where(lag_pos, u - sgn * e1 * jnp.exp(-jnp.maximum(s - t1, 0.0) / lag_s), u)
    return jnp.where(s < t1, a0 + sgn * r * s, tail)


VALIDATION = (
    # name, allow inf, predicate, words (scenario.validate runs these)
    ("actuator.delay", False, lambda v: v >= 0, "non-negative (and at most td)"),
    ("actuator.tau_lag", False, lambda v: v >= 0, "non-negative"),
    ("actuator.rate_max", True, lambda v: v > 0, "positive (inf = none)"),
)
