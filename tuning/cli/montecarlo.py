"""wmr montecarlo: path error over many seeded payload scenarios, chunked and sharded.

See tuning/montecarlo.py and docs/montecarlo.md.
"""
from __future__ import annotations

import json
import os

from .common import CONTROLLERS, PATHS, load_gains_arg, positive_float, positive_int


def add_parser(sub):
    p = sub.add_parser("montecarlo", help="Monte-Carlo payload study (chunked, sharded, resumable)")
    p.add_argument("--path", choices=PATHS, default="circle")
    p.add_argument("--gains", default="default", help="gains.json or 'default'")
    p.add_argument("--n", type=positive_int("--n", 1), required=True, help="number of scenarios")
    p.add_argument("--chunk", type=positive_int("--chunk", 1), default=4096,
                   help="scenarios per compiled chunk (bounds memory; default 4096)")
    p.add_argument("--dist", default=None, help="distribution TOML (keys of tuning.scenarios.Distribution)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--controller", choices=CONTROLLERS, default="smctd")
    p.add_argument("--sat", choices=("hard", "smooth"), default="hard",
                   help="saturation in the evaluated controller (default: the paper's hard sat, as in every reported evaluation)")
    p.add_argument("--td", type=positive_float("--td"), default=0.1, help="control period [s]")
    p.add_argument("--t-final", type=positive_float("--t-final"), default=None, help="duration [s]")
    p.add_argument("--substeps", type=positive_int("--substeps", 1), default=10)
    p.add_argument("--dtype", choices=("float32", "float64"), default=None)
    p.add_argument("--out", default=None, help="output directory (chunks, summary.json, CSV, plots)")
    p.add_argument("--resume", action="store_true", help="continue the study in --out")
    p.add_argument("--sens-n", type=positive_int("--sens-n", 0), default=256,
                   help="scenarios used for the sensitivity gradient (0: skip)")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--host-devices", type=positive_int("--host-devices", 1), default=None,
                   help="split the CPU into this many JAX devices (must be set before JAX starts)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def _set_host_devices(n: int) -> None:
    flag = f"--xla_force_host_platform_device_count={n}"
    from jax._src import xla_bridge

    if xla_bridge.backends_are_initialized():
        import jax
        if len(jax.devices()) != n:
            raise ValueError("--host-devices: JAX is already running in this process; "
                             "set XLA_FLAGS=" + flag + " before starting it")
        return
    flags = [f for f in os.environ.get("XLA_FLAGS", "").split() if "host_platform_device_count" not in f]
    os.environ["XLA_FLAGS"] = " ".join(flags + [flag])


def run(args) -> int:
    if args.chunk is not None and args.chunk < 1:
        raise ValueError(f"--chunk must be >= 1, got {args.chunk}")
    if args.host_devices is not None:
        _set_host_devices(args.host_devices)
    import jax

    from tuning import montecarlo as MC
    from tuning import scenarios as TS

    dist = TS.from_toml(args.dist) if args.dist else TS.Distribution()
    horizon = args.t_final if args.t_final is not None else __import__("wmr_jax").paths.get(args.path).t_final
    if not (args.dist and _sets_t_final(args.dist)):
        # place the slip/step events within this study's horizon
        import dataclasses
        dist = dataclasses.replace(dist, t_final=float(horizon))
    g = load_gains_arg(args.gains)
    dtype = "float64" if jax.config.jax_enable_x64 else "float32"
    study = MC.Study(path=args.path, gains=MC.gains_tuple(g), n=args.n, chunk=args.chunk,
                     seed=args.seed, controller=args.controller, sat=args.sat, td=args.td,
                     t_final=args.t_final, substeps=args.substeps, dist=dist, dtype=dtype)
    s = MC.run_study(study, args.out, resume=args.resume, progress=not args.no_progress,
                     sens_n=args.sens_n, plots=not args.no_plots)
    if args.json:
        print(json.dumps(wio_jsonable(s), allow_nan=False))
        return 0
    print(f"{args.controller} on {args.path}: {s['n']} scenarios, {s['diverged']} diverged "
          f"(excluded below)")
    print(f"{'':18s}{'mean':>9s}{'median':>9s}{'p95':>9s}{'p99':>9s}{'max':>9s}")
    for k, lab in (("avg_path_err_mm", "avg path err [mm]"), ("max_path_err_mm", "max path err [mm]")):
        print(f"{lab:18s}" + "".join(f"{s[f'{q}_{k}']:9.2f}" for q in ("mean", "median", "p95", "p99", "max")))
    sens = s.get("sensitivity")
    if sens and sens.get("n"):
        print(f"sensitivity of the mean avg path error over {sens['n']} scenarios: "
              + ", ".join(f"{k} {sens[k]:+.4g}" for k in MC.SENS_PARAMS) + " (mm per unit)")
    t = s["timing"]
    print(f"{t['wall_s']:.1f} s on {t['devices']} device(s) (compile {t['compile_s']:.1f} s, "
          f"chunks {t['chunks_s']:.1f} s, sensitivity {t['sensitivity_s']:.1f} s, "
          f"files/plots {t['outputs_s']:.1f} s)"
          + (f", {t['substeps_per_s'] / 1e6:.2f} M substeps/s" if t["substeps_per_s"] else "")
          + (f"; results in {args.out}" if args.out else ""))
    return 0


def _sets_t_final(path: str) -> bool:
    import tomllib
    with open(path, "rb") as f:
        d = tomllib.load(f)
    return "t_final" in d.get("distribution", d)


def wio_jsonable(x):
    from wmr_jax.io import _jsonable
    return _jsonable(x)
