"""Tables I/II metrics, reduced inside the closed-loop scan.

Errors are sampled at the controller instants t_1 .. t_N (after each hold interval).
avg/max of |x|, |y| error and of the Euclidean path error, in mm; torque total variation
sum_k |tau_k - tau_{k-1}| (chattering, N m) and control energy sum_k |tau_k|^2 td
(N^2 m^2 s). Percentages are of the path's reference size (3 m circle diameter, 2.4 m
lawn-mower span), added outside the compiled code.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from wmr_jax._util import safe_norm2
from wmr_jax.simulation.status import ERROR_BOUND, NONFINITE, OK


class Acc(NamedTuple):
    n: jax.Array
    sum_ex: jax.Array
    max_ex: jax.Array
    sum_ey: jax.Array
    max_ey: jax.Array
    sum_ep: jax.Array
    max_ep: jax.Array
    sum_ep2: jax.Array
    tv: jax.Array
    energy: jax.Array


def init_acc(dtype) -> Acc:
    z = jnp.zeros((), dtype)
    return Acc(z, z, z, z, z, z, z, z, z, z)


def update(acc: Acc, ex, ey, tau, tau_prev, td, weight, first):
    """Accumulate one sample; ``weight`` is 1 inside the metrics window and 0 outside."""
    ax, ay = jnp.abs(ex), jnp.abs(ey)
    ep = safe_norm2(ex, ey)
    dtau = jnp.where(first, 0.0, jnp.sum(jnp.abs(tau - tau_prev)))
    return Acc(
        n=acc.n + weight,
        sum_ex=acc.sum_ex + weight * ax,
        max_ex=jnp.maximum(acc.max_ex, weight * ax),
        sum_ey=acc.sum_ey + weight * ay,
        max_ey=jnp.maximum(acc.max_ey, weight * ay),
        sum_ep=acc.sum_ep + weight * ep,
        max_ep=jnp.maximum(acc.max_ep, weight * ep),
        sum_ep2=acc.sum_ep2 + weight * ep * ep,
        tv=acc.tv + weight * dtau,
        energy=acc.energy + weight * jnp.sum(tau * tau) * td,
    )


KEYS = (
    "avg_x_err_mm",
    "max_x_err_mm",
    "avg_y_err_mm",
    "max_y_err_mm",
    "avg_path_err_mm",
    "max_path_err_mm",
    "rms_path_err_mm",
    "torque_tv",
    "control_energy",
)
ERROR_KEYS = KEYS[:6]  # the tracking errors of Tables I/II (avg/max of x, y, path)
PCT_KEYS = tuple(k.replace("_mm", "_pct") for k in ERROR_KEYS)  # the same in % of the size
PATH_KEYS = KEYS[4:7]  # the path error: average, maximum, RMS
SUMMARY_KEYS = PATH_KEYS + KEYS[7:]  # what a batch summary reports: path error, TV, energy


def finalize(acc: Acc) -> dict:
    n = jnp.maximum(acc.n, 1.0)
    return {
        "avg_x_err_mm": 1e3 * acc.sum_ex / n,
        "max_x_err_mm": 1e3 * acc.max_ex,
        "avg_y_err_mm": 1e3 * acc.sum_ey / n,
        "max_y_err_mm": 1e3 * acc.max_ey,
        "avg_path_err_mm": 1e3 * acc.sum_ep / n,
        "max_path_err_mm": 1e3 * acc.max_ep,
        "rms_path_err_mm": 1e3 * jnp.sqrt(acc.sum_ep2 / n + 1e-30),
        "torque_tv": acc.tv,
        "control_energy": acc.energy,
    }


def with_percent(m: dict, size_m: float) -> dict:
    """Add the Table I/II percentages: error in % of the reference size."""
    out = dict(m)
    for k, pct in zip(ERROR_KEYS, PCT_KEYS, strict=True):
        out[pct] = m[k] / (10.0 * size_m)
    return out


def batch_summary(result) -> dict:
    """Means of the metrics over the scenarios that did not diverge, with counts.

    ``result`` is a ``SimResult`` whose status has the scenario axis last (shape (S,) or
    (G, S)); an unbatched result counts as a batch of one. A diverged scenario's metrics
    (accumulated up to its failure) are excluded from the means, never averaged in, and
    counted instead: 'n_diverged', 'n_nonfinite', 'n_error_bound', 'n_scenarios'. Means
    over a batch in which every scenario diverged are NaN. Traceable (jit/vmap-safe).
    """
    status = jnp.asarray(result.status)
    if status.ndim == 0:
        status = status[None]
    ok = status == OK
    n_ok = jnp.sum(ok, axis=-1)
    out = {}
    for k, v in result.metrics.items():
        v = jnp.reshape(jnp.asarray(v), status.shape)
        total = jnp.sum(jnp.where(ok, v, 0.0), axis=-1)
        out[k] = jnp.where(n_ok > 0, total / jnp.maximum(n_ok, 1), jnp.nan)
    out["n_scenarios"] = jnp.full(n_ok.shape, status.shape[-1], jnp.int32)
    out["n_diverged"] = jnp.sum(~ok, axis=-1).astype(jnp.int32)
    out["n_nonfinite"] = jnp.sum(status == NONFINITE, axis=-1).astype(jnp.int32)
    out["n_error_bound"] = jnp.sum(status == ERROR_BOUND, axis=-1).astype(jnp.int32)
    return out
