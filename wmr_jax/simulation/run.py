"""Running closed loops: ``simulate_batch`` (the vmap of ``closed_loop`` over a batch,
traceable), and its two host-side wrappers over one jitted function: ``evaluate``
(fixed-size chunks, per-scenario numpy metrics: what every study and tuner uses) and
``simulate`` (the convenience entry point: a path name in, any batch axes). Both validate
through ``Problem.build``. docs/model.md: the loop.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from wmr_jax._util import is_concrete
from wmr_jax.controllers.base import Gains
from wmr_jax.model.actuator import check_delay
from wmr_jax.model.params import RobotParams
from wmr_jax.model.scenario import Batch, Scenario
from wmr_jax.model.scenario import nominal as _nominal_scenario
from wmr_jax.model.scenario import validate as _validate_scenario
from wmr_jax.paths import Path, Reference
from wmr_jax.simulation.loop import SimResult, closed_loop
from wmr_jax.simulation.metrics import with_percent
from wmr_jax.simulation.problem import Problem, build
from wmr_jax.xla.traces import reusable

TRAJ_BYTES = 64 * 2**20  # evaluate's chunks keep their trajectories below this (evaluate)


def simulate_batch(problem: Problem, gains: Gains, batch: Batch) -> SimResult:
    """The closed loop of one set of gains over every scenario of ``batch`` (traceable).

    Args:
      problem: what is simulated (``Problem.build``).
      gains: one set of gains, or a batch of G sets (leading axis on every leaf).
      batch: the true plants and scenarios, leading axis S.

    Returns a ``SimResult`` whose leaves have a leading axis S (G, S with batched gains);
    trajectories are kept when ``problem.spec.save`` is True."""

    def over_batch(g):
        return jax.vmap(lambda plant, scen: closed_loop(problem, plant, g, scen))(
            batch.params, batch.scenario
        )

    if _gains_batched(gains):
        return jax.vmap(over_batch)(gains)
    return over_batch(gains)


def _gains_batched(gains) -> bool:
    """Whether ``gains`` (any controller's gains: (5,) leaves) holds a batch of sets."""
    return jnp.ndim(jax.tree_util.tree_leaves(gains)[0]) > 1


_run = reusable(simulate_batch)  # the one jitted closed loop; its trace kept across runs


def _spread_devices() -> int:
    """How many devices ``spread`` uses: this process's, when one process has several."""
    n = jax.local_device_count()
    return n if n > 1 and jax.process_count() == 1 else 1


def spread(batch: Batch) -> Batch:
    """``batch`` sharded over this process's devices along its scenario axis when there
    are several and they divide it (a CPU split by ``wmr_jax.xla.host_devices``, or
    several GPUs); else unchanged. One process only: a run of several processes shards
    its own way (tuning.store.distributed)."""
    n = _spread_devices()
    if n == 1 or batch.n % n:
        return batch
    mesh = jax.sharding.Mesh(np.array(jax.local_devices()), ("s",))
    sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("s"))
    if not all(map(is_concrete, jax.tree_util.tree_leaves(batch))):
        return jax.device_put(batch, sharding)
    # from the host: a device array resharded by device_put compiles a slicing program
    # per leaf shape (~30 ms each); host slices are copied without compiling anything
    return jax.device_put(jax.tree_util.tree_map(np.asarray, batch), sharding)


def replicate(tree, like: Batch):
    """``tree`` held whole by every device ``like`` (a batch from ``spread``) is sharded
    over; unchanged when ``like`` is on one device. Arrays passed to a jitted function
    beside a spread batch then have the placement its outputs get, so feeding the
    outputs back (an optimiser's parameters and state) compiles nothing new: uncommitted
    inputs on the first call and mesh-replicated outputs on the second would compile the
    function twice."""
    s = getattr(jax.tree_util.tree_leaves(like)[0], "sharding", None)
    if not isinstance(s, jax.sharding.NamedSharding) or len(s.device_set) < 2:
        return tree
    return jax.device_put(tree, jax.sharding.NamedSharding(s.mesh, jax.sharding.PartitionSpec()))


def evaluate(
    problem: Problem,
    gains: Gains,
    batch: Batch,
    *,
    chunk: int | None = None,
    actuator: bool | None = None,
    keep=(),
):
    """Per-scenario numpy metrics and status of one set of gains over a batch, on the host.

    Args:
      problem: what is simulated (``Problem.build``).
      gains: one set of gains.
      batch: the plants and scenarios (leading axis S).
      chunk: scenarios per compiled call (default 16 per device, spread over this
        process's devices); the last chunk is padded by repetition, so one program
        serves every batch size.
      actuator: as in ``Problem.for_batch`` (True: one program for batches with and
        without actuator delay, e.g. the points of a stress grid).
      keep (Sequence[int]): scenario indices whose runs, trajectories included, are returned too.

    Returns (metrics: dict of (S,) arrays, status: (S,) ints), and with ``keep`` also
    {i: the unbatched ``SimResult`` of scenario i}. A chunk computes its trajectories when
    they take at most ``TRAJ_BYTES`` (the metrics are bitwise the same), so the kept runs
    come out of the same program; above that the kept scenarios are run again."""
    n = batch.n
    chunk = 16 * _spread_devices() if chunk is None else chunk
    keep = _keep_indices(keep, n)
    steps = problem.ref.t.shape[0]
    itemsize = jnp.dtype(problem.ref.t.dtype).itemsize
    save = chunk * steps * 13 * itemsize <= TRAJ_BYTES  # q, qdot (5 each), tau (2), t
    problem = problem.with_spec(save=save).for_batch(batch, actuator=actuator)
    outs, stats, runs = [], [], {}
    for s in range(0, n, chunk):
        idx = np.arange(s, s + chunk) % n
        res = _run(problem, gains, spread(batch.take(idx)))
        k = min(chunk, n - s)
        outs.append({key: np.asarray(v)[:k] for key, v in res.metrics.items()})
        stats.append(np.asarray(res.status)[:k])
        for i in keep if save else ():
            if s <= i < s + k:
                runs[i] = jax.tree_util.tree_map(lambda x, j=i - s: np.asarray(x)[j], res)
    metrics = {key: np.concatenate([o[key] for o in outs]) for key in outs[0]}
    if not keep:
        return metrics, np.concatenate(stats)
    if not save:  # long runs in wide chunks: only the kept scenarios, with trajectories
        p = problem.with_spec(save=True)
        one = _run(p, gains, batch.take(np.asarray(keep)))
        runs = {
            i: jax.tree_util.tree_map(lambda x, j=j: np.asarray(x)[j], one)
            for j, i in enumerate(keep)
        }
    return metrics, np.concatenate(stats), runs


def _keep_indices(keep, n: int) -> list:
    try:
        items = list(keep)  # once: a generator is read a single time
        out = [int(i) for i in items]
    except (TypeError, ValueError):
        raise ValueError(f"keep must be scenario indices, got {keep!r}") from None
    if any(isinstance(i, bool) or not 0 <= j < n for i, j in zip(items, out, strict=True)):
        raise ValueError(f"keep must be scenario indices in [0, {n}), got {items!r}")
    return out


def _models(ctrl, params, gains, scenario):
    """The run's (params, gains, scenario): types checked, defaults filled in (Drishti,
    the controller's default gains, the ideal plant), values validated."""
    for name, p, want in (
        ("params", params, RobotParams),
        ("gains", gains, ctrl.Gains),
        ("scenario", scenario, Scenario),
    ):
        if p is not None and not isinstance(p, want):
            raise ValueError(
                f"{name} must be a {want.__module__.split('.')[0]}.{want.__name__}"
                f"{' (the gains of ' + ctrl.name + ')' if name == 'gains' else ''}, "
                f"got {type(p).__name__}"
            )
    params = RobotParams.drishti() if params is None else params.validate()
    gains = ctrl.gains() if gains is None else ctrl.validate(gains)
    scenario = _nominal_scenario() if scenario is None else _validate_scenario(scenario)
    return params, gains, scenario


def _as_batch(params: RobotParams, scenario: Scenario) -> tuple[Batch, bool]:
    """(a ``Batch`` of the plants and scenarios, whether the inputs were batched): an
    unbatched side is broadcast to the other's size, unbatched inputs are a batch of 1."""
    plant_b, scen_b = jnp.ndim(params.m) > 0, jnp.ndim(scenario.tau_max) > 1
    if plant_b and scen_b and params.m.shape[0] != scenario.tau_max.shape[0]:
        raise ValueError("batched params and scenarios must have the same batch size")
    n = params.m.shape[0] if plant_b else scenario.tau_max.shape[0] if scen_b else 1

    def widen(tree, batched):
        if batched:
            return tree
        return jax.tree_util.tree_map(lambda x: np.broadcast_to(x, (n,) + np.shape(x)), tree)

    return Batch(widen(params, plant_b), widen(scenario, scen_b)), plant_b or scen_b


def _nominal_for(params, nominal):
    """simulate's nominal model: given, else the true plant (unbatched), as the CLI's
    --nominal defaults to --robot."""
    if nominal is not None or not isinstance(params, RobotParams):
        return nominal  # (a wrong type is refused by _models, naming it)
    if jnp.ndim(params.m) > 0:
        raise ValueError("simulate: batched params need nominal= (the controller's model)")
    return params


def simulate(
    path: Path | str = "circle",
    controller="smctd",
    gains=None,
    scenario: Scenario | None = None,
    *,
    params: RobotParams | None = None,
    nominal: RobotParams | None = None,
    td: float = 0.1,
    t_final: float | None = None,
    substeps: int = 10,
    sat: str = "hard",
    alloc: str = "weighted",
    save: bool = True,
    q0=None,
    eta0=None,
    div_bound: float = 1.0,
    metrics_from: float = 0.0,
    literal: bool = False,
    ref: Reference | None = None,
    support=None,
    motor=None,
) -> SimResult:
    """Run the closed loop: the convenience entry point (other arguments: ``Problem.build``,
    ``support`` and ``motor`` included: tip-over, traction and the motor line).
    Over 60 lines: ``Problem.build``'s keyword arguments, passed through.

    Args:
      gains (NamedTuple | None): the controller's gains (default: its declared ones), or
        a batch of G sets.
      scenario: a ``Scenario`` or a batch (leading axis S); default: the ideal plant.
      params: the true plant (default Drishti); may be batched along the scenario axis.
      nominal: the controller's model (default: ``params`` when unbatched, as the CLI's
        --nominal defaults to --robot; required with batched params).
      sat: default 'hard', the paper's saturation and every CLI command's.

    Returns a ``SimResult`` whose leaves have leading axes (G, S) as batched; metrics
    also carry the Table I/II percentages."""
    problem = build(
        path,
        controller,
        td=td,
        t_final=t_final,
        substeps=substeps,
        sat=sat,
        alloc=alloc,
        nominal=_nominal_for(params, nominal),
        div_bound=div_bound,
        metrics_from=metrics_from,
        save=save,
        q0=q0,
        eta0=eta0,
        literal=literal,
        ref=ref,
        support=support,
        motor=motor,
    )
    params, gains, scenario = _models(problem.spec.controller, params, gains, scenario)
    check_delay(scenario.actuator, problem.spec.td)
    batch, batched = _as_batch(params, scenario)
    res = _run(problem.for_batch(batch), gains, jax.device_put(batch))
    if not batched:
        axis = 1 if _gains_batched(gains) else 0
        res = jax.tree_util.tree_map(lambda x: jnp.squeeze(x, axis), res)
    return res._replace(metrics=with_percent(res.metrics, problem.size_m))
