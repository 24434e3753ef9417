"""``tune_schedule``: gains scheduled on the carried payload mass, tuned in one program
across the payload classes (``wmr tune --schedule K``; tuners/schedule.py).

The run is ``tune``'s: the same three batches, the same resampled training batches and
chatter references, the same harness (held-out selection, early stopping, budget); only
the parameters differ: K x 15 log-gains (K knots over the distribution's payload mass
range), each scenario run with the gains at its own carried mass, plus the smoothness
prior in the training loss (not in the held-out loss, which selects on path error). The
run directory holds gains.json (the fixed-gains fields are the schedule at the middle of
the mass range, so readers of fixed gains still read it; the ``schedule`` key holds the
knots and the K x 15 gains: ``load_schedule``), report.json and history.csv.
"""

from __future__ import annotations

import os
import time
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

import wmr_jax

from . import autotune as _at
from . import report as _report
from .store import timing as _timing
from .store.files import read_json, write_json
from .store.rundir import RunDir
from .store.runfiles import gains_record
from .tuners import TUNERS, Objective, Stopping
from .tuners import get as get_tuner
from .tuners import schedule as _sch
from .tuners.harness import HISTORY_COLUMNS
from .tuners.objective import value as objective_value
from .tuners.scenarios import Scenarios


class ScheduleResult(NamedTuple):
    schedule: _sch.GainSchedule  # the tuned schedule (best held-out iterate)
    report: dict  # what report.json holds
    test_default: dict  # per-scenario test metrics (numpy (S,)) and "status"
    test_tuned: dict
    test_mass: np.ndarray  # the test scenarios' carried masses [kg]
    history: np.ndarray  # the harness's rows (tuners.harness.HISTORY_COLUMNS, then z)
    out: str | None = None


def _param(problem, scenarios, search, knots, smooth):
    dist = scenarios.resolve(problem.t_final)
    _at._dists.check_delay(dist, problem.spec.td, "the distribution's delay")
    kn = _sch.knots_for(dist.payload_mass, knots)
    inner = (search or _at.Search()).parameterization(problem.spec.controller)
    return _sch.Scheduled(inner, tuple(kn), smooth)


def tune_schedule(
    problem=None,
    scenarios: Scenarios | None = None,
    *,
    knots: int = 4,
    smooth: float = _sch.DEFAULT_SMOOTH,
    tuner="adam",
    objective: Objective | None = None,
    search=None,
    stopping: Stopping | None = None,
    run=None,
) -> ScheduleResult:
    """Tune a payload schedule of the gains on ``knots`` knots (K = 1: fixed gains, the
    same loss as ``tune``'s). The arguments are ``tune``'s (run: ``RunOptions``; its
    stress and plots are not used: a schedule run writes no figures and no stress report;
    it cannot resume). Tuners: adam, lbfgs, cma, random (not grid)."""
    t_start = time.perf_counter()
    problem = wmr_jax.Problem.build(sat="hard") if problem is None else problem
    if not isinstance(problem, wmr_jax.Problem):
        raise ValueError(f"problem must be a wmr_jax.Problem, got {type(problem).__name__}")
    scenarios = Scenarios() if scenarios is None else scenarios
    tuner = get_tuner(tuner) if isinstance(tuner, str) else tuner
    if type(tuner) not in TUNERS.values() or tuner.name == "grid":
        raise ValueError("tune_schedule: tuner must be adam, lbfgs, cma or random")
    objective = Objective() if objective is None else objective
    stopping, run = stopping or Stopping(), run or _at.RunOptions()
    if run.resume:
        raise ValueError("tune_schedule: RunOptions.resume is not supported (start the run again)")
    if stopping.edge not in (None, "off"):
        raise ValueError("tune_schedule: Stopping.edge is for fixed gains (give edge='off')")
    param = _param(problem, scenarios, search, knots, smooth)
    _at._memory.check_tune(problem, scenarios, tuner)
    steps = tuner.default_steps if stopping.steps is None else stopping.steps
    inner = param.inner
    ref = (search or _at.Search()).reference(problem.spec.controller)
    config = _at._config(problem, scenarios, tuner, objective, inner, stopping, steps, ref)
    config["schedule"] = {"knots_kg": list(param.knots), "smooth": param.smooth}
    config["search"]["names"] = param.names
    args = (problem, scenarios, tuner, objective, (param, ref), stopping, run, steps, config)
    if run.out is None:
        return _tune(*args, None, t_start)
    with RunDir(run.out, "tune", config, resume=False, force=run.force) as rd:
        return _tune(*args, rd, t_start)


def _tune(problem, scenarios, tuner, objective, params, stopping, run, steps, config, rd, t0):
    param, ref = params  # the schedule; the chatter budget's reference (fixed gains)
    timer = _timing.Budget()
    z0 = np.asarray(param.from_gains(param.inner.base))
    with timer.phase("setup"):  # the tuner's step compiles meanwhile (tuners/precompile.py)
        ctx, hard, heldout, heldout_d, test, _, join = _at.setup(
            problem, scenarios, tuner, objective, param, steps, base_param=ref, z0=z0
        )
    with timer.phase("compile"):
        join()
    problem = ctx.problem

    def heldout_loss(z):
        with timer.phase("held-out"):
            sched = param.to_schedule(jnp.asarray(z))
            m, st = _sch.evaluate_schedule(hard, sched, heldout)
            return objective_value(objective, m, st, heldout_d.tv_ref)

    label = f"tune {tuner.name} schedule K={param.k}"
    with timer.phase("training"):
        rr = _at._harness(tuner, ctx, stopping, z0, heldout_loss, rd, run, config, label)
    with timer.phase("test"):
        sched = param.to_schedule(jnp.asarray(rr.best_z))
        m_b, s_b = wmr_jax.evaluate(hard, param.inner.base, test)
        m_a, s_a = _sch.evaluate_schedule(hard, sched, test)
        tb, ta = dict(m_b, status=s_b), dict(m_a, status=s_a)
        mass = np.asarray(_sch.carried_mass(test), float)
    with timer.phase("writing"):
        rep = _report_dict(
            config, problem, scenarios, tuner, steps, rr, param, sched, tb, ta, mass, t0
        )
    rep["heldout_loss_default"] = heldout_loss(z0)
    result = ScheduleResult(sched, rep, tb, ta, mass, rr.history, None if rd is None else rd.path)
    with timer.phase("writing"):
        rep["total_s"] = time.perf_counter() - t0
        rep["time_budget"] = timer.record(rep["total_s"])
        if rd is not None:
            _write(rd.path, result, param, dict(run.record))
    return result


def class_edges(mass_range, k: int) -> np.ndarray:
    """Payload classes for the report: max(K, 4) classes of equal width over the
    distribution's payload mass range (one class when the range is a single mass)."""
    lo, hi = (float(x) for x in mass_range)
    return np.linspace(lo, hi, max(k, 4) + 1) if hi > lo else np.array([lo, lo + 1.0])


def _report_dict(config, problem, scenarios, tuner, steps, rr, param, sched, tb, ta, mass, t0):
    """``tune``'s report.json (no stress report) with the schedule and the per-class
    table of the test batch; gains_tuned is the schedule at the middle of its range."""
    rep = _report.tune_report(
        config,
        problem,
        scenarios,
        method=tuner.name,
        steps=steps,
        rr=rr,
        default=(param.inner.base, tb),
        tuned=(_middle(sched), ta),
        heldout_loss_default=None,
        stress=None,
        t_start=t0,
    )
    key = "avg_path_err_mm"
    edges = class_edges(scenarios.resolve(problem.t_final).payload_mass, param.k)
    rows = _sch.by_class(mass, edges, {"d": tb[key], "s": ta[key]})
    rep["kind"] = "schedule"
    rep["schedule"] = _sch.schedule_dict(sched)
    rep["by_class"] = [
        {"mass_kg": [lo, hi], "n": n, "default_mm": m["d"], "scheduled_mm": m["s"]}
        for lo, hi, n, m in rows
    ]
    return rep


def _middle(sched) -> wmr_jax.Gains:
    """The schedule at the middle of its mass range: gains.json's fixed-gains fields."""
    kn = np.asarray(sched.knots, float)
    return _sch._gains_at(sched, jnp.asarray(0.5 * (kn[0] + kn[-1]), sched.knots.dtype))


def table(rep: dict) -> str:
    """The per-class table: mean avg path error of the default and the scheduled gains."""
    k = len(rep["schedule"]["knots_kg"])
    lines = [
        f"payload-scheduled gains, K = {k} knots, {rep['method']}, seed {rep['seed']}: "
        f"test scenarios by carried payload mass (mean avg path error [mm])",
        f"{'payload [kg]':>14} {'n':>4} {'default':>9} {'scheduled':>10} {'factor':>7}",
    ]
    for r in rep["by_class"]:
        lo, hi = r["mass_kg"]
        d, s = r["default_mm"], r["scheduled_mm"]
        f = d / s if s and np.isfinite(s) and s > 0 else float("nan")
        lines.append(f"{lo:6.2f}-{hi:<7.2f} {r['n']:>4} {d:9.3f} {s:10.3f} {f:6.1f}x")
    a, b = rep["test_tuned"]["avg_path_err_mm"]["mean"], rep["test_default"]["avg_path_err_mm"]
    lines.append(f"{'all':>14} {rep['test_tuned']['n']:>4} {b['mean']:9.3f} {a:10.3f}")
    if rep.get("time_budget"):
        lines.append(_timing.line(rep["time_budget"]))
    return "\n".join(lines)


def _write(out, result, param, record):
    rep = result.report
    files = {"gains": "gains.json", "report": "report.json", "history": "history.csv"}
    extra = dict(record, schedule=rep["schedule"])
    write_json(
        os.path.join(out, files["gains"]), gains_record(rep, _middle(result.schedule), extra)
    )
    h = np.asarray(result.history)[:, : len(HISTORY_COLUMNS)]  # the losses (z: report.json)
    _report.write_history(os.path.join(out, files["history"]), h, HISTORY_COLUMNS)
    write_json(os.path.join(out, files["report"]), dict(rep, files=files))


def load_schedule(path: str) -> tuple[_sch.GainSchedule, dict]:
    """(the schedule, the rest of the file) of a gains.json written by ``tune_schedule``;
    a file of fixed gains is a ValueError saying so."""
    d = read_json(path, "gains file")
    if not isinstance(d, dict) or "schedule" not in d:
        raise ValueError(f"gains file {path!r} holds fixed gains, not a payload schedule")
    return _sch.schedule_from_dict(d["schedule"], f"gains file {path!r}: schedule"), d


__all__ = ["tune_schedule", "ScheduleResult", "load_schedule", "table", "class_edges"]
