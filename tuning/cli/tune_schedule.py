"""wmr tune --schedule K: gains scheduled on the carried payload mass (tuning/scheduled.py),
the per-class table of the test scenarios."""

from __future__ import annotations

import json
import os


def check(args) -> None:
    """What a schedule run does not support, refused before any work."""
    import jax

    for flag, on in (
        ("--pareto", args.pareto),
        ("--resume", args.resume),
        ("--method grid", args.method == "grid"),
        ("several processes", jax.process_count() > 1),
    ):
        if on:
            raise ValueError(f"--schedule: {flag} is not supported with a payload schedule")


def run_schedule(args, cfg) -> int:
    """Tune the schedule with ``wmr tune``'s configuration; print the table (or --json)."""
    from tuning.scheduled import table, tune_schedule
    from tuning.store.files import jsonable

    check(args)
    res = tune_schedule(knots=args.schedule, **cfg)
    if args.json:
        print(json.dumps(jsonable(res.report), allow_nan=False))
        return 0
    print(table(res.report))
    print(
        f"wrote {os.path.join(args.out, 'gains.json')} (the schedule under 'schedule'; its "
        "fixed-gains fields are the schedule at the middle of the mass range), report.json, "
        "history.csv"
    )
    return 0
