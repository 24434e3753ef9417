"""A ``Problem``: everything about a closed-loop study that is not tuned or sampled.

A ``Problem`` fixes the path (sampled on the control grid), the controller and its static
options (``Spec``), the controller's nominal model and the initial state; a ``Batch`` holds
the true plants and scenarios (leading axis S). ``simulate_batch`` is the one batched closed loop
every study and tuner uses (traceable: jit, vmap and differentiate it); ``evaluate`` runs
it on the host in fixed-size chunks and returns per-scenario numpy metrics.

``Problem`` is a pytree whose static fields (``spec``, ``size_m``, ``path_name``) are part
of the compilation key, so a plain ``jax.jit`` caches correctly across problems.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import controllers as _ctrl
from ._util import check_number, check_positive_int, check_time_step, is_concrete
from .controllers.base import Gains
from .loop import SimResult, Spec, check_slots, closed_loop
from .params import RobotParams
from .paths import Path, Reference
from .paths import get as _get_path
from .scenario import Scenario, active_slots
from .traces import reusable

MAX_STEPS = 10_000_000  # control steps of one run (t_final / td)
STORE_BYTES = 256 * 2**20  # reverse mode stores the steps below this (Problem.for_batch)
TRAJ_BYTES = 64 * 2**20  # evaluate's chunks keep their trajectories below this (evaluate)


def check_horizon(td: float, t_final: float) -> int:
    """The number of control steps of a run; refuses t_final < td and absurd horizons."""
    if t_final < td:
        raise ValueError(f"t_final ({t_final}) must be at least td ({td})")
    ratio = t_final / td  # inf for t_final = 1e308 (int() would raise OverflowError)
    n = int(round(ratio)) if ratio <= MAX_STEPS else ratio
    if n > MAX_STEPS:
        raise ValueError(
            f"t_final / td = {t_final:g} / {td:g} = {n:.3g} control steps exceeds "
            f"the limit of {MAX_STEPS:,} per run"
        )
    return n


@dataclasses.dataclass(frozen=True)
class Problem:
    """What is simulated: reference, controller spec, nominal model, initial state."""

    ref: Reference  # the reference sampled at the controller instants
    nominal: RobotParams  # the controller's model
    q0: jax.Array  # (5,) initial configuration
    eta0: jax.Array  # (2,) initial wheel rates
    div_bound: jax.Array  # [m] a run whose path error exceeds this has diverged
    metrics_from: jax.Array  # [s] metrics count samples from this time on
    spec: Spec = Spec()  # static: controller, sat, alloc, td, substeps, save
    size_m: float = 1.0  # static: the path's size (Table II percentages)
    path_name: str = ""  # static: for reports

    @property
    def t_final(self) -> float:
        return float(np.asarray(self.ref.t)[-1])

    @property
    def n_steps(self) -> int:
        return int(self.ref.t.shape[0]) - 1

    def with_spec(self, **fields) -> "Problem":
        """The same problem with some ``Spec`` fields replaced (e.g. sat='hard')."""
        return dataclasses.replace(self, spec=self.spec._replace(**fields))

    def for_batch(self, batch: "Batch", *, actuator: bool | None = None) -> "Problem":
        """The problem with the model flags (sensor noise, actuator) decided from a concrete
        batch: the fastest compiled path that still simulates every effect it holds; and
        ``spec.remat`` off when reverse mode can store the batch's steps in
        ``STORE_BYTES`` (gradients ~20 % faster, one trace less: a tuning batch of 16
        scenarios and 2,510 substeps needs ~28 MiB).

        ``actuator=True`` keeps the actuator path even for a batch without delay or lag,
        so that batches with and without share one compiled program (its results at zero
        delay and lag equal the plain path's to round-off: tests/test_actuator.py).

        ``spec.slots`` becomes the payload, slip and skid slots the batch uses
        (``Spec.slots``), at least those ``spec.slots`` already holds: a problem made
        with ``with_slots(*batches)`` keeps one compiled program for all of them."""
        s = Spec.for_scenario(batch.scenario)
        if actuator is not None and not actuator and s.actuator:
            raise ValueError("actuator=False but the batch has an actuator delay or lag")
        act = s.actuator if actuator is None else bool(actuator)
        n = self.ref.t.shape[0] - 1
        itemsize = jnp.dtype(self.ref.t.dtype).itemsize
        stored = batch.n * n * self.spec.substeps * 256 * itemsize  # ~0.7 KB measured, f32
        slots = _cover(self.spec.slots, s.slots)
        return self.with_spec(noise=s.noise, actuator=act, remat=stored > STORE_BYTES, slots=slots)

    def with_slots(self, *batches: "Batch") -> "Problem":
        """The problem with ``spec.slots`` covering every batch given (and what it already
        holds): ``for_batch`` and ``evaluate`` then compile one program for all of them,
        e.g. a tuner's training, held-out and test batches."""
        return self.with_spec(
            slots=_cover(self.spec.slots, active_slots(*(b.scenario for b in batches)))
        )


def _cover(have, need) -> tuple:
    """The slots ``need`` asks for, and at least those ``have`` holds (None: nothing)."""
    if have is None:
        return need
    return tuple(max(x, y) for x, y in zip(check_slots(have), need, strict=True))


jax.tree_util.register_dataclass(
    Problem,
    data_fields=["ref", "nominal", "q0", "eta0", "div_bound", "metrics_from"],
    meta_fields=["spec", "size_m", "path_name"],
)


def build(
    path: Path | str = "circle",
    controller: str = "smctd",
    *,
    td: float = 0.1,
    t_final: float | None = None,
    substeps: int = 10,
    sat: str = "smooth",
    alloc: str = "weighted",
    nominal: RobotParams | None = None,
    div_bound: float = 1.0,
    metrics_from: float = 0.0,
) -> Problem:
    """A ``Problem`` for a path (a ``Path`` or a built-in name) and a controller name.

    Eager checks; ValueError names the argument. ``t_final`` defaults to the path's."""
    p = _get_path(path) if isinstance(path, str) else path
    if not isinstance(p, Path):
        raise ValueError(f"path must be a wmr_jax.Path or a path name, got {type(path).__name__}")
    td = check_time_step("td", td)
    substeps = check_positive_int("substeps", substeps)
    t_final = p.t_final if t_final is None else check_time_step("t_final", t_final)
    check_horizon(td, t_final)
    div_bound = check_time_step("div_bound", div_bound)
    check_number("metrics_from", metrics_from, noun="number of seconds")
    if nominal is not None and not isinstance(nominal, RobotParams):
        raise ValueError(f"nominal must be a wmr_jax.RobotParams, got {type(nominal).__name__}")
    nominal = RobotParams.drishti() if nominal is None else nominal.validate()
    _ctrl.make(controller, nominal, td, sat=sat, alloc=alloc)  # eager name checks
    ref = p.sample(nominal, t_final, td)
    dt = ref.t.dtype
    spec = Spec(controller, sat, alloc, float(td), int(substeps), False)
    q, qd = np.asarray(ref.q), np.asarray(ref.qd)  # host slices: no eager programs
    return Problem(
        ref,
        nominal,
        jnp.asarray(q[0]),
        jnp.asarray(qd[0, 3:5]),
        jnp.asarray(div_bound, dt),
        jnp.asarray(float(metrics_from), dt),
        spec,
        float(p.size_m),
        p.name,
    )


class Batch(NamedTuple):
    """True plants and scenarios with a leading scenario axis S."""

    params: RobotParams
    scenario: Scenario

    @property
    def n(self) -> int:
        return int(self.scenario.tau_max.shape[0])

    def take(self, idx) -> "Batch":
        """The scenarios ``idx`` (an index array) of the batch. Concrete (the usual case:
        evaluation chunks, batch splits) it is a gather on the host and one transfer, so
        nothing is compiled for each new batch size (an eager jnp gather compiles a
        program per leaf shape, ~30 ms each); traced, a jnp gather."""
        if not all(map(is_concrete, jax.tree_util.tree_leaves((self, idx)))):
            return jax.tree_util.tree_map(lambda x: x[jnp.asarray(idx)], self)
        idx = np.asarray(idx)
        return jax.device_put(jax.tree_util.tree_map(lambda x: np.asarray(x)[idx], self))


def simulate_batch(problem: Problem, gains: Gains, batch: Batch) -> SimResult:
    """The closed loop of one set of gains over every scenario of ``batch`` (traceable).

    Leaves of the result have a leading axis S; trajectories are kept when
    ``problem.spec.save`` is True."""

    def one(plant, scen):
        return closed_loop(
            plant,
            problem.nominal,
            gains,
            scen,
            problem.ref,
            q0=problem.q0,
            eta0=problem.eta0,
            spec=problem.spec,
            div_bound=problem.div_bound,
            metrics_from=problem.metrics_from,
        )

    return jax.vmap(one)(batch.params, batch.scenario)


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


def _evaluate_chunk(problem: Problem, gains: Gains, batch: Batch):
    return simulate_batch(problem, gains, batch)


_evaluate_chunk = reusable(_evaluate_chunk)  # jax.jit, its trace kept across runs


def evaluate(
    problem: Problem,
    gains: Gains,
    batch: Batch,
    *,
    chunk: int | None = None,
    actuator: bool | None = None,
    keep=(),
):
    """Per-scenario metrics (dict of numpy (S,)) and status (numpy (S,)) of one set of gains;
    with ``keep`` (scenario indices), also {i: the unbatched ``SimResult`` of scenario i,
    its trajectory included}, as a third value.

    Runs in chunks of ``chunk`` scenarios (the last one padded by repetition), so one
    compiled function serves every batch size. Default chunk: 16 per device, the chunk
    spread over this process's devices (``spread``). A chunk computes its trajectories
    when they take at most ``TRAJ_BYTES`` (the metrics are bitwise the same, the run time
    0-4 % longer: docs/performance.md, 6.), so the runs ``keep`` asks for come out of the
    same program; only those are kept. Above that, the metrics-only program runs and the
    kept scenarios are run again with their trajectories. ``actuator``: as in
    ``Problem.for_batch`` (True: one program for batches with and without actuator delay,
    e.g. the points of a stress grid)."""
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
        res = _evaluate_chunk(problem, gains, spread(batch.take(idx)))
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
        one = _evaluate_chunk(p, gains, batch.take(np.asarray(keep)))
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
