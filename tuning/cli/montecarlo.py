"""wmr montecarlo: path error over many seeded payload scenarios, chunked and sharded.

See tuning/studies/montecarlo.py and docs/montecarlo.md.
"""

from __future__ import annotations

import json

from .common import (
    add_model_args,
    add_set,
    add_shared,
    gains_and_settings,
    host_devices,
    load_gains_arg,
    no_progress,
    positive_int,
)
from .distributed import add_flags as add_distributed_flags
from .distributed import start as start_distributed
from .resolve import (
    cli_path,
    horizon,
    path_spec,
    record,
    robot_file,
    robots,
    same_params,
    scenario_distribution,
)


def add_parser(sub):
    p = sub.add_parser("montecarlo", help="Monte-Carlo payload study (chunked, sharded, resumable)")
    add_model_args(p)
    p.add_argument("--n", type=positive_int("--n", 1), required=True, help="number of scenarios")
    p.add_argument(
        "--chunk",
        type=positive_int("--chunk", 1),
        default=4096,
        help="scenarios per compiled chunk (bounds memory; default: 4096)",
    )
    p.add_argument("--dist", default=None, help="distribution TOML (keys of wmr_jax.Distribution)")
    add_shared(
        p,
        "seed",
        "sat",
        "t_final",
        "substeps",
        "dtype",
        "out",
        sat={
            "help": "saturation in the evaluated controller (default: the gains file's, else "
            "the paper's hard sat, as in every reported evaluation)"
        },
        out={"help": "output directory (chunks, summary.json, CSV, plots)"},
    )
    p.add_argument(
        "--baseline",
        default=None,
        metavar="GAINS.json|default",
        help="also run these gains on the same scenarios and print the ratio of the mean avg "
        "path errors (baseline / --gains) with its 95 %% interval (paired bootstrap)",
    )
    p.add_argument("--resume", action="store_true", help="continue the study in --out")
    p.add_argument(
        "--block",
        type=positive_int("--block", 1),
        default=256,
        help="scenarios per vectorised program (results are bit-identical across "
        "--chunk and --resume at the same --block and device count; default: 256)",
    )
    p.add_argument(
        "--sens-n",
        type=positive_int("--sens-n", 0),
        default=256,
        help="scenarios used for the sensitivity gradient, an optional study with its own "
        "compilation whose cost the run prints (0: skip)",
    )
    p.add_argument("--no-plots", action="store_true", help="write no plots")
    no_progress(p)
    p.add_argument(
        "--host-devices",
        type=positive_int("--host-devices", 1),
        default=None,
        help="split the CPU into this many JAX devices (must be set before JAX starts)",
    )
    add_shared(p, "json")
    add_distributed_flags(p)
    add_set(p)
    p.set_defaults(func=run)


def build(args):
    """The Study of the command line."""
    import jax

    from tuning.studies import montecarlo as MC
    from wmr_jax.model.robot import motor_line

    r = robot_file(args)
    robot, nominal = robots(args)
    spec = path_spec(args)
    path = cli_path(args, nominal)
    t_final = horizon(args, path)
    # the gains file's distribution, else the robot's default, its events placed within
    # this study's horizon
    dist = scenario_distribution(args, t_final)
    g, st = gains_and_settings(args, sat=args.sat)
    dtype = "float64" if jax.config.jax_enable_x64 else "float32"
    smooth = args.smooth if args.smooth is not None or args.path else record(args).get("smooth")
    return MC.Study(
        path=spec,
        smooth=smooth,
        gains=MC.gains_tuple(g),
        n=args.n,
        chunk=args.chunk,
        block=args.block,
        seed=args.seed,
        controller=st["controller"],
        sat=st.get("sat") or "hard",
        td=st["td"],
        t_final=None if t_final == path.t_final else t_final,
        substeps=args.substeps,
        dist=dist,
        dtype=dtype,
        robot=MC.robot_tuple(None if r is None else robot),
        nominal=MC.robot_tuple(None if same_params(nominal, robot) else nominal),
        support=MC.support_tuple(r),
        motor=motor_line(r),
    )


def _print_summary(args, s):
    print(
        f"{s['config']['controller']} on {s['config']['path']}: {s['n']} scenarios, "
        f"{s['diverged']} diverged (excluded below)"
    )
    print(f"{'':18s}{'mean':>9s}{'median':>9s}{'p95':>9s}{'p99':>9s}{'max':>9s}")
    for k, lab in (
        ("avg_path_err_mm", "avg path err [mm]"),
        ("max_path_err_mm", "max path err [mm]"),
    ):
        st = s[k]
        print(
            f"{lab:18s}"
            + "".join(
                "      n/a" if st[q] is None else f"{st[q]:9.2f}"
                for q in ("mean", "median", "p95", "p99", "max")
            )
        )
    ci = s["divergence_rate_ci95"]
    print(
        f"divergence rate {s['divergence_rate']:.4f} (95 % Wilson interval {ci[0]:.4f}-{ci[1]:.4f})"
    )
    from tuning.studies.mc_outputs import fraction_lines

    print("\n".join(fraction_lines(s["status_fractions"])))


def _baseline(args, study, base_g, s: dict):
    """--baseline: its gains on the study's scenarios (no files), the paired ratio into
    ``s["baseline"]``; returns the ratio record (None without --baseline)."""
    import dataclasses

    from tuning.store.distributed import peer_errors
    from tuning.studies import montecarlo as MC
    from tuning.studies.mc_outputs import paired_ratio

    per = s.pop("per_scenario")
    if base_g is None:
        return None
    base = dataclasses.replace(study, gains=MC.gains_tuple(base_g))
    with peer_errors():
        sb = MC.run_study(base, None, progress=False, sens_n=0, plots=False)
    cmp = paired_ratio(sb.pop("per_scenario"), per)
    s["baseline"] = {"gains": args.baseline, "summary": sb, "ratio": cmp}
    return cmp


def _print_ratio(args, cmp: dict) -> None:
    if cmp["ratio"] is None:
        print(f"baseline {args.baseline}: no scenario finished with both gains")
        return
    ci = cmp["ci95"]
    print(
        f"baseline {args.baseline}: mean avg path error {cmp['baseline_mean']:.3f} mm vs "
        f"{cmp['mean']:.3f} mm on the {cmp['n_both']} scenarios both finished: "
        f"{cmp['ratio']:.2f}x" + _ci(ci)
    )


def _ci(ci) -> str:
    return "" if ci is None else f" (95 % paired bootstrap interval {ci[0]:.2f}-{ci[1]:.2f})"


def _print_tuned_record(args) -> None:
    """What the tune report said of these gains (the gains file's evaluation)."""
    import wmr_jax.io

    if args.gains in (None, "default"):
        return
    ev = wmr_jax.io.load_gains_file(args.gains)[1].get("evaluation")
    if not isinstance(ev, dict) or ev.get("ratio") is None:
        return
    print(
        f"the tune report: default {ev['default_mean_both_mm']:.3f} mm vs tuned "
        f"{ev['tuned_mean_both_mm']:.3f} mm on the {ev['n_both']} of {ev['n']} test scenarios "
        f"both finished: {ev['ratio']:.2f}x" + _ci(ev.get("ratio_ci95"))
    )


def run(args) -> int:
    import jax

    with host_devices(args.host_devices):
        joined = start_distributed(args, "montecarlo")  # before JAX starts
        if isinstance(joined, int):  # the supervisor's exit code (cli/distributed.py)
            return joined
        jax.local_device_count()  # JAX starts here

    from tuning.store.distributed import peer_errors
    from tuning.store.files import jsonable
    from tuning.studies import montecarlo as MC

    study = build(args)
    base_g = None if args.baseline is None else load_gains_arg(args.baseline)  # up front
    with peer_errors():
        s = MC.run_study(
            study,
            args.out,
            resume=args.resume,
            force=False,  # --force: the gains file's controller/td/sat only (one meaning)
            force_flag=None,
            progress=not args.no_progress and jax.process_index() == 0,
            sens_n=args.sens_n,
            plots=not args.no_plots,
        )
    cmp = _baseline(args, study, base_g, s)
    if jax.process_index() != 0:  # process 0 prints (and writes) for the run
        return 0
    if args.json:
        print(json.dumps(jsonable(s), allow_nan=False))
        return 0
    _print_summary(args, s)
    if cmp is not None:
        _print_ratio(args, cmp)
    _print_tuned_record(args)
    sens = s.get("sensitivity")
    if sens and sens.get("n"):
        print(
            f"sensitivity of the mean avg path error over {sens['n']} scenarios: "
            + ", ".join(f"{k} {sens[k]:+.4g}" for k in MC.SENS_PARAMS)
            + f" (mm per unit; it took {s['timing']['sensitivity_s']:.1f} s: --sens-n 0 "
            "skips it)"
        )
    t = s["timing"]
    print(
        f"{t['wall_s']:.1f} s on {t['devices']} device(s) (compile {t['compile_s']:.1f} s, "
        f"chunks {t['chunks_s']:.1f} s, sensitivity {t['sensitivity_s']:.1f} s, "
        f"files/plots {t['outputs_s']:.1f} s)"
        + (f", {t['substeps_per_s'] / 1e6:.2f} M substeps/s" if t["substeps_per_s"] else "")
        + (f"; results in {args.out}" if args.out else "")
    )
    return 0
