"""wmr tune: tune the controller gains over seeded payload scenarios; before/after table."""

from __future__ import annotations

import os

from . import tune_after as after
from .common import (
    SUBSTEPS_MAX,
    add_model_args,
    add_set,
    add_shared,
    distribution,
    host_devices,
    no_progress,
    nonneg_float,
    not_a_file,
    number,
    positive_float,
    positive_int,
    unit_float,
)
from .distributed import add_flags as add_distributed_flags
from .distributed import start as start_distributed
from .resolve import check_standing, cli_path, path_spec, robot_file, robots
from .sets import parse_sets

METHODS = ("adam", "lbfgs", "cma", "random", "grid")  # tuning.tuners.METHODS (no import here)


def add_parser(sub):
    p = sub.add_parser("tune", help="tune the gains over payload scenarios (the main job)")
    add_model_args(p, gains=False, td=False)
    _scenario_args(p)
    _objective_args(p)
    _search_args(p)
    _output_args(p)
    add_distributed_flags(p)
    add_set(p)
    p.set_defaults(func=run)


def _scenario_args(p):
    """What is simulated: the scenario batches, the horizon and the control period."""
    add_shared(
        p,
        "payload",
        payload={
            "choices": ("paper", "experiment", "none"),
            "default": None,
            "help": "scenario distribution, scaled to the robot (unmodelled effects on in "
            "all; default: the robot file's [uncertainty] over paper)",
        },
    )
    number(p, "--scenarios", positive_int, 16, "training scenarios (default: 16)")
    number(p, "--heldout", positive_int, 32, "held-out and test scenarios, each (default: 32)")
    add_shared(p, "seed")
    p.add_argument(
        "--dist",
        default=None,
        help="distribution TOML (the format of wmr montecarlo --dist; overrides --payload)",
    )
    add_shared(
        p, "t_final", t_final={"help": "horizon [s] (default: the path's, 25.1 s for the circle)"}
    )
    number(p, "--td", positive_float, 0.1, "control period [s]")
    p.add_argument(
        "--no-actuator",
        action="store_true",
        help="tune without the drive's delay/lag ranges (the paper's ideal actuator)",
    )


def _objective_args(p):
    """The training loss: per-scenario metric, reduction and penalties."""
    p.add_argument(
        "--objective",
        choices=("mean", "max", "cvar"),
        default="mean",
        help="reduction over scenarios",
    )
    p.add_argument(
        "--metric", choices=("avg", "rms", "max"), default="avg", help="per-scenario path error"
    )
    number(p, "--cvar-alpha", positive_float, 0.2, "--objective cvar: the worst fraction, (0, 1]")
    number(p, "--tv-weight", nonneg_float, 0.0, "penalty on torque total variation [mm per N m]")
    number(
        p,
        "--tv-budget",
        nonneg_float,
        1.8,
        "chatter budget: the training batch's mean torque TV at most this x the "
        "starting gains' (--init DIR/gains.json: that run's reference; default: 1.8; 0: off)",
    )
    p.add_argument(
        "--train-sat",
        choices=("hard", "smooth"),
        default="hard",
        help="saturation in the training loss (default: hard, the evaluated "
        "controller; smooth: the tanh surrogate)",
    )
    number(
        p,
        "--train-substeps",
        positive_int,
        4,
        "RK4 substeps per control period in the training loss (default: 4; 0: the "
        "evaluated 10; held-out, test and stress use 10)",
        minimum=0,
        maximum=SUBSTEPS_MAX,
    )
    number(p, "--energy-weight", nonneg_float, 0.0, "penalty on control energy [mm per N^2 m^2 s]")


def _search_args(p):
    """The tuner, the search space and when to stop."""
    p.add_argument("--method", choices=METHODS, default="adam", help="the tuner")
    number(
        p,
        "--steps",
        positive_int,
        None,
        "iterations (default: adam 120, lbfgs 40, cma/random/grid 60)",
    )
    p.add_argument("--tune-w", action="store_true", help="also tune the allocation weights")
    number(
        p,
        "--schedule",
        positive_int,
        None,
        "gains scheduled on the carried payload mass, piecewise-linear on K knots over the "
        "distribution's payload range (15 K gains; default: fixed gains)",
    )
    p.add_argument("--bounds", default=None, help="e.g. lam=0.1:20,psi=0.001:20,eps=0.001:1")
    p.add_argument("--init", default="default", help="starting gains: gains.json or 'default'")
    number(p, "--lr", positive_float, None, "Adam step size in log-gain units (default: 0.1)")
    number(
        p,
        "--resample",
        positive_int,
        None,
        "Adam: fresh training scenarios every K steps (default: 4; 0: one fixed batch)",
        minimum=0,
    )
    number(
        p,
        "--ema",
        unit_float,
        None,
        "Adam: score and return the average of the iterates with this decay (0: the iterate)",
    )
    number(
        p,
        "--popsize",
        positive_int,
        None,
        "cma/random/grid: candidates per step (default: 4 + 3 ln D, D the tuned gains)",
    )
    number(
        p, "--budget-s", positive_float, None, "wall-clock budget [s]; not bit-for-bit resumable"
    )
    p.add_argument(
        "--edge", choices=("off", "ray", "travel"), help="then search to the TV budget's edge"
    )
    for flag, text in (
        ("--eval-every", "steps between held-out evaluations (default: 5)"),
        ("--patience", "held-out evaluations without improvement before stopping (default: 6)"),
        ("--checkpoint-every", "steps between checkpoints in OUT (default: 5)"),
    ):
        number(p, flag, positive_int, None, text)


def _output_args(p):
    """Where the run writes, what it adds (stress report, Pareto front, figures), how it
    reports."""
    add_shared(
        p, "out", out={"default": "tune-out", "help": "output directory (default: ./tune-out)"}
    )
    p.add_argument("--resume", action="store_true", help="continue the run in OUT")
    p.add_argument("--force", action="store_true", help="overwrite an earlier run in OUT")
    p.add_argument("--no-stress", action="store_true", help="skip the stress report")
    p.add_argument(
        "--pareto",
        action="store_true",
        help="also compute the accuracy-vs-chatter front: Adam vmapped over chatter "
        "weights in one compiled program (pareto.csv, pareto.png)",
    )
    add_shared(p, "dtype")
    p.add_argument("--no-plots", action="store_true", help="write no figures")
    p.add_argument(
        "--plot-format", choices=("png", "svg", "pdf"), default="png", help="figure format"
    )
    no_progress(p)
    number(
        p,
        "--host-devices",
        positive_int,
        None,
        "split the CPU into this many JAX devices that share each batch (default: 2 on a "
        "machine of 2 or more cores, one process; 1: off)",
    )
    add_shared(p, "json", json={"help": "print report.json instead of the table"})
    after.add_args(p)


def _tuner(args):
    from tuning import tuners

    hyper = {}
    for a, k, methods in (
        ("lr", "lr", ("adam",)),
        ("resample", "resample", ("adam",)),
        ("ema", "ema", ("adam",)),
        ("popsize", "popsize", ("cma", "random", "grid")),
    ):
        v = getattr(args, a)
        if v is not None:
            if args.method not in methods:
                raise ValueError(
                    f"--{a} applies to --method {'/'.join(methods)}, not {args.method}"
                )
            hyper[k] = v
    try:
        return tuners.get(args.method, **hyper)
    except ValueError as e:  # refused before the run directory: name the flag
        flags = ", ".join(f"--{k}" for k in hyper)
        raise ValueError(f"{flags}: {e}" if flags else str(e)) from None


def _init(args):
    """--init's gains; refused when the file stores another controller's gains (the
    controllers' gains do not mean the same: SMC's psi is a force-level switching gain)."""
    import wmr_jax
    import wmr_jax.io

    if args.init in (None, "default"):  # the controller's declared defaults
        return None, None
    g, meta = wmr_jax.io.load_gains_file(args.init)
    want = args.controller or "smctd"
    if meta.get("controller") not in (None, want):
        raise ValueError(
            f"--init {args.init!r} holds {meta['controller']} gains; this run tunes {want} "
            "(give --controller " + meta["controller"] + " or gains of " + want + ")"
        )
    return g, wmr_jax.io.tv_reference(meta, args.init)  # a tune run's budget reference


def build(args):
    """The configuration objects of ``tuning.autotune`` from the command line."""
    from tuning import autotune as T
    from tuning.tuners import Stopping, parse_bounds

    not_a_file("--out", args.out)
    problem, scenarios = _problem_and_scenarios(args)
    objective = _objective(args)
    init, ref = _init(args)
    search = T.Search(
        init=init, bounds=parse_bounds(args.bounds), tune_w=args.tune_w, tv_reference=ref
    )
    stop = {
        k: getattr(args, k)
        for k in ("eval_every", "patience", "checkpoint_every", "budget_s", "edge")
        if getattr(args, k) is not None
    }
    return dict(
        problem=problem,
        scenarios=scenarios,
        tuner=_tuner(args),
        objective=objective,
        search=search,
        stopping=Stopping(steps=args.steps, **stop),
        run=_run_options(args),
    )


def _problem_and_scenarios(args):
    """The training Problem (--train-sat) and the Scenarios of --payload or --dist."""
    import wmr_jax
    import wmr_jax.io
    from tuning.autotune import Scenarios
    from wmr_jax.model.robot import problem_physics

    robot, nominal = robot_file(args), robots(args)[1]
    path = cli_path(args, nominal)
    problem = wmr_jax.Problem.build(
        path,
        args.controller or "smctd",
        td=args.td,
        t_final=args.t_final,
        sat=args.train_sat,
        nominal=nominal,
        **problem_physics(robot),
    )
    scenarios = Scenarios(
        # a --dist file as it is; a preset name (or None: the robot's default) is scaled to
        # the robot and gets the drive's delay/lag ranges (Scenarios.resolve)
        distribution(args.dist, problem.t_final) if args.dist else args.payload,
        overrides=parse_sets(args.set),
        n_train=args.scenarios,
        n_heldout=args.heldout,
        seed=args.seed,
        robot=robot,
        actuator=not args.no_actuator,
    )
    check_standing(args, scenarios.resolve(problem.t_final))
    return problem, scenarios


def _objective(args):
    from tuning.tuners import Objective

    if args.cvar_alpha > 1:
        raise ValueError(f"--cvar-alpha must be in (0, 1], got {args.cvar_alpha}")
    return Objective(
        metric=args.metric,
        reduce=args.objective,
        cvar_alpha=args.cvar_alpha,
        tv_weight=args.tv_weight,
        energy_weight=args.energy_weight,
        tv_budget=args.tv_budget or None,
        train_substeps=args.train_substeps or None,
    )


def _run_options(args):
    from tuning import autotune as T

    record = ()
    if path_spec(args).lower().endswith(".csv"):  # simulate/montecarlo --gains read it again
        record = (("path_file", os.path.abspath(path_spec(args))),)
        if args.smooth is not None:
            record += (("smooth", args.smooth),)
    return T.RunOptions(
        record=record,
        out=args.out,
        resume=args.resume,
        force=args.force,
        progress=not args.no_progress,
        plots=not args.no_plots,
        stress=None if args.no_stress else T.DEFAULT_GRID,
        plot_format=args.plot_format,
    )


def run(args) -> int:
    import dataclasses
    import json

    import jax

    from tuning.store.distributed import settings

    after.refuse(args)  # --check: before the tune
    one = settings(args.coordinator, args.num_processes, args.process_id).num_processes == 1
    with host_devices(args.host_devices, default=min(2, os.cpu_count() or 1) if one else None):
        joined = start_distributed(args, "tune")  # before JAX starts
        if isinstance(joined, int):  # the supervisor's exit code (cli/distributed.py)
            return joined
        jax.local_device_count()  # JAX starts here

    from tuning.autotune import tune
    from tuning.store.distributed import peer_errors
    from tuning.store.files import jsonable
    from tuning.store.timing import process_start

    cfg = build(args)
    if args.schedule is not None:  # payload-scheduled gains (tuning/scheduled.py)
        from .tune_schedule import run_schedule

        return run_schedule(args, cfg)
    if jax.process_index() != 0:  # process 0 reports (and writes) for the run
        cfg["run"] = dataclasses.replace(cfg["run"], progress=False)
    cfg["run"] = dataclasses.replace(cfg["run"], started=process_start())  # "startup"
    with peer_errors():
        res = tune(**cfg)
    if jax.process_index() != 0:
        return 0
    after.pareto(args, cfg)
    checked = after.check(args, cfg, res)  # --check mujoco: report.json's mujoco key
    if args.json:
        print(json.dumps(jsonable(res.report), allow_nan=False))
    else:
        print(res.table)
        figs = "" if args.no_plots else f", figures (*.{args.plot_format})"
        stress_json = "" if args.no_stress else "stress.json, "
        print(
            f"wrote {os.path.join(args.out, 'gains.json')} (use: wmr simulate --gains ...), "
            f"report.json, {stress_json}history.csv{figs}"
        )
        after.print_check(checked, args.out)
    return 0
