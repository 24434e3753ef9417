"""The compiled program of a Monte-Carlo study (``montecarlo``): one function of the
scenario indices of a chunk, sharded over a 1-D mesh.

The gains, the problem (reference and nominal model), the key and the true robot are
arguments of the program, not constants in it: studies that differ in those only (the
default gains against tuned ones, another seed) run one compiled program, in a process
(the executables of the last ``KEEP`` configurations are kept) and through JAX's
persistent compilation cache across processes.
"""

from __future__ import annotations

import collections
import functools
import time

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

import wmr_jax
from wmr_jax.model import distributions as _dists

from .mc_outputs import METRIC_KEYS

KEEP = 4  # compiled chunk programs kept in a process (each holds JIT code mappings)


def mesh_for(devices=None) -> Mesh:
    """A 1-D mesh over ``devices`` (default: all devices of all processes)."""
    devices = jax.devices() if devices is None else list(devices)
    return Mesh(np.array(devices), ("s",))


def study_gains(study):
    """The gains of ``study`` (``Study.gains``; () = the controller's declared defaults)."""
    law = wmr_jax.controllers.get(study.controller)
    return law.gains(**{k: list(v) for k, v in study.gains})


class StudyProblem:
    """The pieces of a study: problem, gains, distribution, key and true robot."""

    def __init__(self, study):
        self.study = study
        self.problem = study.problem().with_spec(**_dists.model_flags(study.dist))
        self.ref = self.problem.ref
        self.gains = study_gains(study)
        self.key = jax.random.PRNGKey(study.seed)
        self.dist = study.dist
        self.robot = study.robots()[0]

    def sample(self, index) -> tuple:
        return _dists.sample(self.dist, self.key, index, self.robot)

    def run(self, batch: wmr_jax.Batch, save: bool = False):
        """The closed loop over a batch (traceable)."""
        return wmr_jax.simulate_batch(self.problem.with_spec(save=save), self.gains, batch)

    def args(self) -> tuple:
        """The program's arguments besides the indices: (problem, gains, key, robot)."""
        return self.problem, self.gains, self.key, self.robot


def _block(dist, problem, gains, key, robot, index) -> dict:
    """One vmapped block: draw the scenarios ``index`` (B,), run them, per-scenario
    metrics, status and drawn values."""
    batch, table = _dists.sample(dist, key, index, robot)
    res = wmr_jax.simulate_batch(problem, gains, batch)
    out = {k: res.metrics[k] for k in METRIC_KEYS}
    out.update(status=res.status, t_fail=res.t_fail, index=index)
    out.update({"param_" + k: v for k, v in table.items()})
    return out


@functools.lru_cache(maxsize=16)
def _program(dist, mesh: Mesh):
    """(problem, gains, key, robot, index (C/B, B) sharded over 's') -> dict of
    per-scenario arrays (C/B, B). Each device maps (lax.map) one vmapped program of B
    scenarios over its blocks (shard_map), so a scenario's result does not depend on how
    many blocks a chunk or a device holds."""
    rep, shard = NamedSharding(mesh, P()), NamedSharding(mesh, P("s"))

    def local(problem, gains, key, robot, index):
        return jax.lax.map(lambda i: _block(dist, problem, gains, key, robot, i), index)

    specs = (P(), P(), P(), P(), P("s"))
    f = jax.shard_map(local, mesh=mesh, in_specs=specs, out_specs=P("s"), check_vma=False)
    return jax.jit(f, in_shardings=(rep,) * 4 + (shard,), out_shardings=shard)


def _replicated(tree, mesh: Mesh):
    """Every leaf of ``tree`` as a global array replicated over ``mesh`` (any process
    count: each process supplies the same values)."""
    rep = NamedSharding(mesh, P())

    def put(x):
        a = np.asarray(x)
        return jax.make_array_from_callback(a.shape, rep, lambda idx: a[idx])

    return jax.tree_util.tree_map(put, tree)


def _hashable(x) -> bool:
    try:
        hash(x)
    except TypeError:  # a Distribution field holds a list
        return False
    return True


def _program_for(dist, mesh: Mesh):
    return _program(dist, mesh) if _hashable(dist) else _program.__wrapped__(dist, mesh)


_EXECUTABLES: collections.OrderedDict = collections.OrderedDict()


def _signature(prob: StudyProblem, mesh: Mesh, size: int, block: int) -> tuple:
    leaves, tree = jax.tree_util.tree_flatten(prob.args())
    avals = tuple((np.shape(x), str(jax.numpy.result_type(x))) for x in leaves)
    return (prob.dist, mesh, size, block, tree, avals, bool(jax.config.jax_enable_x64))


def compile_chunk(study, mesh: Mesh, size: int):
    """(problem, chunk function, compile seconds) for chunks of ``size`` scenarios; a
    configuration compiled before in this process (the last ``KEEP``) is not compiled
    again (0 s)."""
    prob = StudyProblem(study)
    args = _replicated(prob.args(), mesh)
    sig = _signature(prob, mesh, size, study.block) if _hashable(prob.dist) else None
    t0 = time.perf_counter()
    exe = _EXECUTABLES.pop(sig, None)
    if exe is None:
        index = index_array(0, size, study.block, mesh)
        exe = _program_for(prob.dist, mesh).lower(*args, index).compile()
    if sig is not None:
        _EXECUTABLES[sig] = exe
        while len(_EXECUTABLES) > KEEP:
            _EXECUTABLES.popitem(last=False)
    return prob, (lambda index: exe(*args, index)), time.perf_counter() - t0


def chunk_size(study, n_dev: int) -> int:
    """The padded chunk: a multiple of block x devices, at most one such unit over n."""
    unit = study.block * n_dev
    return -(-min(study.chunk, study.n) // unit) * unit


def to_host(x) -> np.ndarray:
    """A (possibly multi-process) global array as one host array."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        return np.asarray(multihost_utils.process_allgather(x, tiled=True))
    return np.asarray(x)


def index_array(start: int, size: int, block: int, mesh: Mesh):
    """Scenario indices start .. start+size-1 as (size/block, block), sharded over 's'."""
    shard = NamedSharding(mesh, P("s"))
    full = np.arange(start, start + size, dtype=np.uint32).reshape(size // block, block)
    return jax.make_array_from_callback(full.shape, shard, lambda idx: full[idx])


def run_chunk(fn, start: int, size: int, block: int, mesh: Mesh) -> dict:
    out = fn(index_array(start, size, block, mesh))
    return {k: to_host(v).reshape((size,) + np.shape(v)[2:]) for k, v in out.items()}
