"""The convenience entry points: ``simulate`` (sample the path, validate eagerly, vmap over
batched scenarios and/or gains, cache compiled functions) and ``simulate_open_loop``
(the plant under given torques). docs/model.md: the plant, eq. (9).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from . import controllers as _ctrl
from . import payload as _payload
from ._util import as_float, check_positive_int, check_time_step, float_dtype, is_concrete
from .actuator import check_delay, is_active
from .controllers.base import Gains
from .disturbances import contact_at, friction_torque
from .dynamics import constrained_accel, constraint_matrix, qdot
from .integrate import rk4_substeps
from .loop import Spec, closed_loop
from .metrics import with_percent
from .params import RobotParams
from .paths import Path, Reference
from .plant import actuated_interval, fast_plant, plant_rhs
from .scenario import Scenario
from .scenario import nominal as _nominal_scenario
from .scenario import validate as _validate_scenario


# ------------------------------------------------------------------------------ simulate
def _batched(x, base_ndim):
    return x.ndim > base_ndim


@functools.lru_cache(maxsize=64)
def _compiled(spec: Spec, plant_b: bool, gains_b: bool, scen_b: bool):
    def one(plant, nominal, gains, scenario, ref, q0, eta0, div_bound, metrics_from):
        return closed_loop(
            plant,
            nominal,
            gains,
            scenario,
            ref,
            spec,
            q0=q0,
            eta0=eta0,
            div_bound=div_bound,
            metrics_from=metrics_from,
        )

    f = one
    if scen_b or plant_b:
        f = jax.vmap(
            f,
            in_axes=(
                0 if plant_b else None,
                None,
                None,
                0 if scen_b else None,
                None,
                None,
                None,
                None,
                None,
            ),
        )
    if gains_b:
        f = jax.vmap(f, in_axes=(None, None, 0, None, None, None, None, None, None))
    return jax.jit(f)


def _models(params, nominal, gains, scenario):
    """The run's (params, nominal, gains, scenario): types checked, defaults filled in
    (Drishti, the default gains, the ideal plant), values validated."""
    for name, p in (
        ("params", params),
        ("nominal", nominal),
        ("gains", gains),
        ("scenario", scenario),
    ):
        want = {"gains": Gains, "scenario": Scenario}.get(name, RobotParams)
        if p is not None and not isinstance(p, want):
            raise ValueError(f"{name} must be a wmr_jax.{want.__name__}, got {type(p).__name__}")
    params = RobotParams.drishti() if params is None else params.validate()
    nominal = RobotParams.drishti() if nominal is None else nominal.validate()
    gains = _ctrl.gains() if gains is None else _ctrl.validate_gains(gains)
    scenario = _nominal_scenario() if scenario is None else _validate_scenario(scenario)
    return params, nominal, gains, scenario


def _initial_state(ref, q0, eta0):
    """(q0, eta0): the reference's start where not given; shapes (5,), (2,) and finite."""
    q0 = ref.q[0] if q0 is None else as_float(q0, "q0")
    eta0 = ref.qd[0, 3:5] if eta0 is None else as_float(eta0, "eta0")
    if q0.shape != (5,) or eta0.shape != (2,):
        raise ValueError(
            f"q0 must have shape (5,) and eta0 shape (2,), got {q0.shape}, {eta0.shape}"
        )
    for name, v in (("q0", q0), ("eta0", eta0)):
        if is_concrete(v) and not bool(jnp.all(jnp.isfinite(v))):
            raise ValueError(f"{name} must be finite, got {v}")
    return q0, eta0


def _run(spec, params, nominal, gains, scenario, ref, q0, eta0, div_bound, metrics_from):
    """The compiled closed loop for the batch axes the inputs carry, called."""
    plant_b = _batched(params.m, 0)
    gains_b = _batched(gains.lam, 1)
    scen_b = _batched(scenario.tau_max, 1)
    if plant_b and scen_b and params.m.shape[0] != scenario.tau_max.shape[0]:
        raise ValueError("batched params and scenarios must have the same batch size")
    f = _compiled(spec, plant_b, gains_b, scen_b)
    dt = float_dtype()
    res = f(
        params,
        nominal,
        gains,
        scenario,
        ref,
        q0,
        eta0,
        jnp.asarray(div_bound, dt),
        jnp.asarray(metrics_from, dt),
    )
    return res


def simulate(
    path: Path | str = "circle",
    controller: str = "smctd",
    gains: Gains | None = None,
    scenario: Scenario | None = None,
    *,
    params: RobotParams | None = None,
    nominal: RobotParams | None = None,
    td: float = 0.1,
    t_final: float | None = None,
    substeps: int = 10,
    sat: str = "smooth",
    alloc: str = "weighted",
    save: bool = True,
    q0=None,
    eta0=None,
    div_bound: float = 1.0,
    metrics_from: float = 0.0,
    literal: bool = False,
    ref: Reference | None = None,
):
    """Run the closed loop: the one entry point.

    path        a ``Path`` or 'circle' | 'lawnmower' | 'figure8' (``literal`` picks the
                paper-literal circle/lawn mower)
    controller  'smc' | 'smctd' | 'tdc';  gains: ``Gains`` (5,) or batched (G, 5)
    scenario    ``Scenario`` or a batch (leading axis S) of them; default: ideal plant
    params      true plant (default Drishti); may be batched along the scenario axis
    nominal     the controller's model (default Drishti, 35 kg)
    Returns a ``SimResult`` whose leaves have leading axes (G, S) as batched; metrics
    also carry the Table I/II percentages.
    """
    from .paths import get as _get_path

    if isinstance(path, str):
        path = _get_path(path, literal=literal)
    if not isinstance(path, Path):
        raise ValueError(f"path must be a wmr_jax.Path or a path name, got {type(path).__name__}")
    td = check_time_step("td", td)
    substeps = check_positive_int("substeps", substeps)
    t_final = path.t_final if t_final is None else check_time_step("t_final", t_final)
    if t_final < td:
        raise ValueError(f"t_final ({t_final}) must be at least td ({td})")
    div_bound = check_time_step("div_bound", div_bound)
    params, nominal, gains, scenario = _models(params, nominal, gains, scenario)
    check_delay(scenario.actuator, td)
    spec = Spec.for_scenario(
        scenario, controller=controller, sat=sat, alloc=alloc, td=td, substeps=substeps, save=save
    )
    _ctrl.make(controller, nominal, td, sat=sat, alloc=alloc)  # eager name checks
    if ref is None:
        ref = path.sample(nominal, t_final, td)
    q0, eta0 = _initial_state(ref, q0, eta0)
    res = _run(spec, params, nominal, gains, scenario, ref, q0, eta0, div_bound, metrics_from)
    return res._replace(metrics=with_percent(res.metrics, path.size_m))


# ----------------------------------------------------------------------------- open loop
class OpenLoopResult(NamedTuple):
    t: jax.Array  # (T+1,)
    q: jax.Array  # (T+1, 5)
    qdot: jax.Array  # (T+1, 5)
    lam: jax.Array  # (T+1, 3) multipliers of (9) at the sample instants (torque of the
    # following interval; the last sample uses the last torque; behind
    # an actuator: the applied torque at the instant)
    tau: jax.Array  # (T, 2) the given torques (commands)


def _actuated_open_loop(params, scenario, torques, dt, q0, eta0, substeps):
    """The open loop behind the actuator (torques[k] is the command issued at k dt, the
    command before the first is zero): (q, eta) at the sample instants and the applied
    torque there."""
    h = dt / substeps
    exo, rhs = fast_plant(params, scenario)

    def body(carry, k):
        (q, eta), u_prev, applied = carry
        y = tuple(q[i] for i in range(5)) + (eta[0], eta[1])
        y, applied1 = actuated_interval(
            exo, rhs, scenario.actuator, y, k * dt, h, substeps, u_prev, torques[k], applied
        )
        y1 = (jnp.stack(y[:5]), jnp.stack(y[5:]))
        return (y1, torques[k], applied1), (y1, applied)

    zero = jnp.zeros(2, q0.dtype)
    (_, _, last), (ys, applied) = lax.scan(
        body, ((q0, eta0), zero, zero), jnp.arange(torques.shape[0])
    )
    return ys, jnp.concatenate([applied[1:], last[None]])


@functools.partial(jax.jit, static_argnames=("substeps", "actuated"))
def _open_loop(params, scenario, torques, dt, q0, eta0, substeps, actuated=False):
    h = dt / substeps

    def body(y, k):
        tau = torques[k]
        y1 = rk4_substeps(plant_rhs(params, scenario, tau), k * dt, y, h, substeps)
        return y1, y1

    if actuated:  # the torque at each sample instant is the applied one
        (qs, etas), applied = _actuated_open_loop(params, scenario, torques, dt, q0, eta0, substeps)
        taus = jnp.concatenate([jnp.zeros((1, 2), q0.dtype), applied])
    else:
        _, (qs, etas) = lax.scan(body, (q0, eta0), jnp.arange(torques.shape[0]))
        taus = jnp.concatenate([torques, torques[-1:]])
    q = jnp.concatenate([q0[None], qs])
    eta = jnp.concatenate([eta0[None], etas])
    t = jnp.arange(torques.shape[0] + 1, dtype=q0.dtype) * dt

    def at(tk, qk, ek, tau):
        p = _payload.apply(params, scenario.payload, tk)
        c = contact_at(params.r, scenario.slip, scenario.skid, tk)
        qdk = qdot(p, c, qk, ek)
        tau_net = tau - friction_torque(scenario.friction, ek)
        _, lam = constrained_accel(p, qk, qdk, tau_net, c)
        return qdk, lam

    qd, lam = jax.vmap(at)(t, q, eta, taus)
    return OpenLoopResult(t, q, qd, lam, torques)


def simulate_open_loop(
    params: RobotParams,
    torques,
    dt,
    *,
    q0=None,
    qdot0=None,
    substeps: int = 1,
    scenario: Scenario | None = None,
) -> OpenLoopResult:
    """Integrate the plant under wheel torques ``torques`` (T, 2) = (tau_r, tau_l), each held
    over ``dt``. With no ``scenario`` the plant is the ideal rigid model of eq. (9). With
    an active ``scenario.actuator`` the torques are commands through its delay (in [0,
    dt]) and lag (docs/actuator.md), the command before the first being zero.

    qdot0 must satisfy the constraints A(q0) qdot0 = 0 (only its wheel rates are used to
    build the state; the rest is checked)."""
    params = params.validate()
    dt = check_time_step("dt", dt)
    substeps = check_positive_int("substeps", substeps)
    torques = as_float(torques, "torques")
    if torques.ndim != 2 or torques.shape[1] != 2 or torques.shape[0] < 1:
        raise ValueError(f"torques must have shape (T, 2) with T >= 1, got {torques.shape}")
    if is_concrete(torques) and not bool(jnp.all(jnp.isfinite(torques))):
        raise ValueError("torques must be finite")
    fd = float_dtype()
    q0 = jnp.zeros(5, fd) if q0 is None else as_float(q0, "q0")
    qdot0 = jnp.zeros(5, fd) if qdot0 is None else as_float(qdot0, "qdot0")
    if q0.shape != (5,) or qdot0.shape != (5,):
        raise ValueError(f"q0 and qdot0 must have shape (5,), got {q0.shape} and {qdot0.shape}")
    res = constraint_matrix(params, q0) @ qdot0
    scale = 1.0 + float(jnp.max(jnp.abs(qdot0)))
    if is_concrete(res) and float(jnp.max(jnp.abs(res))) > 1e-6 * scale:
        raise ValueError(f"qdot0 violates the constraints (6)-(8): A(q0) qdot0 = {res}")
    scenario = _nominal_scenario() if scenario is None else _validate_scenario(scenario)
    actuated = not all(is_concrete(x) for x in jax.tree_util.tree_leaves(scenario.actuator))
    if not actuated:
        check_delay(scenario.actuator, dt)
        actuated = is_active(scenario.actuator)
    return _open_loop(
        params, scenario, torques, jnp.asarray(dt, fd), q0, qdot0[3:5], substeps, actuated
    )
