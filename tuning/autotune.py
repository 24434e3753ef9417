"""``tune``: the Python entry point of gain tuning (used by ``wmr tune`` and notebooks).

    result = tune(wmr_jax.Problem.build("circle", "smctd"), Scenarios(n_train=16),
                  tuner=Adam(lr=0.1), stopping=Stopping(steps=120))

Three disjoint batches are drawn from one distribution, as scenarios number
[0, n_train), [n_train, n_train + n_heldout) and the next n_test of its seeded sequence
(``wmr_jax.model.distributions.sample``): the training batch (the only one the tuner's loss
sees), the held-out batch (early stopping and the choice of the best iterate, hard
saturation) and the test batch (the default-vs-tuned report, hard saturation, used for
nothing else).
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

import wmr_jax
from wmr_jax import Gains, Problem
from wmr_jax.model import distributions as _dists
from wmr_jax.model import robot as _robot

from . import report as _report
from .report import TuneResult
from .store import distributed as _dist
from .store import memory as _memory
from .store import timing as _timing
from .store.progress import Progress
from .store.rundir import RunDir
from .studies import stress as _stress_study
from .studies.stress import DEFAULT_GRID
from .tuners import TUNERS, Objective, Stopping
from .tuners import edge as _edge
from .tuners import get as get_tuner
from .tuners.batches import setup
from .tuners.harness import HISTORY_COLUMNS
from .tuners.harness import run as run_harness
from .tuners.objective import value as objective_value
from .tuners.parameterize import Bounds, Parameterization
from .tuners.scenarios import Scenarios, robot_record


@dataclasses.dataclass(frozen=True)
class Search:
    """Where the tuner searches: the starting gains, the bounds, which gains are free, and
    the gains the chatter budget is relative to (``tv_reference``; None: ``init``). ``wmr
    tune --init DIR/gains.json`` keeps the reference that run had (gains.json's
    ``tv_reference``), so a run continued from tuned gains keeps its budget instead of
    allowing ``tv_budget`` x the tuned gains' torque TV (docs/tuning.md)."""

    init: Gains | None = None  # None: the default gains
    bounds: Bounds = Bounds()
    tune_w: bool = False  # also tune the allocation weights of phi and the wheels
    tv_reference: Gains | None = None  # the chatter budget's reference gains (None: init)

    def parameterization(self, controller) -> Parameterization:
        """The parameterisation of ``controller`` (a name or object) from ``init`` (None:
        the controller's declared default gains)."""
        law = wmr_jax.controllers.get(controller)
        init = law.gains() if self.init is None else law.validate(self.init)
        return Parameterization(law, bool(self.tune_w), self.bounds, init)

    def reference(self, controller: str) -> Parameterization:
        """The parameterisation whose starting gains are the budget's reference."""
        if self.tv_reference is None:
            return self.parameterization(controller)
        return dataclasses.replace(self, init=self.tv_reference).parameterization(controller)


@dataclasses.dataclass(frozen=True)
class RunOptions:
    """Where results go and how the run talks to you."""

    out: str | None = None  # run directory (gains.json, report.json, history.csv, ...)
    resume: bool = False  # continue the run in ``out`` (same configuration)
    force: bool = False  # overwrite a finished or different run in ``out``
    progress: bool = True
    plots: bool = True
    callback: Callable | None = None  # callback(k, info, heldout) after each step
    stress: tuple | None = DEFAULT_GRID  # the stress grid of the report (None: no report)
    plot_format: str = "png"  # figures: 'png', 'svg' or 'pdf'
    record: tuple = ()  # ((key, value), ...) gains.json also keeps (the CLI's path file)
    # time.perf_counter() at the process's start (wmr tune's: timing.process_start()): the
    # time budget then has a "startup" phase and covers the process's wall-clock
    started: float | None = None

    def __post_init__(self):
        if self.plot_format not in ("png", "svg", "pdf"):
            raise ValueError(
                f"RunOptions.plot_format must be png, svg or pdf, got {self.plot_format!r}"
            )


def _config(problem, scenarios, tuner, objective, param, stopping, steps, ref) -> dict:
    dist = scenarios.resolve(problem.t_final)
    return {
        "problem": _report.describe_problem(problem),
        "scenarios": {
            "distribution": dataclasses.asdict(dist),
            "n_train": scenarios.n_train,
            "n_heldout": scenarios.n_heldout,
            "n_test": scenarios.test_size,
            "seed": scenarios.seed,
            "robot": robot_record(scenarios.robot),
        },
        "tuner": {"name": tuner.name, **dataclasses.asdict(tuner)},
        "objective": objective._asdict(),
        "search": {
            "init": _report.gains_dict(param.base),
            "tv_reference": _report.gains_dict(ref.base),
            "bounds": param.bounds_record,
            "tune_w": param.tune_w,
            "names": param.names,
        },
        "stopping": {k: v for k, v in dataclasses.asdict(stopping).items() if k != "budget_s"},
        "steps": steps,
    }


def _history_gains(h: np.ndarray, param: Parameterization) -> np.ndarray:
    """History rows with the step's z replaced by the tuned gains it stands for."""
    n = len(HISTORY_COLUMNS)
    if h.shape[0] == 0:
        return h[:, : n + param.dim]
    g = param.to_gains(jnp.asarray(h[:, n:]))
    cols = [np.asarray(getattr(g, k))[:, i] for k, i in param._slots()]
    return np.column_stack([h[:, :n]] + cols)


def _test_metrics(problem, gains, batch):
    """The test metrics (and "status") of ``gains``, and the run of test scenario 0 with
    its trajectory (for the tracking figures; the same compiled program)."""
    m, st, runs = wmr_jax.evaluate(problem, gains, batch, keep=(0,))
    return dict(m, status=st), runs[0]


def default_problem(scenarios: Scenarios) -> Problem:
    """``tune``'s problem when none is given: SMC-TD on the circle, hard saturation, the
    controller's nominal model the scenarios' robot (Drishti when it has none), tip-over
    and traction checked on its supports (``robot.support_model``), as ``wmr tune
    --robot R.toml`` builds it."""
    if not isinstance(scenarios, Scenarios):
        raise ValueError(f"scenarios must be a tuning.Scenarios, got {type(scenarios).__name__}")
    return wmr_jax.Problem.build(
        sat="hard", nominal=scenarios.robot_params, **_robot.problem_physics(scenarios.robot)
    )


def tune(
    problem: Problem | None = None,
    scenarios: Scenarios | None = None,
    *,
    tuner="adam",
    objective: Objective | None = None,
    search: Search | None = None,
    stopping: Stopping | None = None,
    run: RunOptions | None = None,
) -> TuneResult:
    """Tune the gains of ``problem``'s controller over seeded payload scenarios.

    problem    what is simulated; its saturation is the training one (default:
               ``default_problem(scenarios)``: SMC-TD on the circle, hard sat, the
               scenarios' robot as the nominal model; evaluations always use the hard sat)
    scenarios  the distribution and batch sizes (``Scenarios``)
    tuner      a tuner config (``Adam()``, ``LBFGS()``, ``CMA()``, ``RandomSearch()``,
               ``Grid()``) or its name
    objective  ``Objective``; search: ``Search`` (start, bounds, free gains);
    stopping   ``Stopping`` (steps, held-out period, patience, budget); run: ``RunOptions``
    For SMC, psi is the switching gain G; for TDC psi is not tuned (no switching term)."""
    t_start = time.perf_counter()
    scenarios = Scenarios() if scenarios is None else scenarios
    problem = default_problem(scenarios) if problem is None else problem
    if not isinstance(problem, Problem):
        raise ValueError(f"problem must be a wmr_jax.Problem, got {type(problem).__name__}")
    tuner = get_tuner(tuner) if isinstance(tuner, str) else tuner
    if type(tuner) not in TUNERS.values():
        raise ValueError(f"tuner must be one of {', '.join(TUNERS)} (a config object or a name)")
    objective = Objective() if objective is None else objective
    search, stopping = search or Search(), stopping or Stopping()
    run = run or RunOptions()
    param = search.parameterization(problem.spec.controller)
    _memory.check_tune(problem, scenarios, tuner)
    _dists.check_delay(
        scenarios.resolve(problem.t_final), problem.spec.td, "the distribution's delay"
    )
    steps = tuner.default_steps if stopping.steps is None else stopping.steps
    ref = search.reference(problem.spec.controller)
    config = _config(problem, scenarios, tuner, objective, param, stopping, steps, ref)
    args = (problem, scenarios, tuner, objective, (param, ref), stopping, run, steps, config)
    if run.out is None:
        if run.resume:
            raise ValueError("RunOptions.resume needs RunOptions.out (the run to continue)")
        return _tune(*args, None, t_start)
    writer = jax.process_index() == 0
    if run.resume and jax.process_count() > 1:
        raise ValueError(
            "RunOptions.resume: resume a tuning run with one process "
            "(several processes start runs only)"
        )
    with _dist.run_dir(
        lambda: RunDir(run.out, "tune", config, resume=run.resume, force=run.force, writer=writer)
    ) as rd:
        return _tune(*args, rd if writer else None, t_start)


def _stress(run, hard, default, tuned, test, say):
    if not run.stress:
        return None
    say(f"stress report: {len(run.stress)} cases, default and tuned gains ...")
    rep = _stress_study.run(hard, {"default": default, "tuned": tuned}, test, run.stress)
    rep["line"] = _report.stress_line(rep)
    return rep


def _tune(
    problem, scenarios, tuner, objective, params, stopping, run, steps, config, rd, t_start
) -> TuneResult:
    param, ref = params  # what the tuner searches; the chatter budget's reference
    tb = _timing.Budget()
    z0 = np.asarray(param.from_gains(param.base))
    with tb.phase("setup"):  # the tuner's step compiles meanwhile, in a thread (precompile)
        ctx, hard, heldout, heldout_d, test, train_d, join = setup(
            problem, scenarios, tuner, objective, param, steps, base_param=ref, z0=z0
        )
    heldout_score, train_ratio = _scorers(tb, ctx, hard, (heldout, heldout_d), train_d, param)
    with tb.phase("compile"):  # what is left of the step's compile in the thread
        join()

    def heldout_loss(z):
        return heldout_score(z)[0]

    with tb.phase("training"):
        rr = _harness(tuner, ctx, stopping, z0, heldout_loss, rd, run, config, f"tune {tuner.name}")
    rr, edge, budget = _edge.finish(
        _edge.mode(stopping, tuner),
        objective.tv_budget,
        rr,
        z0,
        len(HISTORY_COLUMNS),
        heldout_score,
        train_ratio,
    )
    h0 = heldout_loss(z0)
    with tb.phase("test"):
        say = Progress(0, "tune", run.progress, t0=t_start).phase  # each phase after the loop
        say(f"test scenarios: the default and the tuned gains on {test.n} each ...")
        default, tuned = param.base, param.to_gains(jnp.asarray(rr.best_z))
        tests = _test_metrics(hard, default, test), _test_metrics(hard, tuned, test)
    history = _history_gains(rr.history, param)
    with tb.phase("figures"):
        tau_max = np.asarray(test.scenario.tau_max)[0]  # test scenario 0's (tracking figures)
        gains = (default, tuned, tau_max)
        early = _early_plots(rd, run, ctx.problem, tuner, history, tests, gains, say)
    with tb.phase("stress"):
        stress = _stress(run, hard, default, tuned, test, say)
    with tb.phase("writing"):
        rep = _report.tune_report(
            config,
            ctx.problem,
            scenarios,
            method=tuner.name,
            steps=steps,
            rr=rr,
            default=(default, tests[0][0]),
            tuned=(tuned, tests[1][0]),
            heldout_loss_default=h0,
            stress=stress,
            t_start=t_start,
        )
    rep.update(edge=edge, budget=budget)
    out = None if rd is None else rd.path
    result = TuneResult(tuned, history, rep, default, tests[0][0], tests[1][0], out)
    return _write(rd, run, result, early, say, tb, t_start)


def _scorers(tb, ctx, hard, held, train_d, param):
    """``heldout_score(z)`` -> (held-out loss, held-out torque TV ratio) and
    ``train_ratio(z)`` -> the training batch's torque TV ratio, timed as "held-out"."""
    heldout, heldout_d = held

    def heldout_score(z):
        with tb.phase("held-out"):
            m, st = wmr_jax.evaluate(hard, param.to_gains(jnp.asarray(z)), heldout)
            ratio = math.nan if heldout_d.tv_ref is None else _edge.tv_ratio(m, heldout_d.tv_ref)
            return objective_value(ctx.objective, m, st, heldout_d.tv_ref), ratio

    def train_ratio(z):
        with tb.phase("held-out"):
            m, _ = wmr_jax.evaluate(ctx.problem, param.to_gains(jnp.asarray(z)), train_d.batch)
            return _edge.tv_ratio(m, train_d.tv_ref)

    return heldout_score, train_ratio


def _write(rd, run, result, early, say, tb, t_start) -> TuneResult:
    """``result`` with its run directory's files written (when there is one) and the time
    budget in its report (report.json's ``time_budget``)."""
    rep = result.report

    def budget():
        rep["total_s"] = time.perf_counter() - t_start
        startup = None if run.started is None else t_start - run.started
        rep["time_budget"] = tb.record(rep["total_s"], startup)
        return rep["time_budget"]

    if rd is None:
        budget()
        return result
    say(f"writing gains.json, report.json{' and the figures' if run.plots else ''} ...")
    kw = dict(plots=run.plots, tracks=None, fmt=run.plot_format, early=early)
    _report.write_all(rd.path, result, record=dict(run.record), timer=tb, budget=budget, **kw)
    return result


def _harness(tuner, ctx, stopping, z0, heldout_loss, rd, run, config, label):
    """The harness's run of ``tuner`` (built in ``ctx``) with the run's options."""
    return run_harness(
        tuner.build(ctx),
        ctx,
        stopping,
        z0,
        heldout_loss,
        out_dir=None if rd is None else rd.path,
        resume=run.resume,
        meta=config,
        progress=run.progress,
        callback=run.callback,
        label=label,
    )


def _early_plots(rd, run, problem, tuner, history, tests, gains, say):
    """The loss, path-error and tracking figures (test scenario 0 with each set of
    ``gains``: default, tuned, then its torque limits), drawn while the stress report
    computes."""
    if rd is None or not run.plots:
        return None
    say("figures: loss, path error and tracking (drawn while the rest runs) ...")
    title = f"{problem.spec.controller_name} on {problem.path_name}, {tuner.name}"
    (tb, run_b), (ta, run_a) = tests
    tracks = ({"default": (run_b, gains[0]), "tuned": (run_a, gains[1])}, gains[2])
    sat, fmt = problem.spec.sat, run.plot_format
    return _report.early_plots(rd.path, history, tb, ta, title, sat, fmt, tracks=tracks)


def improvement_factor(report: dict) -> float:
    """The report's improvement factor (nan when undefined)."""
    f = report["improvement"]["factor"]
    return math.nan if f is None else float(f)


def pareto(
    problem: Problem | None = None,
    scenarios: Scenarios | None = None,
    *,
    front=None,
    search: Search | None = None,
    objective: Objective | None = None,
    out: str | None = None,
    fmt: str = "png",
) -> dict:
    """The accuracy-vs-chatter front (``tuners.pareto``) on the same three batches as
    ``tune``; with ``out`` (an existing run directory), pareto.csv and the figure."""
    from .tuners import pareto as _pareto

    problem = wmr_jax.Problem.build() if problem is None else problem
    scenarios = Scenarios() if scenarios is None else scenarios
    param = (search or Search()).parameterization(problem.spec.controller)
    train, heldout, test = scenarios.batches(problem.t_final)
    rep = _pareto.run(
        problem,
        param,
        train,
        heldout,
        test,
        front or _pareto.Front(),
        objective or Objective(tv_budget=None),
    )
    if out is not None:
        rep["files"] = [os.path.basename(p) for p in _pareto.write(out, rep, fmt)]
        from .store.files import write_json

        write_json(os.path.join(out, "pareto.json"), rep)
    return rep
