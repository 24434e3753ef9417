"""wmr check-tdc: check the paper's TDC conditions (27), (32), (36) over a batch of runs."""

from __future__ import annotations

import io
import json
import os

from .common import (
    PAYLOADS,
    SEED_MAX,
    add_model_args,
    gains_and_settings,
    nonneg_float,
    output_dir,
    path_arg,
    positive_float,
    positive_int,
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
    p.add_argument(
        "--payload",
        choices=PAYLOADS,
        default="paper",
        help="preset of scenario 0 (the default problem); further scenarios are "
        "drawn from the shared distribution",
    )
    p.add_argument(
        "--scenarios",
        type=positive_int("--scenarios"),
        default=8,
        help="batch size (scenario 0 = the preset)",
    )
    p.add_argument("--distribution", default=None, help="TOML file of the scenario distribution")
    p.add_argument(
        "--gamma",
        type=nonneg_float("--gamma"),
        default=0.0,
        help="required margin gamma of (36) [m/s^2, rad/s^2]",
    )
    p.add_argument(
        "--nominal-mass",
        type=positive_float("--nominal-mass"),
        default=None,
        help="the controller's nominal mass [kg] (chassis scaled; default 35)",
    )
    p.add_argument(
        "--controller",
        choices=TDC_CONTROLLERS,
        default=None,
        help="smctd | tdc (default: the gains file's, else smctd)",
    )
    p.add_argument(
        "--alloc",
        choices=("weighted", "literal"),
        default=None,
        help="allocation (default: the gains file's, else weighted)",
    )
    p.add_argument(
        "--sat",
        choices=("hard", "smooth"),
        default=None,
        help="saturation (default: the gains file's, else hard)",
    )
    p.add_argument(
        "--td",
        type=positive_float("--td"),
        default=None,
        help="control period [s] (default: the gains file's, else 0.1)",
    )
    p.add_argument("--t-final", type=positive_float("--t-final"), default=None, help="duration [s]")
    p.add_argument("--substeps", type=positive_int("--substeps"), default=10)
    p.add_argument(
        "--skip",
        type=nonneg_float("--skip"),
        default=0.0,
        help="ignore the TDE error during the first SKIP seconds",
    )
    p.add_argument("--seed", type=positive_int("--seed", 0, SEED_MAX), default=0)
    p.add_argument("--dtype", choices=("float32", "float64"), default=None)
    p.add_argument("--out", default=None, help="directory for check_tdc.json and check_tdc.png")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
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
    from tuning.store.files import atomic_write_bytes, jsonable, write_json
    from tuning.studies import tdc_check, tdc_report

    g, st = gains_and_settings(args, sat=args.sat, alloc=args.alloc, controllers=TDC_CONTROLLERS)
    robot, nominal = robots(args)
    if args.nominal and args.nominal_mass is not None:
        raise ValueError("give --nominal FILE or --nominal-mass, not both")
    if args.nominal_mass is not None or not (args.robot or args.nominal):
        nominal = tdc_check.nominal_params(args.nominal_mass)
    dist = wmr_jax.distributions.from_toml(args.distribution) if args.distribution else None
    if args.out is not None and os.path.exists(args.out) and not os.path.isdir(args.out):
        raise ValueError(f"--out {args.out!r} exists and is not a directory")
    problem = wmr_jax.make_problem(
        path_arg(args.path, nominal),
        st["controller"],
        td=st["td"],
        t_final=args.t_final,
        substeps=args.substeps,
        sat=st["sat"],
        alloc=st["alloc"],
        nominal=nominal,
    )
    _check_skip(args.skip, problem)
    batch = tdc_check.CheckBatch(
        args.payload, args.scenarios, args.seed, dist, robot if args.robot else None
    )
    if args.out is not None:
        output_dir("--out", args.out)
    rep = tdc_check.check(
        problem, g, batch, gamma=args.gamma, skip=args.skip, keep_runs=args.out is not None
    )
    if args.out is not None:
        buf = io.BytesIO()
        tdc_report.plot(rep).savefig(buf, format="png", dpi=110)
        atomic_write_bytes(os.path.join(args.out, "check_tdc.png"), buf.getvalue())
        rep.pop("_runs")
        write_json(os.path.join(args.out, "check_tdc.json"), rep)
    if args.json:
        print(json.dumps(jsonable(rep)))
    else:
        print("\n".join(tdc_report.summary_lines(rep)))
        if args.out is not None:
            print(f"wrote {os.path.join(args.out, 'check_tdc.json')} and check_tdc.png")
    return 0
