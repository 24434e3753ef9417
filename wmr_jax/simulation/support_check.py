"""Tip-over and traction of simulated runs, after the fact (issue 36, part 2): the support
normal forces and the friction cone of ``wmr_jax.model.support`` evaluated on the saved
trajectories of a batch (``simulate_batch`` with ``spec.save``), one value per control
interval. Not yet inside the closed loop: a run is not stopped at its tip-over, and the
loop's own status is kept beside this check's.

Per interval [t_k, t_k+1) the motion is taken at its midpoint: wheel rates the mean of
the two instants', accelerations their difference over td, the commanded torque held
over the interval (clipped to the scenario's limit; the actuator's delay and lag are not
followed), the payload present at the midpoint (each item at its height ``Payload.pz``).
A run is TIPPED when the zero-moment point stays outside the support
polygon by more than ``tolerance`` [m] for ``tip_s`` [s] in a row; TRACTION when a driven
wheel's force exceeds mu N (``support.traction_ratio`` > 1) for ``dwell`` [s] in all;
TIPPED wins.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from wmr_jax.model import support as _s
from wmr_jax.simulation.status import OK, TIPPED, TRACTION

TOLERANCE, TIP_S, DWELL = _s.TIP_TOLERANCE, _s.TIP_S, _s.TRACTION_S  # the loop's rules


SupportModel = _s.Model  # the support model: wmr_jax.model.support.Model


def _interval(model, params, pl, tau_max, t, qd0, qd1, tau, td):
    """(tip margin [m], largest traction ratio) of one interval of one scenario."""
    thd, thdd = 0.5 * (qd0[3:5] + qd1[3:5]), (qd1[3:5] - qd0[3:5]) / td
    return _s.interval(model, params, pl, t, thd, thdd, jnp.clip(tau, -tau_max, tau_max))


def _first_run(flags: np.ndarray, k: int) -> np.ndarray:
    """Per row, the index of the interval that completes the first run of ``k``
    consecutive True flags (-1: none)."""
    run = np.zeros(flags.shape[0], int)
    out = np.full(flags.shape[0], -1)
    for j in range(flags.shape[1]):
        run = np.where(flags[:, j], run + 1, 0)
        out = np.where((out < 0) & (run >= k), j, out)
    return out


def check(
    model: SupportModel, batch, res, td: float, *, tolerance=TOLERANCE, tip_s=TIP_S, dwell=DWELL
):
    """{"status" (S,) OK | TIPPED | TRACTION, "t_tip" (S,) [s] (inf: none), "traction_s"
    (S,) [s] over the cone, "min_margin" (S,) [m], "max_traction" (S,)} of the saved
    trajectories ``res`` (a ``SimResult`` with t, qdot, tau) of ``batch``: TIPPED when
    the zero-moment point stays more than ``tolerance`` outside the polygon for ``tip_s``
    [s] in a row (at least one interval), TRACTION when the cone is exceeded for ``dwell``
    [s] in all; intervals after the loop's own failure (``res.t_fail``) do not count."""
    t_all = np.asarray(res.t)
    t = jnp.asarray(t_all.reshape(-1, t_all.shape[-1])[0])  # one time grid for the batch
    mid = 0.5 * (t[1:] + t[:-1])

    def one(params, sc, qd, tau, t_fail):
        f = jax.vmap(lambda tk, a, b_, u: _interval(model, params, sc.payload, sc.tau_max,
                                                     tk, a, b_, u, td))  # fmt: skip
        margin, ratio = f(mid, qd[:-1], qd[1:], tau)
        live = t[1:] <= t_fail
        return jnp.where(live, margin, jnp.inf), jnp.where(live, ratio, 0.0)

    margin, ratio = (
        np.asarray(a)
        for a in jax.jit(jax.vmap(one))(batch.params, batch.scenario, res.qdot, res.tau, res.t_fail)
    )
    k = _first_run(margin < -tolerance, max(1, round(tip_s / td)))
    t_tip = np.where(k >= 0, np.asarray(t)[1:][k], np.inf)
    slip_s = td * np.sum(ratio > 1.0, axis=1)
    status = np.where(np.isfinite(t_tip), TIPPED, np.where(slip_s >= dwell, TRACTION, OK))
    return {
        "status": status.astype(np.int32),
        "t_tip": t_tip,
        "traction_s": slip_s,
        "min_margin": margin.min(axis=1),
        "max_traction": ratio.max(axis=1),
    }
