"""wmr check-tdc: check the paper's TDC conditions (27), (32), (36) over a batch of runs."""

from __future__ import annotations

import argparse
import json
import os

from .common import (
    add_model_args,
    add_shared,
    gains_and_settings,
    nonneg_float,
    not_a_file,
    number,
    output_dir,
    positive_float,
    positive_int,
    save_png,
)
from .resolve import (
    make_problem,
    record,
    robot_file,
    robots,
)

TDC_CONTROLLERS = ("smctd", "tdc")  # the controllers with a time-delay estimate


def add_parser(sub):
    p = sub.add_parser(
        "check-tdc",
        help="check the TDC conditions (27), (32), (36) of the paper",
        description="Simulate a batch of scenarios and report the worst "
        "||I - M^-1 M_hat|| (27) (printed 5x5 form and the reduced "
        "2x2 form our allocation uses), the measured TDE error delta "
        "per coordinate (32), and whether psi >= delta + gamma (36).",
    )
    add_model_args(p, controller=False, td=False)
    add_shared(
        p,
        "payload",
        payload={
            "help": "preset of scenario 0 (the default problem); further scenarios are "
            "drawn from the shared distribution"
        },
    )
    number(p, "--scenarios", positive_int, 8, "batch size (scenario 0 = the preset)")
    p.add_argument("--dist", default=None, help="TOML file of the scenario distribution")
    p.add_argument("--distribution", dest="dist", help=argparse.SUPPRESS)  # its old name
    number(p, "--gamma", nonneg_float, 0.0, "required margin gamma of (36) [m/s^2, rad/s^2]")
    number(
        p,
        "--nominal-mass",
        positive_float,
        None,
        "the controller's nominal mass [kg] (chassis scaled; default: 35)",
    )
    p.add_argument(
        "--controller",
        choices=TDC_CONTROLLERS,
        default=None,
        help="smctd | tdc (default: the gains file's, else smctd)",
    )
    add_shared(p, "alloc", "sat")
    number(
        p, "--td", positive_float, None, "control period [s] (default: the gains file's, else 0.1)"
    )
    add_shared(p, "t_final", "substeps")
    number(p, "--skip", nonneg_float, 0.0, "ignore the TDE error during the first SKIP seconds")
    add_shared(
        p,
        "seed",
        "dtype",
        "out",
        "json",
        out={"help": "directory for check_tdc.json and check_tdc.png"},
        json={"help": "print the report as one JSON object"},
    )
    p.set_defaults(func=run)


def _check_skip(skip: float, problem) -> None:
    """--skip must leave at least one TDE sample (tdc_check.tde_error's mask)."""
    import numpy as np

    t = np.asarray(problem.ref.t)
    if not (t[1:-1] >= skip - 1e-9).any():
        raise ValueError(
            f"--skip {skip:g} s leaves no TDE sample: the horizon is "
            f"{problem.t_final:g} s (the last estimate is used from "
            f"{float(t[-2]) if t.size > 1 else 0.0:g} s)"
        )


def run(args) -> int:
    import wmr_jax
    from tuning.store.files import jsonable, write_json
    from tuning.studies import tdc_check, tdc_report

    g, st = gains_and_settings(args, sat=args.sat, alloc=args.alloc, controllers=TDC_CONTROLLERS)
    robot, nominal = robots(args)
    if args.nominal and args.nominal_mass is not None:
        raise ValueError("give --nominal FILE or --nominal-mass, not both")
    rec = record(args)
    if args.nominal_mass is not None or not (args.robot or args.nominal or rec["nominal"]):
        nominal = tdc_check.nominal_params(args.nominal_mass)
    # the further scenarios: --dist, else those the gains were tuned on
    dist = wmr_jax.model.distributions.from_toml(args.dist) if args.dist else rec["distribution"]
    true = robot_file(args)
    not_a_file("--out", args.out)
    problem = make_problem(args, st, nominal, substeps=args.substeps)
    _check_skip(args.skip, problem)
    if dist is not None:
        wmr_jax.model.distributions.check_delay(dist, st["td"], f"--dist {args.dist}: delay")
    batch = tdc_check.CheckBatch(
        args.payload, args.scenarios, args.seed, dist, None if true is None else true.params
    )
    if args.out is not None:
        output_dir("--out", args.out)
    from tuning.store.rundir import locked

    with locked(args.out):  # a second check-tdc into the same folder is refused
        rep = tdc_check.check(
            problem, g, batch, gamma=args.gamma, skip=args.skip, keep_runs=args.out is not None
        )
        if args.out is not None:
            save_png(tdc_report.plot(rep), os.path.join(args.out, "check_tdc.png"), dpi=110)
            rep.pop("_runs")
            write_json(os.path.join(args.out, "check_tdc.json"), rep)
    if args.json:
        print(json.dumps(jsonable(rep)))
    else:
        print("\n".join(tdc_report.summary_lines(rep)))
        if args.out is not None:
            print(f"wrote {os.path.join(args.out, 'check_tdc.json')} and check_tdc.png")
    return 0
