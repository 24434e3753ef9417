"""wmr tune: tune the controller gains over seeded payload scenarios; before/after table."""

from __future__ import annotations

import os

from .common import (
    SEED_MAX,
    add_model_args,
    nonneg_float,
    path_arg,
    positive_float,
    positive_int,
    robots,
)
from .distributed import add_flags as add_distributed_flags
from .distributed import start as start_distributed

METHODS = ("adam", "lbfgs", "cma", "random", "grid")  # tuning.tuners.METHODS (no import here)


def add_parser(sub):
    p = sub.add_parser("tune", help="tune the gains over payload scenarios (the main job)")
    add_model_args(p, gains=False, td=False)
    p.add_argument(
        "--payload",
        choices=("paper", "experiment", "none"),
        default="paper",
        help="scenario distribution (unmodelled effects on in all)",
    )
    p.add_argument(
        "--scenarios",
        type=positive_int("--scenarios"),
        default=16,
        help="training scenarios (default 16)",
    )
    p.add_argument(
        "--heldout",
        type=positive_int("--heldout"),
        default=32,
        help="held-out and test scenarios, each (default 32)",
    )
    p.add_argument(
        "--steps",
        type=positive_int("--steps"),
        default=None,
        help="iterations (default: adam 120, lbfgs 40, cma/random/grid 60)",
    )
    p.add_argument("--method", choices=METHODS, default="adam")
    p.add_argument("--seed", type=positive_int("--seed", 0, SEED_MAX), default=0)
    p.add_argument("--out", default="tune-out", help="output directory (default ./tune-out)")
    p.add_argument("--resume", action="store_true", help="continue the run in OUT")
    p.add_argument("--force", action="store_true", help="overwrite an earlier run in OUT")
    p.add_argument(
        "--dist",
        default=None,
        help="distribution TOML (the format of wmr montecarlo --dist; overrides --payload)",
    )
    p.add_argument(
        "--t-final",
        type=positive_float("--t-final"),
        default=None,
        help="horizon [s] (default: the path's, 25.1 s for the circle)",
    )
    p.add_argument("--td", type=positive_float("--td"), default=0.1)
    p.add_argument(
        "--objective",
        choices=("mean", "max", "cvar"),
        default="mean",
        help="reduction over scenarios",
    )
    p.add_argument(
        "--metric", choices=("avg", "rms", "max"), default="avg", help="per-scenario path error"
    )
    p.add_argument("--cvar-alpha", type=positive_float("--cvar-alpha"), default=0.2)
    p.add_argument(
        "--tv-weight",
        type=nonneg_float("--tv-weight"),
        default=0.0,
        help="penalty on torque total variation [mm per N m]",
    )
    p.add_argument(
        "--tv-budget",
        type=nonneg_float("--tv-budget"),
        default=1.8,
        help="chatter budget: the training batch's mean torque TV at most this x the "
        "starting gains' (default 1.8; 0: off)",
    )
    p.add_argument(
        "--train-sat",
        choices=("hard", "smooth"),
        default="hard",
        help="saturation in the training loss (default hard, the evaluated "
        "controller; smooth: the tanh surrogate)",
    )
    p.add_argument("--no-stress", action="store_true", help="skip the stress report")
    p.add_argument(
        "--pareto",
        action="store_true",
        help="also compute the accuracy-vs-chatter front: Adam vmapped over chatter "
        "weights in one compiled program (pareto.csv, pareto.png)",
    )
    p.add_argument(
        "--no-actuator",
        action="store_true",
        help="tune without the drive's delay/lag ranges (the paper's ideal actuator)",
    )
    p.add_argument(
        "--energy-weight",
        type=nonneg_float("--energy-weight"),
        default=0.0,
        help="penalty on control energy [mm per N^2 m^2 s]",
    )
    p.add_argument("--tune-w", action="store_true", help="also tune the allocation weights")
    p.add_argument("--bounds", default=None, help="e.g. lam=0.1:20,psi=0.001:20,eps=0.001:1")
    p.add_argument("--init", default="default", help="starting gains: gains.json or 'default'")
    p.add_argument(
        "--lr",
        type=positive_float("--lr"),
        default=None,
        help="Adam step size in log-gain units (default 0.1)",
    )
    p.add_argument("--popsize", type=positive_int("--popsize"), default=None)
    p.add_argument(
        "--budget-s",
        type=positive_float("--budget-s"),
        default=None,
        help="wall-clock budget in seconds (stops early; not bit-for-bit resumable)",
    )
    p.add_argument("--eval-every", type=positive_int("--eval-every"), default=None)
    p.add_argument("--patience", type=positive_int("--patience"), default=None)
    p.add_argument("--checkpoint-every", type=positive_int("--checkpoint-every"), default=None)
    p.add_argument("--dtype", choices=("float32", "float64"), default=None)
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--plot-format", choices=("png", "svg", "pdf"), default="png")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print report.json instead of the table")
    add_distributed_flags(p)
    p.set_defaults(func=run)


def _tuner(args):
    from tuning import tuners

    hyper = {}
    for a, k, methods in (
        ("lr", "lr", ("adam",)),
        ("popsize", "popsize", ("cma", "random", "grid")),
    ):
        v = getattr(args, a)
        if v is not None:
            if args.method not in methods:
                raise ValueError(
                    f"--{a} applies to --method {'/'.join(methods)}, not {args.method}"
                )
            hyper[k] = v
    return tuners.get(args.method, **hyper)


def build(args):
    """The configuration objects of ``tuning.autotune`` from the command line."""
    import dataclasses

    import wmr_jax
    from tuning import autotune as T
    from tuning.tuners import Objective, Stopping, parse_bounds

    from .common import load_gains_arg
    from .montecarlo import _sets_t_final

    if args.out and os.path.exists(args.out) and not os.path.isdir(args.out):
        raise ValueError(f"--out {args.out!r} exists and is not a directory")
    robot, nominal = robots(args)
    path = path_arg(args.path, nominal)
    problem = wmr_jax.make_problem(
        path,
        args.controller or "smctd",
        td=args.td,
        t_final=args.t_final,
        sat=args.train_sat,
        nominal=nominal,
    )
    dist = wmr_jax.distributions.from_toml(args.dist) if args.dist else args.payload
    if args.dist and not _sets_t_final(args.dist):
        dist = dataclasses.replace(dist, t_final=problem.t_final)
    scenarios = T.Scenarios(
        dist,
        n_train=args.scenarios,
        n_heldout=args.heldout,
        seed=args.seed,
        robot=None if not args.robot else robot,
        actuator=not args.no_actuator,
    )
    if args.cvar_alpha > 1:
        raise ValueError(f"--cvar-alpha must be in (0, 1], got {args.cvar_alpha}")
    objective = Objective(
        metric=args.metric,
        reduce=args.objective,
        cvar_alpha=args.cvar_alpha,
        tv_weight=args.tv_weight,
        energy_weight=args.energy_weight,
        tv_budget=args.tv_budget or None,
    )
    search = T.Search(
        init=load_gains_arg(args.init), bounds=parse_bounds(args.bounds), tune_w=args.tune_w
    )
    stop = {
        k: getattr(args, k)
        for k in ("eval_every", "patience", "checkpoint_every", "budget_s")
        if getattr(args, k) is not None
    }
    stopping = Stopping(steps=args.steps, **stop)
    run = T.RunOptions(
        out=args.out,
        resume=args.resume,
        force=args.force,
        progress=not args.quiet,
        plots=not args.no_plots,
        stress=None if args.no_stress else T.DEFAULT_GRID,
        plot_format=args.plot_format,
    )
    return dict(
        problem=problem,
        scenarios=scenarios,
        tuner=_tuner(args),
        objective=objective,
        search=search,
        stopping=stopping,
        run=run,
    )


def run(args) -> int:
    import dataclasses
    import json

    joined = start_distributed(args, "tune")  # before JAX starts
    if isinstance(joined, int):  # the supervisor's exit code (tuning/cli/distributed.py)
        return joined
    import jax

    from tuning.autotune import tune
    from tuning.store.distributed import peer_errors
    from tuning.store.files import jsonable

    cfg = build(args)
    if jax.process_index() != 0:  # process 0 reports (and writes) for the run
        cfg["run"] = dataclasses.replace(cfg["run"], progress=False)
    with peer_errors():
        res = tune(**cfg)
    if jax.process_index() != 0:
        return 0
    if args.pareto:
        from tuning.autotune import pareto

        fr = pareto(
            cfg["problem"],
            cfg["scenarios"],
            search=cfg["search"],
            objective=dataclasses.replace(cfg["objective"], tv_budget=None),
            out=args.out,
            fmt=args.plot_format,
        )
        c = fr["points"][fr["chosen"]]
        print(
            f"Pareto front: {len(fr['points'])} chatter weights; chosen weight {c['weight']:g}: "
            f"test {c['test_avg_path_err_mm']:.3f} mm, torque TV {c['test_torque_tv']:.1f} N m "
            f"(pareto.csv, pareto.{args.plot_format})"
        )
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
    return 0
