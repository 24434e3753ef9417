"""``tune``: the Python entry point of gain tuning (used by ``wmr tune`` and notebooks).

Three disjoint seeded scenario batches are drawn from one distribution: the training batch
(the only one the optimiser's loss sees), the held-out batch (early stopping and choice of
the best iterate, hard saturation) and the test batch (the default-vs-tuned report, hard
saturation, used for nothing else).
"""
from __future__ import annotations

import dataclasses
import math
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import wmr_jax
from wmr_jax import Gains

from . import objective as O
from . import optimize as opt
from . import report as R
from . import scenarios as TS
from .parameterize import Bounds, Parameterization

PAYLOADS = ("paper", "experiment", "none")
PATHS = ("circle", "lawnmower", "figure8")
DEFAULT_STEPS = {"adam": 120, "lbfgs": 40, "cma": 60, "random": 60, "grid": 60}


class TuneResult(NamedTuple):
    gains: Gains              # the tuned gains (best held-out iterate)
    history: np.ndarray       # rows of optimize.HISTORY_COLUMNS
    report: dict              # what report.json holds
    default_gains: Gains
    test_default: dict        # per-scenario test metrics (numpy (S,)) with default gains
    test_tuned: dict          # ... with the tuned gains
    out: str | None = None

    @property
    def table(self) -> str:
        return R.table(self.report)


def distribution(payload: str, t_final: float) -> TS.Distribution:
    """The scenario distribution of a payload preset, unmodelled effects on.

    'paper': tuning.scenarios' default (|sin| payload of section IV plus a random payload,
    inertia change, +-3 kg step, wheel friction, slip, radius error, pose noise).
    'experiment': section V-like: 5-8 kg carried, a 2-4 kg step always, more slip and
    friction (torque limits and encoder quantisation are added in ``sample_data``).
    'none': as 'paper' without the |sin| profile."""
    if payload == "paper":
        return TS.Distribution(t_final=t_final)
    if payload == "experiment":
        return TS.Distribution(base="none", payload_mass=(5.0, 8.0), step_prob=1.0,
                               slip_prob=0.8, viscous=(0.2, 1.0), coulomb=(0.2, 1.0),
                               t_final=t_final)
    if payload == "none":
        return TS.Distribution(base="none", t_final=t_final)
    raise ValueError(f"unknown payload {payload!r}; choose from {', '.join(PAYLOADS)}")


def sample_data(payload: str, key, n: int, t_final: float, dist: TS.Distribution | None = None) -> O.Data:
    d = dist or distribution(payload, t_final)
    s = TS.sample(d, key, n)
    sc = s.scenario
    if payload == "experiment":
        from wmr_jax.disturbances import Sensing
        from wmr_jax.scenario import DRISHTI_TAU_MAX

        sn = Sensing.drishti()
        dt = sc.tau_max.dtype
        sc = sc._replace(tau_max=jnp.full((n, 2), DRISHTI_TAU_MAX, dt),
                         sensing=sc.sensing._replace(
                             noise_qd=jnp.broadcast_to(sn.noise_qd, (n, 5)).astype(dt),
                             quant_q=jnp.broadcast_to(sn.quant_q, (n, 5)).astype(dt)))
    return O.Data(s.params, sc)


def _check_int(name, v, lo=1):
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
        raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
    return int(v)


def tune(path: str = "circle", controller: str = "smctd", payload: str = "paper",
         n_scenarios: int = 16, steps: int | None = None, method: str = "adam", seed: int = 0,
         t_final: float | None = None, out: str | None = None, *, n_heldout: int = 32,
         n_test: int | None = None, objective: str = "mean", metric: str = "avg",
         cvar_alpha: float = 0.2, tv_weight: float = 0.0, energy_weight: float = 0.0,
         tune_w: bool = False, bounds: Bounds | None = None, init_gains: Gains | None = None,
         td: float = 0.1, substeps: int = 10, alloc: str = "weighted",
         dist: TS.Distribution | None = None, resume: bool = False, progress: bool = True,
         plots: bool = True, callback=None, **options) -> TuneResult:
    """Tune the gains of ``controller`` on ``path`` over seeded payload scenarios.

    n_scenarios  training batch size (the loss is over these only)
    steps        optimiser iterations (default per method: DEFAULT_STEPS)
    method       'adam' | 'lbfgs' | 'cma' | 'random' | 'grid'
    objective    reduction over scenarios: 'mean' | 'max' | 'cvar' (worst cvar_alpha)
    metric       per-scenario path error: 'avg' | 'rms' | 'max'
    tv_weight, energy_weight  penalties [mm per N m, mm per N^2 m^2 s]
    tune_w       also tune the allocation weights of phi and the wheel angles
    out          directory for gains.json, history.csv, report.json, PNGs, checkpoint.npz
    resume       continue from out/checkpoint.npz (same configuration required)
    options      optimize.Options fields (lr, popsize, sigma0, eval_every, patience,
                 checkpoint_every, budget_s, ...)
    For SMC, psi is the switching gain G; for TDC psi is not tuned (no switching term).
    """
    t_start = time.perf_counter()
    if path not in PATHS:
        raise ValueError(f"unknown path {path!r}; choose from {', '.join(PATHS)}")
    if method not in opt.METHODS:
        raise ValueError(f"unknown method {method!r}; choose from {', '.join(opt.METHODS)}")
    if payload not in PAYLOADS:
        raise ValueError(f"unknown payload {payload!r}; choose from {', '.join(PAYLOADS)}")
    n_scenarios = _check_int("n_scenarios", n_scenarios)
    n_heldout = _check_int("n_heldout", n_heldout)
    n_test = n_heldout if n_test is None else _check_int("n_test", n_test)
    steps = DEFAULT_STEPS[method] if steps is None else _check_int("steps", steps)
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    unknown = set(options) - {f.name for f in dataclasses.fields(opt.Options)}
    if unknown:
        raise ValueError(f"unknown option(s): {', '.join(sorted(unknown))}")
    options = opt.Options(**options)
    cfg = O.ObjectiveConfig(metric=metric, reduce=objective, cvar_alpha=cvar_alpha,
                            tv_weight=tv_weight, energy_weight=energy_weight)
    default = wmr_jax.gains() if init_gains is None else wmr_jax.controllers.validate_gains(init_gains)
    param = Parameterization(controller, tune_w, (bounds or Bounds()).validate(), default)
    problem = O.make_problem(path, controller, td=td, t_final=t_final, substeps=substeps,
                             alloc=alloc, sat="smooth")
    T = float(problem.ref.t[-1])
    k_train, k_val, k_test = jax.random.split(jax.random.PRNGKey(int(seed)), 3)
    train = sample_data(payload, k_train, n_scenarios, T, dist)
    val = sample_data(payload, k_val, n_heldout, T, dist)
    test = sample_data(payload, k_test, n_test, T, dist)
    ctx = opt.Context(problem, cfg, param, train, steps, int(seed), options)
    z0 = np.asarray(param.from_gains(default))

    def heldout(z):
        m, st = O.evaluate(problem, param.to_gains(jnp.asarray(z)), val, sat="hard")
        return O.loss_np(m, st, cfg)

    meta = {"path": path, "controller": controller, "payload": payload, "n_scenarios": n_scenarios,
            "n_heldout": n_heldout, "steps": steps, "method": method, "seed": int(seed),
            "t_final": T, "td": td, "substeps": substeps, "alloc": alloc, "tune_w": tune_w,
            "objective": dataclasses.asdict(cfg), "bounds": [list(b) for b in param.bounds],
            "options": {k: v for k, v in dataclasses.asdict(options).items() if k != "budget_s"},
            "init_gains": {k: np.asarray(getattr(default, k), float).tolist() for k in Gains._fields},
            "dtype": str(problem.q0.dtype), "dist": None if dist is None else dataclasses.asdict(dist)}
    method_obj = opt.make_method(method, ctx)
    rr = opt.run(method_obj, ctx, z0, heldout, out_dir=out, resume=resume, meta=meta,
                 progress=progress, callback=callback, label=f"tune {method}")
    tuned = param.to_gains(jnp.asarray(rr.best_z))
    mb, sb = O.evaluate(problem, default, test, sat="hard")
    ma, sa = O.evaluate(problem, tuned, test, sat="hard")
    before, after = R.summarize(mb, sb), R.summarize(ma, sa)
    val_default = heldout(z0)
    rep = {
        "path": path, "controller": controller, "payload": payload, "method": method,
        "seed": int(seed), "dtype": str(problem.q0.dtype), "t_final": T, "td": td,
        "n_train": n_scenarios, "n_heldout": n_heldout, "n_test": n_test, "steps": steps,
        "steps_done": int(rr.history.shape[0]), "stop_reason": rr.stop_reason,
        "objective": dataclasses.asdict(cfg), "tune_w": tune_w,
        "default": before, "tuned": after,
        "improvement_factor": before["avg_path_err_mm"] / max(after["avg_path_err_mm"], 1e-300),
        "heldout_loss_default": val_default, "heldout_loss_tuned": rr.best_heldout,
        "wall_clock_s": rr.elapsed_s, "total_s": time.perf_counter() - t_start,
        "simulations": int(rr.counters["sims"]), "gradient_evaluations": int(rr.counters["grads"]),
        "heldout_evaluations": int(rr.counters["heldout_evals"]),
        "heldout_simulations": int(rr.counters["heldout_evals"]) * n_heldout,
        "nonfinite_steps": int(rr.counters["nonfinite"]),
        "gains_default": {k: np.asarray(getattr(default, k), float).tolist() for k in Gains._fields},
        "gains_tuned": {k: np.asarray(getattr(tuned, k), float).tolist() for k in Gains._fields},
        "note": "metrics are means over the test scenarios (never used in tuning), hard saturation",
    }
    result = TuneResult(tuned, rr.history, rep, default, mb, ma, out)
    if out is not None:
        R.write_all(out, result, plots=plots)
    return result
