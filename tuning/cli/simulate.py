"""wmr simulate: one closed-loop run, Tables I/II metrics as a table or JSON."""
from __future__ import annotations

import json

from .common import SEED_MAX, CONTROLLERS, PATHS, PAYLOADS, load_gains_arg, positive_float, positive_int


def add_parser(sub):
    p = sub.add_parser("simulate", help="run one closed-loop simulation")
    p.add_argument("--path", choices=PATHS, default="circle")
    p.add_argument("--controller", choices=CONTROLLERS, default="smctd")
    p.add_argument("--payload", choices=PAYLOADS, default="paper")
    p.add_argument("--gains", default="default", help="gains.json or 'default'")
    p.add_argument("--td", type=positive_float("--td"), default=0.1, help="control period [s]")
    p.add_argument("--t-final", type=positive_float("--t-final"), default=None, help="duration [s]")
    p.add_argument("--substeps", type=positive_int("--substeps"), default=10)
    p.add_argument("--sat", choices=("hard", "smooth"), default="hard")
    p.add_argument("--alloc", choices=("weighted", "literal"), default="weighted")
    p.add_argument("--literal", action="store_true", help="paper-literal reference (docs/model.md)")
    p.add_argument("--seed", type=positive_int("--seed", 0, SEED_MAX), default=0)
    p.add_argument("--dtype", choices=("float32", "float64"), default=None)
    p.add_argument("--plot", default=None, help="write a PNG of the path and errors here")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args) -> int:
    import numpy as np

    import wmr_jax
    from wmr_jax import scenario

    path = wmr_jax.paths.get(args.path, literal=args.literal)
    t_final = path.t_final if args.t_final is None else args.t_final
    wmr_jax.problem.check_horizon(args.td, t_final)
    g = load_gains_arg(args.gains)
    sc = scenario.preset(args.payload, seed=args.seed, t_final=t_final)
    res = wmr_jax.simulate(path, args.controller, g, sc, td=args.td, t_final=t_final,
                           substeps=args.substeps, sat=args.sat, alloc=args.alloc)
    out = {k: float(v) for k, v in res.metrics.items()}
    out.update(path=path.name, controller=args.controller, payload=args.payload,
               td=args.td, t_final=t_final, diverged=bool(res.diverged),
               status=wmr_jax.STATUS_NAMES[int(res.status)])
    if np.isfinite(float(res.t_fail)):
        out["t_fail"] = float(res.t_fail)
    if args.plot:
        from wmr_jax.plots import plot_run

        plot_run(res, title=f"{args.controller} on {path.name}, payload {args.payload}").savefig(args.plot, dpi=120)
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{args.controller} on {path.name} (payload {args.payload}, td {args.td} s, "
              f"{t_final:g} s){'  DIVERGED: ' + out['status'] if out['diverged'] else ''}")
        print(f"{'':12s}{'avg [mm]':>10s}{'max [mm]':>10s}{'avg [%]':>9s}{'max [%]':>9s}")
        for lab, k in (("x error", "x_err"), ("y error", "y_err"), ("path error", "path_err")):
            print(f"{lab:12s}{out['avg_' + k + '_mm']:10.2f}{out['max_' + k + '_mm']:10.2f}"
                  f"{out['avg_' + k + '_pct']:9.3f}{out['max_' + k + '_pct']:9.3f}")
        print(f"torque total variation {out['torque_tv']:.3f} N m, control energy "
              f"{out['control_energy']:.3f} N^2 m^2 s")
    return 0
