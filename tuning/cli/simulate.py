"""wmr simulate: one closed-loop run, Tables I/II metrics as a table or JSON."""

from __future__ import annotations

import json

from .common import (
    add_model_args,
    add_shared,
    gains_and_settings,
    named,
    output_file,
    path_arg,
    robots,
)


def add_parser(sub):
    p = sub.add_parser("simulate", help="run one closed-loop simulation")
    add_model_args(p, out=False)
    add_shared(p, "payload", "t_final", "substeps", "sat", "alloc")
    p.add_argument("--literal", action="store_true", help="paper-literal reference (docs/model.md)")
    add_shared(p, "seed", "dtype")
    named(
        p,
        "--plot",
        "FILE.png|svg|pdf",
        "draw the path against the reference, the wheel torques with their "
        "limits and the sliding variables",
    )
    add_shared(p, "json")
    p.set_defaults(func=run)


def run(args) -> int:
    import wmr_jax
    import wmr_jax.io
    from wmr_jax.model import scenario

    if args.plot:
        output_file("--plot", args.plot)
    robot, nominal = robots(args)
    path = path_arg(args.path, nominal, literal=args.literal, smooth=args.smooth)
    g, st = gains_and_settings(args, sat=args.sat, alloc=args.alloc)
    t_final = path.t_final if args.t_final is None else args.t_final
    wmr_jax.simulation.problem.check_horizon(st["td"], t_final)
    sc = scenario.preset(args.payload, seed=args.seed, t_final=t_final)
    res = wmr_jax.simulate(
        path,
        st["controller"],
        g,
        sc,
        params=robot,
        nominal=nominal,
        td=st["td"],
        t_final=t_final,
        substeps=args.substeps,
        sat=st["sat"],
        alloc=st["alloc"],
    )
    out = _result(res, args, path, st, t_final)
    if args.plot:
        from wmr_jax.io.plots import plot_run

        title = f"{st['controller']} on {path.name}, payload {args.payload}"
        from tuning.store.files import save_figure

        save_figure(plot_run(res, title=title, tau_max=sc.tau_max, gains=g), args.plot, dpi=120)
    if args.json:
        print(json.dumps(out))
    else:
        _print_table(out)
    return 0


def _result(res, args, path, st, t_final) -> dict:
    """The metrics and the run's settings and outcome, as JSON-ready numbers."""
    import numpy as np

    import wmr_jax
    import wmr_jax.io

    out = {k: float(v) for k, v in res.metrics.items()}
    out.update(
        path=path.name,
        controller=st["controller"],
        payload=args.payload,
        td=st["td"],
        t_final=t_final,
        diverged=bool(res.diverged),
        status=wmr_jax.STATUS_NAMES[int(res.status)],
    )
    if np.isfinite(float(res.t_fail)):
        out["t_fail"] = float(res.t_fail)
    return out


def _print_table(out: dict) -> None:
    print(
        f"{out['controller']} on {out['path']} (payload {out['payload']}, td {out['td']} s, "
        f"{out['t_final']:g} s){'  DIVERGED: ' + out['status'] if out['diverged'] else ''}"
    )
    print(f"{'':12s}{'avg [mm]':>10s}{'max [mm]':>10s}{'avg [%]':>9s}{'max [%]':>9s}")
    for lab, k in (("x error", "x_err"), ("y error", "y_err"), ("path error", "path_err")):
        print(
            f"{lab:12s}{out['avg_' + k + '_mm']:10.2f}{out['max_' + k + '_mm']:10.2f}"
            f"{out['avg_' + k + '_pct']:9.3f}{out['max_' + k + '_pct']:9.3f}"
        )
    print(
        f"torque total variation {out['torque_tv']:.3f} N m, control energy "
        f"{out['control_energy']:.3f} N^2 m^2 s"
    )
