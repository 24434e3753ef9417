"""Payload-scheduled gains (issue 25, item 4): scheduled vs fixed gains per payload class,
and the gradient (Adam) vs CMA-ES at equal wall-clock as the parameter count grows.

    python benchmarks/bench_schedule.py                       # default, ~10 min on 2 cores
    python benchmarks/bench_schedule.py --t-final 25.1 --budget-s 120 --seeds 0,1,2,3,4 \\
        --mc-n 256                                            # the full version (~2 h)

For every method (``wmr tune``'s Adam, the default tuner, and ``wmr tune --method cma``),
every K in --ks (15 K parameters; K = 1 is fixed gains, the default run's loss) and every
seed, ``tuning.scheduled.tune_schedule`` tunes for --budget-s seconds of the harness's
wall-clock (steps capped at --max-steps, early stopping off; held-out evaluations count
against the budget for both methods), after one untimed warm-up run per (method, K) so
that compilation is not part of the budget. Every result is judged on one Monte-Carlo
yardstick: --mc-n scenarios of the same distribution drawn with --mc-seed (as ``wmr
montecarlo --n N --seed S`` draws them), each with the gains at its own carried mass, hard
saturation; the mean avg path error overall and per payload class (--classes equal-width
classes of the payload mass range). Medians and [min, max] over seeds. One JSON line per
run goes to --jsonl. Timings on a shared machine are noisy.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time


def _args(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--ks", default="1,4,10", help="knots K (15 K parameters)")
    p.add_argument("--methods", default="adam,cma")
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--t-final", type=float, default=6.0, help="horizon [s] (25.1: the path's)")
    p.add_argument("--budget-s", type=float, default=20.0, help="tuning wall-clock per run")
    p.add_argument("--max-steps", type=int, default=400)
    p.add_argument("--mc-n", type=int, default=128)
    p.add_argument("--mc-seed", type=int, default=4242)
    p.add_argument("--classes", type=int, default=4)
    p.add_argument("--smooth", type=float, default=None, help="prior weight (default: the API's)")
    p.add_argument("--jsonl", default=None)
    return p.parse_args(argv)


def _yardstick(problem, scenarios, n, seed):
    """(the hard-saturation problem, the Monte-Carlo batch, its carried masses)."""
    import jax
    import numpy as np

    from tuning.tuners import schedule as S
    from wmr_jax.model import distributions as D

    dist = scenarios.resolve(problem.t_final)
    idx = D.index_array(np.arange(n))
    batch = D.sample(dist, jax.random.PRNGKey(seed), idx, scenarios.robot_params)[0]
    hard = problem.with_spec(sat="hard").with_slots(batch)
    return hard, batch, np.asarray(S.carried_mass(batch), float), dist.payload_mass


def _one(a, method, k, seed, problem, mc, warm=False):
    import numpy as np

    from tuning import scheduled, tuners
    from tuning.autotune import RunOptions, Scenarios
    from tuning.tuners import schedule as S

    stop = tuners.Stopping(
        steps=2 if warm else a.max_steps,
        eval_every=1 if warm else 5,
        patience=10**6,
        budget_s=None if warm else a.budget_s,
    )
    kw = {} if a.smooth is None else {"smooth": a.smooth}
    t0 = time.perf_counter()
    r = scheduled.tune_schedule(
        problem,
        Scenarios(seed=seed),
        knots=k,
        tuner=method,
        stopping=stop,
        run=RunOptions(progress=False, stress=None, plots=False),
        **kw,
    )
    hard, batch, mass, rng = mc
    m, st = S.evaluate_schedule(hard, r.schedule, batch)
    e = np.where(st == 0, m["avg_path_err_mm"], np.nan)
    edges = np.linspace(rng[0], rng[1], a.classes + 1)
    rows = S.by_class(mass, edges, {"e": e})
    return {
        "method": method,
        "k": k,
        "params": 15 * k,
        "seed": seed,
        "mc_mm": float(np.nanmean(e)),
        "diverged": int(np.sum(st != 0)),
        "classes": [[lo, hi, n, mm["e"]] for lo, hi, n, mm in rows],
        "steps": r.report["steps_done"],
        "sims": r.report["simulations"],
        "tune_s": r.report["wall_clock_s"],
        "total_s": time.perf_counter() - t0,
    }


def _default_row(a, mc):
    import numpy as np

    import wmr_jax
    from tuning.tuners import schedule as S

    hard, batch, mass, rng = mc
    m, st = wmr_jax.evaluate(hard.for_batch(batch), wmr_jax.gains(), batch)
    e = np.where(st == 0, m["avg_path_err_mm"], np.nan)
    edges = np.linspace(rng[0], rng[1], a.classes + 1)
    return float(np.nanmean(e)), [x[3]["e"] for x in S.by_class(mass, edges, {"e": e})], edges


def _med(xs):
    xs = [x for x in xs if x == x]
    if not xs:
        return "n/a"
    return f"{statistics.median(xs):.3f} [{min(xs):.3f}, {max(xs):.3f}]"


def _tables(a, runs, default):
    d_all, d_cls, edges = default
    ks = sorted({r["k"] for r in runs})
    methods = list(dict.fromkeys(r["method"] for r in runs))
    print(
        f"\nMC {a.mc_n} (seed {a.mc_seed}), mean avg path error [mm], median [min, max] over "
        f"seeds {a.seeds}; horizon {a.t_final} s, {a.budget_s:g} s of tuning per run\n"
    )
    print("| method | K | parameters | MC overall | steps | simulations |")
    print("|---|---|---|---|---|---|")
    print(f"| default gains | - | - | {d_all:.3f} | - | - |")
    for m in methods:
        for k in ks:
            rs = [r for r in runs if r["method"] == m and r["k"] == k]
            steps = statistics.median(r["steps"] for r in rs)
            sims = statistics.median(r["sims"] for r in rs)
            print(
                f"| {m} | {k} | {15 * k} | {_med([r['mc_mm'] for r in rs])} | {steps:g} | "
                f"{sims:g} |"
            )
    for m in methods:
        print(f"\nper payload class ({m}): mean avg path error [mm], median [min, max]\n")
        print("| payload [kg] | default | " + " | ".join(f"K = {k}" for k in ks) + " |")
        print("|---|---|" + "---|" * len(ks))
        for i in range(len(edges) - 1):
            cells = []
            for k in ks:
                rs = [r for r in runs if r["method"] == m and r["k"] == k]
                cells.append(_med([r["classes"][i][3] for r in rs]))
            print(
                f"| {edges[i]:.1f}-{edges[i + 1]:.1f} | {d_cls[i]:.3f} | "
                + " | ".join(cells)
                + " |"
            )


def main(argv=None):
    a = _args(argv)
    import wmr_jax
    from tuning.autotune import Scenarios

    problem = wmr_jax.Problem.build("circle", "smctd", t_final=a.t_final, sat="hard")
    mc = _yardstick(problem, Scenarios(), a.mc_n, a.mc_seed)
    default = _default_row(a, mc)
    ks = [int(x) for x in a.ks.split(",")]
    seeds = [int(x) for x in a.seeds.split(",")]
    runs = []
    t0 = time.perf_counter()
    for method in a.methods.split(","):
        for k in ks:
            tw = time.perf_counter()
            _one(a, method, k, seeds[0], problem, mc, warm=True)
            print(f"# warm-up {method} K={k}: {time.perf_counter() - tw:.1f} s", flush=True)
            for seed in seeds:
                r = _one(a, method, k, seed, problem, mc)
                runs.append(r)
                print(json.dumps(r), flush=True)
                if a.jsonl:
                    with open(a.jsonl, "a") as f:
                        f.write(json.dumps(r) + "\n")
    _tables(a, runs, default)
    print(f"\ntotal {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
