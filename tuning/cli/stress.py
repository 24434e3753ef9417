"""wmr stress: default vs given gains over a grid of actuator delays and lags, nominal-mass
errors and gain scalings, with the delay margin (tuning/studies/stress.py)."""

from __future__ import annotations

import json
import os

from .common import (
    add_model_args,
    add_set,
    add_shared,
    gains_and_settings,
    load_gains_arg,
    named,
    no_progress,
    not_a_file,
    number,
    output_dir,
    positive_int,
    save_png,
)
from .resolve import (
    make_problem,
    record,
    robot_file,
    robots,
    scenario_distribution,
)


def add_parser(sub):
    p = sub.add_parser(
        "stress", help="stress report: gains under delay, lag, model and gain errors"
    )
    add_model_args(p)
    p.add_argument("--baseline", default="default", help="gains.json to compare with, or 'default'")
    add_shared(
        p,
        "payload",
        payload={
            "default": None,
            "help": "scenario distribution, scaled to the robot (default: the gains file's, "
            "else the robot's, as wmr tune)",
        },
    )
    named(p, "--dist", "FILE.toml", "distribution TOML (overrides --payload)")
    number(
        p,
        "--scenarios",
        positive_int,
        None,
        "scenarios (default: the gains file's test batch, else 32 as a default wmr tune's)",
    )
    add_shared(
        p,
        "seed",
        "t_final",
        seed={
            "default": None,
            "help": "scenario seed (default: the gains file's tuning run, its test batch; else 0)",
        },
    )
    p.add_argument(
        "--engine",
        choices=("jax", "mujoco"),
        default="jax",
        help="jax: the reduced model (default); mujoco: the same scenarios and grid in MuJoCo "
        "with the reduced model's figures beside them (docs/mujoco.md)",
    )
    named(
        p,
        "--grid",
        "FILE.toml",
        "stress grid: [[stress]] tables (name, delay, tau_lag, nominal_scale, "
        "gains_scale); default: the built-in grid",
    )
    add_shared(
        p,
        "out",
        "json",
        out={"help": "directory for stress.json and stress.png"},
        json={"help": "print the report as one JSON object"},
    )
    add_set(p)
    no_progress(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from tuning.autotune import Scenarios
    from tuning.studies import stress

    if args.engine == "mujoco":
        need_mujoco()
    not_a_file("--out", args.out)
    grid = stress.load_grid(args.grid) if args.grid else stress.DEFAULT_GRID
    robot, nominal = robots(args)
    g, st = gains_and_settings(args)
    base = load_gains_arg(args.baseline)
    problem = make_problem(args, st, nominal)
    too_long = [s.name for s in grid if s.delay > st["td"]]
    if too_long:
        raise ValueError(f"stress point(s) {', '.join(too_long)}: delay exceeds td = {st['td']}")
    if args.out is not None:
        output_dir("--out", args.out)
    rec = record(args)
    dist = scenario_distribution(args, problem.t_final, preset=args.payload, actuator=True)
    b = rec["batches"] if args.seed is None else None
    scen = Scenarios(
        dist,
        n_train=16 if b is None else b["n_train"],
        n_heldout=32 if b is None else b["n_heldout"],
        n_test=args.scenarios or (32 if b is None else b["n_test"]),
        seed=(args.seed or 0) if b is None else b["seed"],
        robot=robot_file(args),
    )
    test = scen.batches(problem.t_final)[2]
    if args.engine == "mujoco":
        return _mujoco(args, problem, {"default": base, "tuned": g}, test, grid, robot_file(args))
    rep = stress.run(
        problem, {"default": base, "tuned": g}, test, grid, progress=not args.no_progress
    )
    if args.out is not None:
        save_png(stress.plot(rep), os.path.join(args.out, "stress.png"), dpi=100)
    return _emit(args, rep, stress.table, "stress.json", " and stress.png")


def _emit(args, rep: dict, table, name: str, also: str = "") -> int:
    """A stress report: DIR/``name`` with --out, then one JSON object or the table."""
    from tuning.store.files import jsonable, write_json

    if args.out is not None:
        write_json(os.path.join(args.out, name), rep)
    if args.json:
        print(json.dumps(jsonable(rep), allow_nan=False))
    else:
        print(table(rep))
        if args.out is not None:
            print(f"wrote {os.path.join(args.out, name)}{also}")
    return 0


def _support_model(robot):
    """The reduced model's support check of the robot as MuJoCo models it (Drishti's
    caster when no robot is given; the MJCF wheel's own spin: ``support.wheel_spin``)."""
    from wmr_jax.model import robot as R

    return R.support_model(robot)


MUJOCO_MISSING = 'wmr stress --engine mujoco needs MuJoCo: pip install "wmr-jax[mujoco]"'


def need_mujoco() -> None:
    """ValueError (one line, exit 2) naming the extra when mujoco cannot be imported."""
    try:
        import mujoco  # noqa: F401
    except ImportError:
        raise ValueError(MUJOCO_MISSING) from None


def _mujoco(args, problem, gains: dict, test, grid, robot) -> int:
    """The MuJoCo check (tuning/studies/mujoco_check.py) with the gains file's torque limit
    (limits.torque_max) on both engines, the robot's casters and centre-of-mass height."""
    from tuning.studies import mujoco_check
    from wmr_jax.io import load_gains_file
    from wmr_jax.io.export import _torque_max
    from wmr_jax.io.export_mjcf import plant_options

    meta = {} if args.gains in (None, "default") else load_gains_file(args.gains)[1]
    test = mujoco_check.with_torque_limit(test, _torque_max(meta, None))
    mjcf = plant_options(robot)
    rep = mujoco_check.run(
        problem, gains, test, grid, log_dir=args.out, mjcf=mjcf,
        support=_support_model(robot), progress=not args.no_progress,
    )  # fmt: skip
    figs = mujoco_figures(args.out, rep, problem, gains, test, mjcf)
    return _emit(
        args, rep, mujoco_check.table, "stress_mujoco.json", "".join(f", {f}" for f in figs)
    )


def mujoco_figures(out, rep: dict, problem, gains: dict, test, mjcf, fmt: str = "png") -> list:
    """The MuJoCo check's figures in ``out`` (None: none): both engines per scenario and
    the worst scenario's trajectories (``mujoco_report.write_figures``)."""
    from tuning.studies import mujoco_check, mujoco_report

    if out is None:
        return []
    traj = mujoco_check.worst_runs(problem, gains, test, rep, log_dir=out, mjcf=mjcf)
    return mujoco_report.write_figures(out, rep, traj, fmt)
