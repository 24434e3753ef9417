"""Monte-Carlo payload studies: many seeded scenarios, one set of gains, in bounded memory.

Scenario i is drawn from fold_in(key(seed), i) (``wmr_jax.model.distributions.sample``), so the
study is a deterministic function of (distribution, seed, i).

Exactness. The closed loop runs in blocks of ``block`` scenarios (one vmapped program of
fixed width, mapped over the blocks of a chunk), so every scenario is computed by the same
compiled program whatever the chunk size or an interruption and resume: per-scenario
results are bit-identical across those at the same block and device count (tested).
Another device count partitions the program differently and may change the last bits
(16 of 4096 scenarios, up to 3.1e-6 relative in float32, 1 vs 2 devices: measured in
docs/distributed.md); so may another ``block`` (float32 round-off amplified by the
switching law: ~1e-3 relative at worst on 5 s runs).

Per chunk, one compiled function samples the chunk's scenarios from their indices, runs
the closed loop with the metrics reduced inside the scan (no trajectories) and returns
per-scenario metrics. The chunk's blocks are sharded over all ``jax.devices()`` (a 1-D
``Mesh`` with axis 's'). Finished chunks go to ``DIR/chunks/chunk_NNNNNN.npz`` (atomic
write then rename, no pickle), each carrying the study's identity (a hash of its
configuration), checked on load; the directory is locked while the study runs.
"""

from __future__ import annotations

import dataclasses
import os
import time

import jax
import numpy as np
from jax.sharding import Mesh

import wmr_jax
from wmr_jax._util import clean_floats
from wmr_jax.controllers.base import Gains
from wmr_jax.model import distributions as _dists

from ..store import distributed as _dist
from ..store import memory as _memory
from ..store.files import save_npz, write_json
from ..store.progress import Progress
from ..store.rundir import RunDir
from . import mc_chunks as _chunks
from . import mc_outputs as _out
from .mc_outputs import METRIC_KEYS, SENS_PARAMS  # noqa: F401 (re-exported)
from .mc_program import (  # noqa: F401 (re-exported)
    StudyProblem,
    chunk_size,
    compile_chunk,
    index_array,
    mesh_for,
    run_chunk,
    study_gains,
)

FORMAT = 3  # version of the chunk/summary layout (3: tip-over and traction in the loop)
BYTES_PER_SCENARIO = 8 * (len(METRIC_KEYS) + 16)  # host memory of one scenario's results


def _int(name, v, lo):
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
        raise ValueError(f"Study.{name} must be an integer >= {lo}, got {v!r}")


@dataclasses.dataclass(frozen=True)
class Study:
    """Everything that determines a study's results (written to DIR/run.json)."""

    path: str = "circle"  # a built-in path name or a CSV file (t, x, y)
    smooth: float | None = None  # a CSV path's position noise [m] (paths.from_csv's smooth)
    gains: tuple = ()  # ((name, (5 floats)), ...) from gains_tuple()
    n: int = 1000
    chunk: int = 4096
    block: int = 256  # scenarios per vectorised program (see module doc)
    seed: int = 0
    controller: str = "smctd"
    sat: str = "hard"  # evaluation uses the paper's hard sat (as wmr simulate)
    td: float = 0.1
    t_final: float | None = None  # None: the path's own duration
    substeps: int = 10
    dist: _dists.Distribution = _dists.Distribution()
    dtype: str = "float32"
    robot: tuple = ()  # ((field, value), ...) of the true robot; () = Drishti
    nominal: tuple = ()  # the controller's model; () = the robot
    support: tuple | None = ()  # the robot's supports as support_tuple() records them; ()
    # = Drishti's when robot is () (none otherwise); None: tip-over and traction unchecked
    motor: tuple | None = None  # (stall torque [N m], no-load speed [rad/s]) at the wheel

    def __post_init__(self):
        _int("n", self.n, 1)
        _int("chunk", self.chunk, 1)
        _int("block", self.block, 1)
        _int("seed", self.seed, 0)
        _int("substeps", self.substeps, 1)
        if self.seed > 2**32 - 1:
            raise ValueError(
                f"Study.seed must be below 2**32 (PRNGKey keeps 32 bits without "
                f"x64), got {self.seed}"
            )
        _dists.check_index_range(0, self.n)
        if self.dtype not in ("float32", "float64"):
            raise ValueError(f"Study.dtype must be float32 or float64, got {self.dtype!r}")
        self.problem()  # validates path, controller, td, t_final, substeps, sat
        _dists.check_delay(self.dist, self.td, "the distribution's delay")

    def robots(self) -> tuple[wmr_jax.RobotParams, wmr_jax.RobotParams]:
        """(true robot, nominal model)."""
        robot = (
            wmr_jax.RobotParams(**dict(self.robot)) if self.robot else wmr_jax.RobotParams.drishti()
        )
        nominal = wmr_jax.RobotParams(**dict(self.nominal)) if self.nominal else robot
        return robot, nominal

    def path_obj(self) -> wmr_jax.Path:
        if self.path.lower().endswith(".csv"):
            return wmr_jax.paths.from_csv(self.path, params=self.robots()[1], smooth=self.smooth)
        if self.smooth is not None:
            raise ValueError(f"smooth applies to a recorded path (a CSV file), not {self.path}")
        return wmr_jax.paths.get(self.path)

    def problem(self) -> wmr_jax.Problem:
        return wmr_jax.Problem.build(
            self.path_obj(),
            self.controller,
            td=self.td,
            t_final=self.t_final,
            substeps=self.substeps,
            sat=self.sat,
            nominal=self.robots()[1],
            support=self.support_model(),
            motor=self.motor,
        )

    def support_model(self):
        """The loop's support model (``Problem.support``) of ``support`` (None: none)."""
        if self.support is None or (self.support == () and self.robot):
            return None
        from wmr_jax.model import robot as _robot

        if self.support == ():
            return _robot.support_model(None)
        kw = dict(self.support)
        r = _robot.Robot(self.robots()[0], casters=kw["casters"], com_z=kw["com_z"], mu=kw["mu"])
        return _robot.support_model(r)

    @property
    def horizon(self) -> float:
        return self.path_obj().t_final if self.t_final is None else self.t_final

    def config(self) -> dict:
        d = dataclasses.asdict(self)
        d["gains"] = {k: list(v) for k, v in self.gains}
        d["dist"] = dataclasses.asdict(self.dist)
        d["robot"], d["nominal"] = dict(self.robot), dict(self.nominal)
        d["support"] = None if self.support is None else dict(self.support)
        d["t_final"] = self.horizon
        d["format"] = FORMAT
        if self.smooth is None:  # run.json as before smoothing existed (resumable)
            del d["smooth"]
        return d


def robot_tuple(p: wmr_jax.RobotParams | None) -> tuple:
    """A hashable record of a robot for ``Study.robot`` / ``Study.nominal``."""
    return () if p is None else tuple(sorted(p.to_dict().items()))


def support_tuple(robot) -> tuple | None:
    """A hashable record of a ``Robot``'s supports for ``Study.support`` (None: the robot
    states no casters; a robot of None: Drishti's, ())."""
    if robot is None:
        return ()
    if not robot.casters:
        return None
    casters = tuple(tuple(float(v) for v in p) for p in robot.casters)
    return (("casters", casters), ("com_z", robot.com_z), ("mu", float(robot.mu)))


def gains_tuple(g: Gains) -> tuple:
    """The gains as a hashable record: float32 values as the shortest decimal that reads
    back to them (a gains file's 2.0000002 stays 2.0000002, not 2.000000238418579)."""
    return tuple((k, tuple(clean_floats(np.asarray(getattr(g, k)).reshape(-1)))) for k in g._fields)


# ------------------------------------------------------------------------------ files
def estimate(study: Study, n_dev: int = 1, rate: float = 4e6, sens_n: int = 0) -> dict:
    """Memory [bytes] the study allocates (``tuning.store.memory.run_terms``: its results
    on the host and of one padded chunk, one vectorised block per device, the sensitivity
    gradient) and a rough time [s] at ``rate`` RK4 substeps/s per device (this 2-core
    machine does 4-7 M/s in float32); the padded chunk is what is computed."""
    size = chunk_size(study, n_dev)
    steps = int(round(study.horizon / study.td))
    terms = _memory.run_terms(
        block=study.block * n_dev,
        batch=study.block * n_dev,
        grad_batch=min(sens_n, study.n),
        steps=steps,
        itemsize=8 if study.dtype == "float64" else 4,
        results=study.n + size,
        result_bytes=BYTES_PER_SCENARIO,
    )
    work = float(max(study.n, size)) * steps * study.substeps
    return {"bytes": sum(terms.values()), "terms": terms, "seconds": work / (rate * n_dev)}


def check_feasible(study: Study, n_dev: int, sens_n: int = 0) -> dict:
    """Refuse a study that cannot fit in the memory this process may use (the cgroup
    limit or the physical memory), naming --n or --block."""
    est = estimate(study, n_dev, sens_n=sens_n)
    flags = {"results": "--n", "block": "--block", "draws": "--block", "gradient": "--sens-n"}
    if chunk_size(study, n_dev) > study.n:  # the padded chunk is the block's doing
        flags["results"] = "--block"
    values = {"--n": study.n, "--block": study.block, "--sens-n": sens_n}
    _memory.check(est["terms"], flags, values)
    return est


# ------------------------------------------------------------------------------ study
def run_study(
    study: Study,
    out_dir: str | None = None,
    *,
    resume: bool = False,
    force: bool = False,
    force_flag: str | None = "--force",
    progress: bool = True,
    mesh: Mesh | None = None,
    sens_n: int = 256,
    plots: bool = True,
    n_worst: int = 4,
    stop_after: int | None = None,
) -> dict | None:
    """Run (or resume) a study; returns the summary dict (also DIR/summary.json).

    ``force`` replaces an earlier study in ``out_dir`` (only the files the project wrote;
    ``force_flag`` names the flag that sets it, None: none). ``stop_after`` (chunks computed
    in this call) simulates an interrupted run: the
    study stops there and returns None (used by the tests)."""
    if study.dtype != ("float64" if jax.config.jax_enable_x64 else "float32"):
        raise ValueError(
            f"study dtype {study.dtype} does not match JAX's x64 setting "
            "(select it before running: wmr --dtype / JAX_ENABLE_X64)"
        )
    if resume and out_dir is None:
        raise ValueError("resume needs an output directory (the study to continue)")
    mesh = mesh_for() if mesh is None else mesh
    est = check_feasible(study, mesh.devices.size, sens_n)
    writer = jax.process_index() == 0
    if out_dir is None:
        return _run(study, None, None, mesh, progress, sens_n, plots, n_worst, stop_after, est)
    with _dist.run_dir(
        lambda: RunDir(
            out_dir,
            "montecarlo",
            study.config(),
            resume=resume,
            force=force,
            writer=writer,
            force_flag=force_flag,
        )
    ) as rd:
        return _run(study, rd, resume, mesh, progress, sens_n, plots, n_worst, stop_after, est)


def _run(study, rd, resume, mesh, progress, sens_n, plots, n_worst, stop_after, est):
    n_dev = mesh.devices.size
    size = chunk_size(study, n_dev)
    writer = jax.process_index() == 0
    t_start = time.perf_counter()
    bar = Progress(study.n, "montecarlo", progress)
    bar.phase(
        f"compiling the chunk function ({size} scenarios; estimated run "
        f"{est['seconds']:.0f} s after compiling) ..."
    )
    prob, fn, t_compile = compile_chunk(study, mesh, size)
    _dist.barrier("chunk function compiled")  # chunks_s times the same work on every process
    t_after_compile, cpu_after_compile = time.perf_counter(), time.process_time()
    done = _chunks_of(study, rd, resume, fn, size, mesh, bar, stop_after)
    if done is None:
        return None
    chunks, computed = done
    t_run = time.perf_counter() - t_after_compile
    cpu_run = time.process_time() - cpu_after_compile  # this process's threads, all cores
    t0 = time.perf_counter()
    res = {k: np.concatenate([d[k] for d in chunks]) for k in chunks[0]}
    summary = _out.summarize(res)
    if sens_n > 0:
        per = t_run / max(computed * size, 1)  # s per scenario of the chunks just run
        bar.phase(
            f"sensitivity gradient over {min(sens_n, study.n)} scenarios (optional: --sens-n 0 "
            f"skips it; its own compilation, then a gradient pass: a forward pass of these "
            f"scenarios took {per * min(sens_n, study.n):.1f} s) ..."
        )
    summary["sensitivity"] = (
        _out.sensitivity(prob, res, min(sens_n, study.n)) if sens_n > 0 else None
    )
    summary["worst"] = _out.worst_indices(res, n_worst).tolist()
    summary["config"] = study.config()
    t_sens = time.perf_counter() - t0
    t0 = time.perf_counter()
    if rd is not None and writer:
        bar.phase(f"writing summary.json, the CSV{' and the plots' if plots else ''} ...")
        _out.write_outputs(rd.path, res, summary, prob, plots=plots, n_worst=n_worst)
    timing = {
        "wall_s": time.perf_counter() - t_start,
        "compile_s": t_compile,
        "chunks_s": t_run,
        "chunks_cpu_s": cpu_run,
        "sensitivity_s": t_sens,
        "outputs_s": time.perf_counter() - t0,
        "chunks_computed": computed,
        "devices": n_dev,
        "chunk_padded": size,
        "substeps_per_s": (computed * size * prob.problem.n_steps * study.substeps / t_run)
        if computed
        else None,
    }
    if rd is not None and writer:
        write_json(os.path.join(rd.path, "timing.json"), timing)
    # per_scenario: the arrays behind the summary (not written: the chunks hold them)
    return dict(summary, timing=timing, per_scenario=res)


def _chunks_of(study, rd, resume, fn, size, mesh, bar, stop_after):
    """(every chunk's results, how many were computed rather than read back), or None
    once ``stop_after`` chunks were computed; process 0 writes each computed chunk."""
    n_chunks = -(-study.n // size)
    chunks, done, computed = [], 0, 0
    for c in range(n_chunks):
        start = c * size
        count = min(size, study.n - start)
        d = None
        if rd is not None and resume:
            d = _chunks.load_shared(_chunks.chunk_path(rd.path, c), start, count, rd.identity)
        if d is None:
            if stop_after is not None and computed >= stop_after:
                bar.close()
                return None
            full = run_chunk(fn, start, size, study.block, mesh)
            d = {k: v[:count] for k, v in full.items()}
            if rd is not None and jax.process_index() == 0:
                d_id = dict(d, identity=np.array(rd.identity))
                save_npz(_chunks.chunk_path(rd.path, c), d_id)
            computed += 1
        chunks.append(d)
        done += count
        bar.bar(done, f"scenarios (chunk {c + 1}/{n_chunks})")
    bar.close()
    return chunks, computed
