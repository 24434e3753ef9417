"""wmr reproduce: the paper's figures and Tables I/II, and the check of its claim."""

from __future__ import annotations

from .common import add_shared, named, number, positive_int


def add_parser(sub):
    p = sub.add_parser("reproduce", help="reproduce the paper's figures and Tables I/II")
    p.add_argument("--out", required=True, help="output folder (figures/, tables.md, results.json)")
    p.add_argument("--quick", action="store_true", help="short horizons, 2 seeds (a smoke test)")
    p.add_argument(
        "--literal",
        action="store_true",
        help="paper-literal references (docs/model.md) instead of consistent ones",
    )
    number(
        p, "--seeds", positive_int, None, "experiment-analogue scenarios (default: 8, --quick 2)"
    )
    p.add_argument(
        "--tuned",
        action="store_true",
        help="also tune SMC and SMC-TD with the same tuner (fair comparison; not in --quick)",
    )
    number(p, "--tune-steps", positive_int, 40, "Adam steps per controller and path for --tuned")
    named(
        p,
        "--tuned-gains",
        "RESULTS_JSON",
        "reuse the tuned gains of an earlier --tuned run (no tuning; not with --quick)",
    )
    number(p, "--dpi", positive_int, None, "figure resolution", minimum=30)
    add_shared(p, "dtype", dtype={"default": "float64", "help": "floating-point precision"})
    p.set_defaults(func=run)


def run(args) -> int:
    import time

    from tuning import reproduce as R

    t0 = time.time()
    kw = dict(literal=args.literal)
    if args.seeds is not None:
        kw["n_seeds"] = args.seeds
    if args.dpi is not None:
        kw["dpi"] = args.dpi
    if args.quick and args.tuned_gains:
        raise ValueError(
            f"--tuned-gains {args.tuned_gains!r} does not apply with --quick (the "
            "quick run compares no tuned gains): drop one of them"
        )
    if args.quick:
        cfg = R.Config.quick_config(**kw)
        if args.tuned:
            print("note: --tuned is off in --quick")
    else:
        cfg = R.Config(
            tuned=args.tuned or bool(args.tuned_gains),
            tune_steps=args.tune_steps,
            tuned_from=args.tuned_gains,
            **kw,
        )
    print(
        f"wmr reproduce -> {args.out} ({'quick, ' if cfg.quick else ''}"
        f"{'paper-literal' if cfg.literal else 'constraint-consistent'} references)"
    )
    from tuning.store.rundir import locked

    with locked(args.out):  # a second reproduce into the same folder is refused
        res = R.reproduce(cfg, args.out)
    print(
        f"wrote {res['files']['figures']} figures, tables.md, results.json in "
        f"{time.time() - t0:.1f} s"
    )
    print()
    print("Does SMC-TD beat SMC in average and maximum error on both paths?")
    for line in R.check_lines(res):
        print(f"  {line}")
    return 0
