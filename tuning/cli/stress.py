"""wmr stress: default vs given gains over a grid of actuator delays and lags, nominal-mass
errors and gain scalings, with the delay margin (tuning/studies/stress.py)."""

from __future__ import annotations

import io
import json
import os

from .common import (
    PAYLOADS,
    SEED_MAX,
    add_model_args,
    gains_and_settings,
    load_gains_arg,
    output_dir,
    path_arg,
    positive_float,
    positive_int,
    robots,
)


def add_parser(sub):
    p = sub.add_parser(
        "stress", help="stress report: gains under delay, lag, model and gain errors"
    )
    add_model_args(p)
    p.add_argument("--baseline", default="default", help="gains.json to compare with, or 'default'")
    p.add_argument("--payload", choices=PAYLOADS, default="paper", help="scenario distribution")
    p.add_argument(
        "--scenarios",
        type=positive_int("--scenarios"),
        default=32,
        help="scenarios (default 32: the test batch of a default wmr tune)",
    )
    p.add_argument("--seed", type=positive_int("--seed", 0, SEED_MAX), default=0)
    p.add_argument("--t-final", type=positive_float("--t-final"), default=None, help="duration [s]")
    p.add_argument(
        "--grid",
        default=None,
        metavar="FILE.toml",
        help="stress grid: [[stress]] tables (name, delay, tau_lag, nominal_scale, "
        "gains_scale); default: the built-in grid",
    )
    p.add_argument("--out", default=None, help="directory for stress.json and stress.png")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    p.set_defaults(func=run)


def run(args) -> int:
    import wmr_jax
    from tuning.autotune import Scenarios
    from tuning.store.files import atomic_write_bytes, jsonable, write_json
    from tuning.studies import stress

    if args.out is not None and os.path.exists(args.out) and not os.path.isdir(args.out):
        raise ValueError(f"--out {args.out!r} exists and is not a directory")
    grid = stress.load_grid(args.grid) if args.grid else stress.DEFAULT_GRID
    robot, nominal = robots(args)
    g, st = gains_and_settings(args)
    base = load_gains_arg(args.baseline)
    problem = wmr_jax.make_problem(
        path_arg(args.path, nominal),
        st["controller"],
        td=st["td"],
        t_final=args.t_final,
        sat=st["sat"],
        alloc=st["alloc"],
        nominal=nominal,
    )
    too_long = [s.name for s in grid if s.delay > st["td"]]
    if too_long:
        raise ValueError(f"stress point(s) {', '.join(too_long)}: delay exceeds td = {st['td']}")
    if args.out is not None:
        output_dir("--out", args.out)
    scen = Scenarios(
        args.payload,
        n_train=16,
        n_heldout=32,
        n_test=args.scenarios,
        seed=args.seed,
        robot=robot if args.robot else None,
    )
    test = scen.batches(problem.t_final)[2]
    rep = stress.run(problem, {"default": base, "tuned": g}, test, grid)
    if args.out is not None:
        write_json(os.path.join(args.out, "stress.json"), rep)
        buf = io.BytesIO()
        stress.plot(rep).savefig(buf, format="png", dpi=100)
        atomic_write_bytes(os.path.join(args.out, "stress.png"), buf.getvalue())
    if args.json:
        print(json.dumps(jsonable(rep), allow_nan=False))
    else:
        print(stress.table(rep))
        if args.out is not None:
            print(f"wrote {os.path.join(args.out, 'stress.json')} and stress.png")
    return 0
