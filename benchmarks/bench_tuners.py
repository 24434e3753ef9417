"""Tuners at equal wall-clock on the same scenarios: adam, lbfgs, cma, random, grid.

    python benchmarks/bench_tuners.py [--budget-s 60] [--scenarios 16] [--heldout 32]
                                      [--methods adam,lbfgs,cma,random,grid]
                                      [--seeds 0,1,2,3,4] [--mc-n 256] [--mc-seed 4242]

Every method runs for every seed, and every result is judged on one yardstick, the
Monte-Carlo study of ``wmr montecarlo --gains G --n 256 --seed 4242`` (mean avg path
error over the scenarios that finished; ``bench_seeds.yardstick``); the summary gives the
median, min and max over the seeds (``--mc-n 0`` skips it and summarises the test batch).

Every method runs in the same harness (``tuning.tune``, i.e. tuning.tuners.harness.run) on
the same training, held-out and test batches, with the same objective (smooth sat for
tuning, hard sat for the held-out selection and the test report). Compilation is excluded:
each method is first run once to compile and for six steps to measure its time per step
(which sets the held-out evaluation period to about 20 evaluations per budget); then it
runs until the wall-clock budget is spent (held-out evaluations included), with early
stopping off (patience = inf) so every method uses its whole budget. Adam's default step
size is constant after warm-up; the planned step count (budget / time per step) sizes its
resampling pool.
Test errors are means over the test scenarios that did not diverge (``wmr_jax.summarize``);
the diverged ones are counted. Timings on a shared machine are noisy: read the table as a
ranking.
"""

from __future__ import annotations

import argparse
import json
import sys
import time


def _mean(summary: dict, key: str) -> float:
    """The mean of ``key`` over the scenarios that finished (nan when none did)."""
    v = summary[key]["mean"]
    return float("nan") if v is None else float(v)


def _one(args, problem, scenarios, m, get, tune, RunOptions, Stopping, np) -> dict:
    """One method on one seed: compile, time six steps, run for the budget."""
    from tuning.tuners.harness import HISTORY_COLUMNS

    tuner = get(m, **({"lr": args.lr} if m == "adam" and args.lr is not None else {}))
    quiet = RunOptions(progress=False, plots=False, stress=None)  # no stress report

    def run(**stopping):
        return tune(problem, scenarios, tuner=tuner, stopping=Stopping(**stopping), run=quiet)

    t0 = time.perf_counter()
    run(steps=1, eval_every=1)  # compile (excluded)
    t1 = time.perf_counter()
    w = run(steps=6, eval_every=100)  # time per step, compiled
    t_col = HISTORY_COLUMNS.index("time_s")
    per = max(float(np.median(np.diff(w.history[:, t_col]))), 1e-3)
    eval_every = max(1, int(args.budget_s / per) // 20)  # ~20 held-out evaluations
    # steps: the planned count (Adam's schedule and resampling pool are sized by it)
    steps = max(int(args.budget_s / per), 1)
    r = run(steps=steps * 2, eval_every=eval_every, patience=10**6, budget_s=args.budget_s)
    rep = r.report
    before, after = rep["test_default"], rep["test_tuned"]
    factor = rep["improvement"]["factor"]
    return {
        "method": m,
        "steps": rep["steps_done"],
        "planned_steps": steps,
        "s_per_step": per,
        "compile_s": t1 - t0,
        "wall_s": rep["wall_clock_s"],
        "train_rollouts": rep["simulations"],
        "heldout_loss": rep["heldout_loss_tuned"],
        "test_avg_path_err_mm": _mean(after, "avg_path_err_mm"),
        "test_max_path_err_mm": _mean(after, "max_path_err_mm"),
        "test_diverged": after["diverged"],
        "default_avg_path_err_mm": _mean(before, "avg_path_err_mm"),
        "improvement": float("nan") if factor is None else factor,
        "torque_tv": _mean(after, "torque_tv"),
        "_gains": r.gains,
    }


def _summary(rows, key):
    """Per method: the median, min and max of ``key`` over the seeds."""
    import statistics

    out = {}
    for r in rows:
        out.setdefault(r["method"], []).append(r[key])
    return {m: (statistics.median(v), min(v), max(v), len(v)) for m, v in out.items()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget-s", type=float, default=60.0)
    ap.add_argument("--scenarios", type=int, default=16)
    ap.add_argument("--heldout", type=int, default=32)
    ap.add_argument("--methods", default="adam,lbfgs,cma,random,grid")
    ap.add_argument("--path", default="circle")
    ap.add_argument("--controller", default="smctd")
    ap.add_argument("--payload", default="paper", help="scenario distribution preset")
    ap.add_argument("--t-final", type=float, default=None)
    ap.add_argument("--seeds", default="0,1,2,3,4")
    ap.add_argument("--seed", type=int, default=None, help="one seed (overrides --seeds)")
    ap.add_argument("--mc-n", type=int, default=256)
    ap.add_argument("--mc-seed", type=int, default=4242)
    ap.add_argument("--lr", type=float, default=None)
    ap.add_argument("--json", default=None, help="also write the rows here")
    args = ap.parse_args(argv)

    import jax.numpy as jnp
    import numpy as np

    import wmr_jax
    from tuning import RunOptions, Scenarios, Stopping, tune
    from tuning.tuners import get

    sys.path.insert(0, __import__("os").path.dirname(__file__))  # bench_seeds

    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    seeds = [args.seed] if args.seed is not None else [int(x) for x in args.seeds.split(",")]
    problem = wmr_jax.Problem.build(args.path, args.controller, t_final=args.t_final)
    rows = []
    for seed in seeds:
        scenarios = Scenarios(
            args.payload, n_train=args.scenarios, n_heldout=args.heldout, seed=seed
        )
        for m in methods:
            row = _one(args, problem, scenarios, m, get, tune, RunOptions, Stopping, np)
            row["seed"] = seed
            gains = row.pop("_gains")
            if args.mc_n:
                from bench_seeds import yardstick

                row.update(yardstick(gains, args.mc_n, args.mc_seed))
            rows.append(row)
            print(f"  {m} seed {seed}: done ({row['steps']} steps)", file=sys.stderr)
    print(
        f"{args.controller} on {args.path} (payload {args.payload}), {args.scenarios} train / "
        f"{args.heldout} held-out / {scenarios.test_size} test scenarios, budget "
        f"{args.budget_s:g} s per method (compile excluded), dtype {jnp.zeros(()).dtype}; "
        "test means over the scenarios that did not diverge"
    )
    print(
        f"{'method':8s}{'seed':>5s}{'steps':>7s}{'s/step':>8s}{'rollouts':>10s}{'wall s':>8s}"
        f"{'held-out':>10s}{'test avg':>10s}{'diverged':>9s}{'x better':>9s}{'TV':>7s}"
        f"{'MC mean':>9s}"
    )
    for r in rows:
        print(
            f"{r['method']:8s}{r['seed']:5d}{r['steps']:7d}{r['s_per_step']:8.3f}"
            f"{r['train_rollouts']:10d}{r['wall_s']:8.1f}{r['heldout_loss']:10.3f}"
            f"{r['test_avg_path_err_mm']:10.3f}{r['test_diverged']:9d}{r['improvement']:9.1f}"
            f"{r['torque_tv']:7.1f}{r.get('mc_mean_mm', float('nan')):9.3f}"
        )
    key = "mc_mean_mm" if args.mc_n else "test_avg_path_err_mm"
    what = f"MC {args.mc_n} (seed {args.mc_seed})" if args.mc_n else "test batch"
    print(f"over seeds {','.join(map(str, seeds))}: {what} mean avg path error [mm]")
    for m, (med, lo, hi, n) in _summary(rows, key).items():
        print(f"  {m:8s} median {med:.3f}  min {lo:.3f}  max {hi:.3f}  max/min {hi / lo:.2f} ({n})")
    print(f"default gains: test avg path error {rows[0]['default_avg_path_err_mm']:.3f} mm")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
