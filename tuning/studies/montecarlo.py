"""Monte-Carlo payload studies: many seeded scenarios, one set of gains, in bounded memory.

Scenario i is drawn from fold_in(key(seed), i) (``scenarios.sample_indexed``), so the
study is a deterministic function of (distribution, seed, i): chunking, the number of
devices and interruption/resume cannot change any scenario's result.

Per chunk, one compiled function samples the chunk's scenarios from their indices, runs
the closed loop with the metrics reduced inside the scan (no trajectories) and returns
per-scenario metrics. The chunk's scenario axis is sharded over all ``jax.devices()``
(a 1-D ``Mesh`` with axis 's'); with several processes (``jax.distributed.initialize``)
the mesh spans every host's devices, each process feeds its own shards and process 0
writes the files. Finished chunks go to ``DIR/chunks/chunk_NNNNNN.npz`` (atomic write then
rename, no pickle), so a killed study resumes where it stopped.
"""
from __future__ import annotations

import dataclasses
import functools
import io as _io
import json
import math
import os
import sys
import time
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

import wmr_jax
from wmr_jax import io as wio
from wmr_jax.controllers.base import Gains

from . import scenarios as TS

METRIC_KEYS = ("avg_path_err_mm", "max_path_err_mm", "rms_path_err_mm", "avg_x_err_mm",
               "max_x_err_mm", "avg_y_err_mm", "max_y_err_mm", "torque_tv", "control_energy")
STAT_KEYS = ("avg_path_err_mm", "max_path_err_mm")
SENS_PARAMS = ("payload_mass_kg", "payload_px_m", "payload_py_m", "wheel_radius_m")
FORMAT = 1  # version of the chunk/summary layout


@dataclasses.dataclass(frozen=True)
class Study:
    """Everything that determines a study's results (written to DIR/study.json)."""

    path: str = "circle"
    gains: tuple = ()              # ((name, (5 floats)), ...) from gains_tuple()
    n: int = 1000
    chunk: int = 4096
    seed: int = 0
    controller: str = "smctd"
    sat: str = "hard"               # evaluation uses the paper's hard sat (as wmr simulate)
    td: float = 0.1
    t_final: float | None = None   # None: the path's own duration
    substeps: int = 10
    dist: TS.Distribution = TS.Distribution()
    dtype: str = "float32"

    def __post_init__(self):
        for name in ("n", "chunk", "seed", "substeps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                raise ValueError(f"{name} must be an integer, got {v!r}")
        if self.n < 1:
            raise ValueError(f"--n must be >= 1, got {self.n}")
        if self.chunk < 1:
            raise ValueError(f"--chunk must be >= 1, got {self.chunk}")
        if self.substeps < 1:
            raise ValueError(f"--substeps must be >= 1, got {self.substeps}")
        if not (math.isfinite(self.td) and self.td > 0):
            raise ValueError(f"--td must be positive, got {self.td}")
        if self.t_final is not None and not (math.isfinite(self.t_final) and self.t_final >= self.td):
            raise ValueError(f"--t-final must be at least --td ({self.td}), got {self.t_final}")
        if self.dtype not in ("float32", "float64"):
            raise ValueError(f"dtype must be float32 or float64, got {self.dtype!r}")
        wmr_jax.paths.get(self.path)  # names the path when unknown
        wmr_jax.controllers.make(self.controller, wmr_jax.RobotParams.drishti(), self.td, sat=self.sat)

    @property
    def horizon(self) -> float:
        return wmr_jax.paths.get(self.path).t_final if self.t_final is None else self.t_final

    def config(self) -> dict:
        d = dataclasses.asdict(self)
        d["gains"] = {k: list(v) for k, v in self.gains}
        d["dist"] = dataclasses.asdict(self.dist)
        d["t_final"] = self.horizon
        d["format"] = FORMAT
        return json.loads(json.dumps(wio._jsonable(d)))


def gains_tuple(g: Gains) -> tuple:
    return tuple((k, tuple(float(x) for x in np.asarray(getattr(g, k)).reshape(-1))) for k in Gains._fields)


def _gains(study: Study) -> Gains:
    return wmr_jax.gains(**{k: list(v) for k, v in study.gains}) if study.gains else wmr_jax.gains()


# ---------------------------------------------------------------------------- compiled
def mesh_for(devices=None) -> Mesh:
    """A 1-D mesh over ``devices`` (default: all devices of all processes)."""
    devices = jax.devices() if devices is None else list(devices)
    return Mesh(np.array(devices), ("s",))


class _Problem:
    """The static pieces of a study: reference, nominal model, gains, spec."""

    def __init__(self, study: Study):
        self.study = study
        self.path = wmr_jax.paths.get(study.path)
        self.nominal = wmr_jax.RobotParams.drishti()
        self.ref = self.path.sample(self.nominal, study.horizon, study.td)
        self.gains = _gains(study)
        self.key = jax.random.PRNGKey(study.seed)
        self.dist = study.dist

    def spec(self, save: bool):
        s = self.study
        return wmr_jax.Spec(s.controller, s.sat, "weighted", s.td, s.substeps, save)

    def run(self, params, scen, save=False):
        """The vmapped closed loop over a batch of (params, scenario)."""
        ref, spec = self.ref, self.spec(save)
        dt = ref.t.dtype

        def one(p, sc):
            return wmr_jax.closed_loop(p, self.nominal, self.gains, sc, ref, ref.q[0],
                                       ref.qd[0, 3:5], spec, jnp.asarray(1.0, dt),
                                       jnp.asarray(0.0, dt))

        return jax.vmap(one)(params, scen)


def chunk_function(prob: _Problem, mesh: Mesh) -> Callable:
    """index (C,) int32 sharded over 's' -> dict of per-scenario arrays, sharded alike."""
    shard = NamedSharding(mesh, P("s"))

    def f(index):
        params, scen, table = TS.sample_indexed(prob.dist, prob.key, index)
        res = prob.run(params, scen)
        out = {k: res.metrics[k] for k in METRIC_KEYS}
        out.update(status=res.status, t_fail=res.t_fail, index=index)
        out.update({"param_" + k: v for k, v in table.items()})
        return out

    return jax.jit(f, in_shardings=shard, out_shardings=shard)


@functools.lru_cache(maxsize=16)
def _compiled(key_study: Study, mesh: Mesh):
    """(problem, chunk function) cached per study (less n and chunk) and mesh."""
    prob = _Problem(key_study)
    return prob, chunk_function(prob, mesh)


@functools.lru_cache(maxsize=16)
def _executable(key_study: Study, mesh: Mesh, size: int):
    """The chunk function compiled ahead of time for chunks of ``size``: (prob, exe, s)."""
    prob, fn = _compiled(key_study, mesh)
    t0 = time.perf_counter()
    exe = fn.lower(_index_array(0, size, mesh)).compile()
    return prob, exe, time.perf_counter() - t0


def _to_host(x) -> np.ndarray:
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils
        return np.asarray(multihost_utils.process_allgather(x, tiled=True))
    return np.asarray(x)


def _index_array(start: int, size: int, mesh: Mesh):
    shard = NamedSharding(mesh, P("s"))
    full = np.arange(start, start + size, dtype=np.int32)
    return jax.make_array_from_callback((size,), shard, lambda idx: full[idx])


def run_chunk(fn, start: int, size: int, mesh: Mesh) -> dict:
    out = fn(_index_array(start, size, mesh))
    return {k: _to_host(v) for k, v in out.items()}


# ------------------------------------------------------------------------------ files
def _chunk_path(out_dir: str, c: int) -> str:
    return os.path.join(out_dir, "chunks", f"chunk_{c:06d}.npz")


def save_npz(path: str, arrays: dict) -> None:
    buf = _io.BytesIO()
    np.savez(buf, **{k: np.asarray(v) for k, v in arrays.items()})
    wio.atomic_write_bytes(path, buf.getvalue())


def load_npz(path: str) -> dict:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _load_chunk(path: str, start: int, count: int):
    """A finished chunk, or None when missing or unreadable (it is then recomputed)."""
    if not os.path.exists(path):
        return None
    try:
        d = load_npz(path)
    except (OSError, ValueError, EOFError):
        return None
    idx = d.get("index")
    if idx is None or idx.shape != (count,) or (count and int(idx[0]) != start):
        return None
    return d


class Progress:
    """A plain progress line on stderr (redrawn with \\r on a terminal)."""

    def __init__(self, total: int, enabled: bool = True, stream=None):
        self.total, self.done, self.enabled = total, 0, enabled
        self.stream = sys.stderr if stream is None else stream
        self.t0 = time.perf_counter()
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()

    def update(self, done: int, note: str = ""):
        self.done = done
        if not self.enabled:
            return
        frac = done / max(self.total, 1)
        el = time.perf_counter() - self.t0
        w = 30
        bar = "#" * int(round(w * frac)) + "." * (w - int(round(w * frac)))
        eta = el / frac * (1 - frac) if frac > 0 else float("nan")
        line = (f"montecarlo [{bar}] {done}/{self.total} scenarios {100 * frac:5.1f}% "
                f"{el:6.1f}s elapsed, eta {eta:6.1f}s {note}")
        self.stream.write(("\r" + line) if self.tty else (line + "\n"))
        self.stream.flush()

    def close(self):
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()


# ------------------------------------------------------------------------------ study
def run_study(study: Study, out_dir: str | None = None, *, resume: bool = False,
              progress: bool = True, mesh: Mesh | None = None, sens_n: int = 256,
              plots: bool = True, n_worst: int = 4, stop_after: int | None = None) -> dict:
    """Run (or resume) a study; returns the summary dict (also DIR/summary.json).

    ``stop_after`` (chunks computed in this call) simulates an interrupted run: the
    study stops there and returns None (used by the tests)."""
    if study.dtype != ("float64" if jax.config.jax_enable_x64 else "float32"):
        raise ValueError(f"study dtype {study.dtype} does not match JAX's x64 setting "
                         "(select it before running: wmr --dtype / JAX_ENABLE_X64)")
    if resume and out_dir is None:
        raise ValueError("--resume needs --out DIR (the study to continue)")
    mesh = mesh_for() if mesh is None else mesh
    n_dev = mesh.devices.size
    size = -(-min(study.chunk, study.n) // n_dev) * n_dev   # padded chunk, multiple of devices
    n_chunks = -(-study.n // size)
    config = study.config()
    writer = jax.process_index() == 0
    if out_dir is not None:
        _prepare_dir(out_dir, config, resume, writer)

    t_start = time.perf_counter()
    prob, fn, t_compile = _executable(dataclasses.replace(study, n=1, chunk=1), mesh, size)
    bar = Progress(study.n, progress)
    t_after_compile = time.perf_counter()
    chunks, done, computed = [], 0, 0
    for c in range(n_chunks):
        start = c * size
        count = min(size, study.n - start)
        d = _load_chunk(_chunk_path(out_dir, c), start, count) if (out_dir and resume) else None
        if d is None:
            if stop_after is not None and computed >= stop_after:
                bar.close()
                return None
            full = run_chunk(fn, start, size, mesh)
            d = {k: v[:count] for k, v in full.items()}
            if out_dir is not None and writer:
                save_npz(_chunk_path(out_dir, c), d)
            computed += 1
        chunks.append(d)
        done += count
        bar.update(done, f"(chunk {c + 1}/{n_chunks})")
    bar.close()
    t_run = time.perf_counter() - t_after_compile
    t0 = time.perf_counter()
    res = {k: np.concatenate([d[k] for d in chunks]) for k in chunks[0]}
    summary = summarize(res)
    summary["sensitivity"] = sensitivity(prob, res, min(sens_n, study.n)) if sens_n > 0 else None
    summary["worst"] = worst_indices(res, n_worst).tolist()
    summary["config"] = config
    t_sens = time.perf_counter() - t0
    n_steps = prob.ref.t.shape[0] - 1
    t0 = time.perf_counter()
    if out_dir is not None and writer:
        write_outputs(out_dir, res, summary, prob, plots=plots, n_worst=n_worst)
    timing = {"wall_s": time.perf_counter() - t_start, "compile_s": t_compile,
              "chunks_s": t_run, "sensitivity_s": t_sens, "outputs_s": time.perf_counter() - t0,
              "chunks_computed": computed, "devices": n_dev, "chunk_padded": size,
              "substeps_per_s": (computed * size * n_steps * study.substeps / t_run) if computed else None}
    if out_dir is not None and writer:
        wio.write_json(os.path.join(out_dir, "timing.json"), timing)
    summary = dict(summary)
    summary["timing"] = timing
    return summary


def _prepare_dir(out_dir: str, config: dict, resume: bool, writer: bool) -> None:
    study_file = os.path.join(out_dir, "study.json")
    has_chunks = os.path.isdir(os.path.join(out_dir, "chunks")) and any(
        f.endswith(".npz") for f in os.listdir(os.path.join(out_dir, "chunks")))
    if os.path.exists(study_file):
        old = wio.read_json(study_file, "study file")
        if resume and old != config:
            diff = sorted(k for k in set(old) | set(config) if old.get(k) != config.get(k))
            raise ValueError(f"--resume: {out_dir!r} holds a different study "
                             f"(differs in {', '.join(diff)})")
        if not resume and has_chunks:
            raise ValueError(f"{out_dir!r} already holds a study; pass --resume to continue it "
                             "or choose another --out")
    elif has_chunks:
        raise ValueError(f"{out_dir!r} holds chunk files but no study.json; choose another --out")
    if writer:
        os.makedirs(os.path.join(out_dir, "chunks"), exist_ok=True)
        wio.write_json(study_file, config)


# --------------------------------------------------------------------------- analysis
def _stats(v: np.ndarray) -> dict:
    if v.size == 0:
        nan = float("nan")
        return dict(mean=nan, median=nan, p95=nan, p99=nan, max=nan)
    v = v.astype(np.float64)
    return dict(mean=float(np.mean(v)), median=float(np.median(v)),
                p95=float(np.percentile(v, 95)), p99=float(np.percentile(v, 99)),
                max=float(np.max(v)))


def summarize(res: dict) -> dict:
    """mean/median/p95/p99/max of avg and max path error over the non-diverged scenarios;
    diverged scenarios are excluded from the statistics and counted."""
    ok = res["status"] == wmr_jax.OK
    out = {"n": int(ok.size), "diverged": int(np.sum(~ok)),
           "nonfinite": int(np.sum(res["status"] == wmr_jax.NONFINITE)),
           "error_bound": int(np.sum(res["status"] == wmr_jax.ERROR_BOUND))}
    for k in STAT_KEYS:
        for s, v in _stats(res[k][ok]).items():
            out[f"{s}_{k}"] = v
    return out


def worst_indices(res: dict, k: int) -> np.ndarray:
    """Positions of the k worst scenarios: diverged first, then by max path error."""
    key = np.where(res["status"] != wmr_jax.OK, np.inf, res["max_path_err_mm"].astype(np.float64))
    order = np.lexsort((np.arange(key.size), -key))
    return order[:k]


def sensitivity(prob: _Problem, res: dict, m: int) -> dict:
    """d(mean avg path error [mm]) / d(parameter) over the first m scenarios that did not
    diverge, by forward-mode differentiation w.r.t. a common shift of every scenario's
    carried payload mass [kg], its placement px, py [m] and the true wheel radius [m]."""
    pos = np.nonzero(res["status"] == wmr_jax.OK)[0][:m]
    if pos.size == 0:
        return {"n": 0, **{k: None for k in SENS_PARAMS}}
    index = jnp.asarray(res["index"][pos])
    params, scen, _ = TS.sample_indexed(prob.dist, prob.key, index)

    def mean_err(delta):
        p, s = TS.shift(params, scen, mass=delta[0], px=delta[1], py=delta[2], r=delta[3])
        r = prob.run(p, s)
        ok = jax.lax.stop_gradient(r.status == wmr_jax.OK)
        e = jnp.where(ok, r.metrics["avg_path_err_mm"], 0.0)
        return jnp.sum(e) / jnp.maximum(jnp.sum(ok), 1)

    dt = prob.ref.t.dtype
    g = jax.jit(jax.jacfwd(mean_err))(jnp.zeros(4, dt))
    out = {"n": int(pos.size), "units": "mm per unit of the parameter"}
    out.update({k: float(v) for k, v in zip(SENS_PARAMS, np.asarray(g))})
    return out


# ----------------------------------------------------------------------------- outputs
def write_outputs(out_dir: str, res: dict, summary: dict, prob: _Problem, *, plots=True,
                  n_worst=4) -> None:
    save_npz(os.path.join(out_dir, "scenarios.npz"), res)
    write_csv(os.path.join(out_dir, "scenarios.csv"), res)
    wio.write_json(os.path.join(out_dir, "summary.json"), summary)
    if plots:
        write_plots(out_dir, res, prob, n_worst)


def write_csv(path: str, res: dict) -> None:
    cols = ["index", "status", "t_fail"] + list(METRIC_KEYS) + sorted(k for k in res if k.startswith("param_"))
    buf = _io.StringIO()
    buf.write(",".join(cols) + "\n")
    np.savetxt(buf, np.column_stack([res[c].astype(np.float64) for c in cols]), delimiter=",",
               fmt=["%d", "%d"] + ["%.9g"] * (len(cols) - 2))
    wio.atomic_write_bytes(path, buf.getvalue().encode())


def write_plots(out_dir: str, res: dict, prob: _Problem, n_worst: int) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = res["status"] == wmr_jax.OK
    n_div = int(np.sum(~ok))
    # 1. histogram and CDF of the errors
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for k, lab in (("avg_path_err_mm", "avg path error"), ("max_path_err_mm", "max path error")):
        v = np.sort(res[k][ok])
        if v.size:
            ax[0].hist(v, bins=min(60, max(5, v.size // 5)), alpha=0.6, label=lab)
            ax[1].plot(v, np.arange(1, v.size + 1) / v.size, label=lab)
    ax[0].set_xlabel("error [mm]"), ax[0].set_ylabel("scenarios"), ax[0].legend()
    ax[1].set_xlabel("error [mm]"), ax[1].set_ylabel("fraction of scenarios (CDF)"), ax[1].legend()
    fig.suptitle(f"{res['status'].size} scenarios, {n_div} diverged (excluded)")
    fig.tight_layout(), fig.savefig(os.path.join(out_dir, "errors.png"), dpi=110), plt.close(fig)
    # 2. error against payload mass and COM offset
    sub = np.nonzero(ok)[0]
    if sub.size > 20000:
        sub = sub[np.linspace(0, sub.size - 1, 20000).astype(int)]
    fig, ax = plt.subplots(1, 3, figsize=(13, 4), sharey=True)
    for a, k, lab in zip(ax, ("param_payload_mass", "param_payload_px", "param_payload_py"),
                         ("payload mass [kg]", "payload x offset (ahead of axle) [m]",
                          "payload y offset (left) [m]")):
        a.scatter(res[k][sub], res["avg_path_err_mm"][sub], s=4, alpha=0.5)
        a.set_xlabel(lab)
    ax[0].set_ylabel("avg path error [mm]")
    fig.tight_layout(), fig.savefig(os.path.join(out_dir, "error_vs_payload.png"), dpi=110), plt.close(fig)
    # 3. the worst scenarios' paths, re-simulated with the trajectory kept
    worst = worst_indices(res, n_worst)
    if worst.size:
        params, scen, _ = TS.sample_indexed(prob.dist, prob.key, jnp.asarray(res["index"][worst]))
        r = jax.jit(lambda p, s: prob.run(p, s, save=True))(params, scen)
        fig, ax = plt.subplots(figsize=(6, 6))
        ax.plot(np.asarray(prob.ref.q[:, 0]), np.asarray(prob.ref.q[:, 1]), "k--", lw=1.5, label="reference")
        for j, w in enumerate(worst):
            q = np.asarray(r.q[j])
            tag = wmr_jax.STATUS_NAMES[int(res["status"][w])]
            ax.plot(q[:, 0], q[:, 1], lw=1, label=f"#{int(res['index'][w])}: max "
                    f"{float(res['max_path_err_mm'][w]):.0f} mm ({tag})")
        ax.set_xlabel("x [m]"), ax.set_ylabel("y [m]"), ax.set_aspect("equal"), ax.legend(fontsize=7)
        ax.set_title("worst scenarios")
        fig.tight_layout(), fig.savefig(os.path.join(out_dir, "worst_paths.png"), dpi=110), plt.close(fig)
