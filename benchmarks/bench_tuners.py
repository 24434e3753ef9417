"""Tuners at equal wall-clock on the same scenarios: adam, lbfgs, cma, random, grid.

    python benchmarks/bench_tuners.py [--budget-s 60] [--scenarios 16] [--heldout 32]
                                      [--methods adam,lbfgs,cma,random,grid] [--seed 0]

Every method runs in the same harness (tuning.optimize.run) on the same training, held-out
and test batches, with the same objective (smooth sat for tuning, hard sat for the
held-out selection and the test report). Compilation is excluded: each method is first
run once to compile and for six steps to measure its time per step (which sets the
held-out evaluation period to about 20 evaluations per budget); then it runs until the
wall-clock budget is spent (held-out evaluations included), with early stopping off
(patience = inf) so every method uses its whole budget. Adam's default step size is
constant after warm-up, so its schedule does not depend on a planned step count. Timings on a shared machine are noisy: read the table as a ranking.
"""
from __future__ import annotations

import argparse
import json
import sys
import time


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget-s", type=float, default=60.0)
    ap.add_argument("--scenarios", type=int, default=16)
    ap.add_argument("--heldout", type=int, default=32)
    ap.add_argument("--methods", default="adam,lbfgs,cma,random,grid")
    ap.add_argument("--path", default="circle")
    ap.add_argument("--controller", default="smctd")
    ap.add_argument("--payload", default="paper")
    ap.add_argument("--t-final", type=float, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--lr", type=float, default=None)
    ap.add_argument("--json", default=None, help="also write the rows here")
    args = ap.parse_args(argv)

    import numpy as np

    import tuning

    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    common = dict(path=args.path, controller=args.controller, payload=args.payload,
                  n_scenarios=args.scenarios, n_heldout=args.heldout, seed=args.seed,
                  t_final=args.t_final, progress=False, plots=False)
    extra = {} if args.lr is None else {"lr": args.lr}
    rows = []
    for m in methods:
        kw = dict(common, method=m, **(extra if m == "adam" else {}))
        t0 = time.perf_counter()
        tuning.tune(steps=1, eval_every=1, **kw)             # compile (excluded)
        t1 = time.perf_counter()
        w = tuning.tune(steps=6, eval_every=100, **kw)       # time per step, compiled
        per = max(float(np.median(np.diff(w.history[:, 4]))), 1e-3)
        eval_every = max(1, int(args.budget_s / per) // 20)   # ~20 held-out evaluations
        r = tuning.tune(steps=10**6, eval_every=eval_every, patience=10**6,
                        budget_s=args.budget_s, **kw)
        steps = int(args.budget_s / per)
        rep = r.report
        row = {"method": m, "steps": rep["steps_done"], "planned_steps": steps,
               "s_per_step": per, "compile_s": t1 - t0, "wall_s": rep["wall_clock_s"],
               "train_rollouts": rep["simulations"], "heldout_loss": rep["heldout_loss_tuned"],
               "test_avg_path_err_mm": rep["tuned"]["avg_path_err_mm"],
               "test_max_path_err_mm": rep["tuned"]["max_path_err_mm"],
               "default_avg_path_err_mm": rep["default"]["avg_path_err_mm"],
               "improvement": rep["improvement_factor"], "torque_tv": rep["tuned"]["torque_tv"]}
        rows.append(row)
        print(f"  {m}: done ({row['steps']} steps, {row['wall_s']:.1f} s)", file=sys.stderr)
    print(f"{args.controller} on {args.path} (payload {args.payload}), {args.scenarios} train / "
          f"{args.heldout} held-out / {args.heldout} test scenarios, budget {args.budget_s:g} s "
          f"per method (compile excluded), dtype {tuning.api.jnp.zeros(()).dtype}")
    print(f"{'method':8s}{'steps':>7s}{'s/step':>8s}{'rollouts':>10s}{'wall s':>8s}"
          f"{'held-out':>10s}{'test avg':>10s}{'test max':>10s}{'x better':>9s}{'TV':>9s}")
    for r in rows:
        print(f"{r['method']:8s}{r['steps']:7d}{r['s_per_step']:8.3f}{r['train_rollouts']:10d}"
              f"{r['wall_s']:8.1f}{r['heldout_loss']:10.3f}{r['test_avg_path_err_mm']:10.3f}"
              f"{r['test_max_path_err_mm']:10.3f}{r['improvement']:9.1f}{r['torque_tv']:9.1f}")
    print(f"default gains: test avg path error {rows[0]['default_avg_path_err_mm']:.3f} mm")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
