"""Tuner configurations over seeds, each judged on one Monte-Carlo yardstick.

    python benchmarks/bench_seeds.py --configs old,new,cma [--seeds 0,1,2,3,4]
                                     [--mc-n 256] [--mc-seed 4242] [--jsonl FILE]
                                     [--budgets 1.4,1.8,2.2,3.0] [--extra 'FLAGS']
    python benchmarks/bench_seeds.py --configs edge_ray,cma_eq --budget-from edge_ray

Every configuration runs ``tuning.tune`` (the configuration objects ``wmr tune`` builds
from its command line, with the changes the configuration names) for each seed in one
Python process (compiled programs are shared), then scores the tuned gains with the
yardstick of issue 25, ``wmr montecarlo --gains G --n 256 --seed 4242`` (the same
``tuning.studies.montecarlo`` study, hard saturation, the default distribution): the mean
avg path error over the scenarios that finished. One JSON line per run goes to ``--jsonl``
(partial results survive an interrupted sweep); the table gives per-seed values and the
median, min, max and max/min over seeds. Timings on a shared machine are noisy.

``--budget-from CONFIG``: CMA-ES at equal wall-clock (issue 39): ``cma_eq`` gets, per
seed, the tuning loop's wall-clock (report.json's ``wall_clock_s``, what ``wmr tune``
prints as "wall-clock") of CONFIG's run of the same seed in this invocation, instead of
``BUDGET_S``; list CONFIG before ``cma_eq``. The table then adds the median over seeds
of cma_eq's error over CONFIG's and the generations each ran.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import sys
import time

# this checkout's code, not an installed copy (a worktree benchmarks itself)
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def configs():
    """name -> (tune-kwargs transform). Each gets the ``wmr tune`` defaults first."""
    from tuning import tuners

    fixed = tuners.Adam(resample=0, ema=0.0, spike=1.5)  # the tuner before issue 25

    def old(cfg):  # the pre-issue-25 default: Adam on 16 fixed scenarios
        return dict(cfg, tuner=fixed, stopping=tuners.Stopping(steps=120))

    def new(cfg):  # this version's default (whatever wmr tune builds)
        return cfg

    def cma(cfg):  # CMA-ES as wmr tune --method cma runs it (early stopping)
        return dict(cfg, tuner=tuners.CMA(), stopping=tuners.Stopping())

    def cma_eq(cfg):  # CMA-ES for BUDGET_S seconds of tuning (or --budget-from), no early stop
        return dict(cfg, tuner=tuners.CMA(), stopping=_budget(cfg["_seed"]))

    def no_early(cfg):  # old Adam, all 120 steps scored, no early stopping
        return dict(cfg, tuner=fixed, stopping=tuners.Stopping(steps=120, patience=10**6))

    def no_guard(cfg):
        t = dataclasses.replace(fixed, spike=0)
        return dict(cfg, tuner=t, stopping=tuners.Stopping(steps=120))

    def rs_ema(cfg):  # fresh batch every step, averaged iterate, decaying step
        t = tuners.Adam(resample=1, ema=0.9, spike=2.0, lr_end=0.1, drift=0)
        return dict(cfg, tuner=t, stopping=tuners.Stopping(steps=120))

    def rs_only(cfg):  # fresh batch every step, no averaging
        t = tuners.Adam(resample=1, ema=0, spike=2.0, lr_end=0.1, drift=0)
        return dict(cfg, tuner=t, stopping=tuners.Stopping(steps=120))

    def rs_b(cfg):  # constant step after warm-up, guard at 3x the running loss
        t = tuners.Adam(resample=1, ema=0.9, spike=3.0, drift=0)
        return dict(cfg, tuner=t, stopping=tuners.Stopping(steps=120))

    def rs_c(cfg):  # a larger step, decaying to 0.3x
        t = tuners.Adam(lr=0.2, resample=1, ema=0.9, spike=3.0, lr_end=0.3, drift=0)
        return dict(cfg, tuner=t, stopping=tuners.Stopping(steps=120))

    def rs_e(cfg):  # the default with a cosine decay to 0.3x
        return dict(cfg, tuner=tuners.Adam(lr_end=0.3), stopping=tuners.Stopping(steps=120))

    def cma_rs(cfg):  # CMA-ES on a fresh batch every generation (CRN), the mean returned
        return dict(cfg, tuner=tuners.CMA(resample=1), stopping=tuners.Stopping())

    def rs_k4(cfg):  # the default with a fresh batch every 4 steps
        return dict(cfg, tuner=tuners.Adam(resample=4), stopping=tuners.Stopping(steps=120))

    def rs_k1(cfg):  # the default with a fresh batch every step
        return dict(cfg, tuner=tuners.Adam(resample=1), stopping=tuners.Stopping(steps=120))

    def long200(cfg):  # the default tuner for 200 steps
        return dict(cfg, tuner=tuners.Adam(), stopping=tuners.Stopping(steps=200))

    def sub4(cfg):  # the whole run (training, held-out, test) at 4 RK4 substeps, not 10
        return dict(cfg, problem=cfg["problem"].with_spec(substeps=4))

    def sub4_200(cfg):  # as sub4, 200 steps
        return dict(sub4(cfg), tuner=tuners.Adam(), stopping=tuners.Stopping(steps=200))

    def lr2(cfg):  # the default with twice the step size
        return dict(cfg, tuner=tuners.Adam(lr=0.2))

    def ema7(cfg):  # the default with a shorter iterate average (decay 0.7)
        return dict(cfg, tuner=tuners.Adam(ema=0.7))

    def ema7_b17(cfg):  # ema7 with a budget margin: train at 1.7x, judged against 1.8x
        return dict(ema7(cfg), objective=cfg["objective"]._replace(tv_budget=1.7))

    def adam(cfg):  # Adam() with its default steps and stopping (as wmr tune --method adam)
        return dict(cfg, tuner=tuners.Adam(), stopping=tuners.Stopping())

    def lrdec(cfg):  # the default with a cosine decay of the step to 0.2x
        return dict(cfg, tuner=tuners.Adam(lr_end=0.2))

    def b20(cfg):  # the default with a 2.0x chatter budget (how much the budget costs)
        return dict(cfg, objective=cfg["objective"]._replace(tv_budget=2.0))

    def n32(cfg):  # the default on training batches of 32
        return dict(cfg, scenarios=dataclasses.replace(cfg["scenarios"], n_train=32))

    def big64(cfg):  # a long run on batches of 64, decaying step: what the problem allows
        sc = dataclasses.replace(cfg["scenarios"], n_train=64)
        t = tuners.Adam(lr_end=0.2)
        return dict(cfg, scenarios=sc, tuner=t, stopping=tuners.Stopping(steps=240))

    def b64s40(cfg):  # fewer, larger steps: 40 steps on fresh batches of 64 (wall-clock)
        sc = dataclasses.replace(cfg["scenarios"], n_train=64)
        t = tuners.Adam(resample=1, ema=0.8)
        return dict(cfg, scenarios=sc, tuner=t, stopping=tuners.Stopping(steps=40))

    def b32s60(cfg):  # 60 steps on fresh batches of 32 every 2 steps
        sc = dataclasses.replace(cfg["scenarios"], n_train=32)
        t = tuners.Adam(resample=2, ema=0.85)
        return dict(cfg, scenarios=sc, tuner=t, stopping=tuners.Stopping(steps=60))

    def edge(mode):  # the default, then the search to the chatter budget's edge (issue 39)
        def t(cfg):
            return dict(cfg, stopping=dataclasses.replace(cfg["stopping"], edge=mode))

        return t

    return {
        "edge_ray": edge("ray"),
        "edge_travel": edge("travel"),
        "edge_off": edge("off"),
        "b64s40": b64s40,
        "b32s60": b32s60,
        "adam": adam,
        "lrdec": lrdec,
        "b20": b20,
        "n32": n32,
        "big64": big64,
        "ema7_b17": ema7_b17,
        "ema7": ema7,
        "lr2": lr2,
        "sub4": sub4,
        "sub4_200": sub4_200,
        "long200": long200,
        "rs_k1": rs_k1,
        "rs_k4": rs_k4,
        "cma_rs": cma_rs,
        "rs_e": rs_e,
        "rs_b": rs_b,
        "rs_c": rs_c,
        "old": old,
        "new": new,
        "cma": cma,
        "cma_eq": cma_eq,
        "no_early": no_early,
        "no_guard": no_guard,
        "rs_ema": rs_ema,
        "rs_only": rs_only,
    }


BUDGET_FROM: dict = {}  # seed -> seconds, for cma_eq with --budget-from (main)


def _budget(seed=None):
    import os

    from tuning import tuners

    s = BUDGET_FROM.get(seed) if BUDGET_FROM else float(os.environ["BUDGET_S"])
    if s is None:
        raise SystemExit(f"--budget-from: no run of seed {seed} before cma_eq")
    return tuners.Stopping(steps=10**6, patience=10**6, budget_s=float(s))


def base_config(seed: int, extra: list[str]):
    from tuning.cli import build_parser
    from tuning.cli.tune import build

    args = build_parser().parse_args(
        ["tune", "--seed", str(seed), "--out", "/tmp/unused", "--quiet", "--no-plots"] + extra
    )
    cfg = build(args)
    import os

    stress = cfg["run"].stress if os.environ.get("STRESS") == "1" else None
    return dict(cfg, run=dataclasses.replace(cfg["run"], out=None, stress=stress, progress=False))


def yardstick(gains, n: int, seed: int) -> dict:
    """``wmr montecarlo --gains G --n N --seed SEED`` as a study (no files)."""
    import jax

    import wmr_jax
    from tuning.studies import montecarlo as MC
    from wmr_jax.model import robot as R

    path = wmr_jax.Problem.build().t_final
    out = {}
    # mc_*: the yardstick of every figure before issue 36 (the paper preset as it was,
    # payloads up to 0.20 m ahead of the axle, tip-over unchecked); mc_default_*: today's
    # default distribution (placement narrowed to keep Drishti standing), tip-over and
    # traction checked in the loop
    for tag, dist, support in (
        ("mc", wmr_jax.Distribution(payload_px=(-0.30, 0.20)), None),
        ("mc_default", R.distribution(None), ()),
    ):
        study = MC.Study(
            gains=MC.gains_tuple(gains),
            n=n,
            seed=seed,
            dist=dataclasses.replace(dist, t_final=float(path)),
            dtype="float64" if jax.config.jax_enable_x64 else "float32",
            support=support,
        )
        s = MC.run_study(study, None, progress=False, sens_n=0, plots=False)
        out[f"{tag}_mean_mm"], out[f"{tag}_diverged"] = s["avg_path_err_mm"]["mean"], s["diverged"]
    return out


def trajectory(res, cfg, n: int, every: int) -> list:
    """The iterates at steps 0, every, 2 every, ... scored on ``n`` fresh scenarios of the
    tuning distribution (indices from 10**6, hard saturation): the population loss the
    training and held-out losses estimate. Rows: step, train, held-out, fresh-n loss."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    import wmr_jax
    from tuning.tuners.objective import value

    sc = cfg["scenarios"]
    problem = cfg["problem"].with_spec(sat="hard")
    dist = sc.resolve(problem.t_final)
    key = wmr_jax.model.distributions.index_array(np.arange(10**6, 10**6 + n))
    batch = wmr_jax.model.distributions.sample(dist, jax.random.PRNGKey(sc.seed), key)[0]
    problem = problem.with_slots(batch).for_batch(batch)
    param = cfg["search"].parameterization(problem.spec.controller)
    obj = cfg["objective"]
    m0, st0 = wmr_jax.evaluate(problem, param.base, batch)
    names = res.report["config"]["search"]["names"]
    rows = []
    for r in res.history[:: max(1, every)]:  # history columns 7..: the gains (names)
        g = param.base._asdict()
        for key in ("lam", "psi", "eps"):
            cols = [7 + i for i, nm in enumerate(names) if nm.startswith(key)]
            g[key] = jnp.asarray(r[cols], g[key].dtype)
        m, st = wmr_jax.evaluate(problem, wmr_jax.Gains(**g), batch)
        tv = float(np.mean(m["torque_tv"]) / np.mean(m0["torque_tv"]))
        rows.append([float(r[0]), float(r[1]), float(r[2]), value(obj, m, st, m0["torque_tv"]), tv])
    return rows


def one(name, transform, seed, extra, mc_n, mc_seed, traj=0) -> dict:
    from tuning import tune

    cfg = dict(base_config(seed, extra), _seed=seed)
    cfg = {k: v for k, v in transform(cfg).items() if k != "_seed"}
    t0 = time.perf_counter()
    res = tune(**cfg)
    wall = time.perf_counter() - t0
    rep = res.report
    hist = res.history
    best = rep["heldout_loss_tuned"]
    tv_d = rep["test_default"]["torque_tv"]["mean"]
    tv_t = rep["test_tuned"]["torque_tv"]["mean"]
    row = {
        "config": name,
        "seed": seed,
        "steps_done": rep["steps_done"],
        "stop": rep["stop_reason"],
        "best_heldout": best,
        "best_step": _best_step(hist, best),
        "tune_s": rep["wall_clock_s"],
        "budget_s": cfg["stopping"].budget_s,
        "total_s": wall,
        "test_factor": rep["improvement"]["factor"],
        "test_tv_ratio": tv_t / tv_d,
        "budget": rep.get("budget"),
        "edge": rep.get("edge"),
    }
    if rep.get("stress"):
        w = rep["stress"]["worst"]
        row.update(stress_worst=w["name"], stress_factor=w["factor"], stress_tv=w["tv_ratio"])
    row.update(yardstick(res.gains, mc_n, mc_seed))
    row["history"] = res.history[:, :4].tolist()
    if traj:
        row["trajectory"] = trajectory(res, cfg, traj, 5)
    return row


def _best_step(hist, best):
    import numpy as np

    col = hist[:, 2]
    hit = np.flatnonzero(np.isclose(col, best))
    return int(hist[hit[0], 0]) if hit.size else -1


def table(rows):
    by = {}
    for r in rows:
        by.setdefault(r["config"], []).append(r)
    head = f"{'config':10s}{'seeds':>8s}  per-seed MC mean [mm]" + " " * 24 + "median  max/min"
    out = [head + "  test TV/default  held-out TV/budget"]
    for name, rs in by.items():
        v = [r["mc_mean_mm"] for r in rs]
        v2 = " ".join(f"{r.get('mc_default_mean_mm', float('nan')):6.3f}" for r in rs)
        seeds = ",".join(str(r["seed"]) for r in rs)
        per = " ".join(f"{x:6.3f}" for x in v)
        tv = [r["test_tv_ratio"] for r in rs]
        ho = [(r.get("budget") or {}).get("heldout_over_budget") for r in rs]
        ho_s = " ".join("n/a" if x is None else f"{x:.3f}" for x in ho)
        out.append(
            f"{name:10s}{seeds:>8s}  {per:44s}{statistics.median(v):7.3f}{max(v) / min(v):8.2f}"
            f"  {min(tv):.2f}-{max(tv):.2f}       {ho_s}"
        )
        v2s = [r["mc_default_mean_mm"] for r in rs if "mc_default_mean_mm" in r]
        if v2s:
            out.append(f"{'  default':10s}{'':8s}  {v2:44s}{statistics.median(v2s):7.3f}")
    return "\n".join(out)


def equal_time(rows, ref: str) -> str:
    """``--budget-from``: per seed, cma_eq's error over ``ref``'s at ``ref``'s wall-clock."""
    a = {r["seed"]: r for r in rows if r["config"] == ref}
    c = {r["seed"]: r for r in rows if r["config"] == "cma_eq" and r["seed"] in a}
    out = [f"{'seed':>4s}{'W [s]':>8s}{ref + ' mm':>14s}{'cma mm':>9s}{'ratio':>7s}{'gens':>6s}"]
    out[0] += f"{'TV ' + ref:>14s}{'TV cma':>8s}"
    ratios = []
    for s, r in sorted(c.items()):
        ratios.append(r["mc_mean_mm"] / a[s]["mc_mean_mm"])
        out.append(
            f"{s:4d}{r['budget_s']:8.1f}{a[s]['mc_mean_mm']:14.3f}{r['mc_mean_mm']:9.3f}"
            f"{ratios[-1]:7.3f}{r['steps_done']:6d}{a[s]['test_tv_ratio']:14.2f}"
            f"{r['test_tv_ratio']:8.2f}"
        )
    if ratios:
        out.append(f"median cma/{ref}: {statistics.median(ratios):.3f}, min {min(ratios):.3f}")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", default="old,new,cma")
    ap.add_argument("--seeds", default="0,1,2,3,4")
    ap.add_argument("--mc-n", type=int, default=256)
    ap.add_argument("--mc-seed", type=int, default=4242)
    ap.add_argument("--jsonl", default=None)
    ap.add_argument("--traj", type=int, default=0, help="score iterates on N fresh scenarios")
    ap.add_argument(
        "--budget-from",
        default=None,
        help="cma_eq gets, per seed, this config's tuning wall-clock (listed before it)",
    )
    ap.add_argument("--extra", default="", help="extra wmr tune flags, e.g. '--train-sat smooth'")
    ap.add_argument(
        "--budgets",
        default=None,
        help="chatter budgets, e.g. 1.4,1.8,2.2,3.0: every config at each (--tv-budget B), "
        "rows named config@B (docs/tuning.md, the budget sets the floor)",
    )
    args = ap.parse_args(argv)
    from tuning.cli.common import host_devices

    with host_devices(None, default=2):  # as wmr tune on this machine
        import jax

        jax.local_device_count()
    known = configs()
    rows = []
    budgets = [None] if args.budgets is None else args.budgets.split(",")
    names, seeds = args.configs.split(","), [int(s) for s in args.seeds.split(",")]
    if args.budget_from:  # seed by seed: each cma_eq right after the run it is timed by
        runs = [(n, b, s) for b in budgets for s in seeds for n in names]
    else:
        runs = [(n, b, s) for b in budgets for n in names for s in seeds]
    for name, b, seed in runs:
        extra = args.extra.split() + ([] if b is None else ["--tv-budget", b])
        row = one(name, known[name], seed, extra, args.mc_n, args.mc_seed, args.traj)
        if b is not None:
            row["config"] = f"{name}@{b}"
        rows.append(row)
        if name == args.budget_from:
            BUDGET_FROM[seed] = row["tune_s"]
        short = {k: v for k, v in row.items() if k not in ("history", "trajectory")}
        print(json.dumps(short), file=sys.stderr, flush=True)
        if args.jsonl:
            with open(args.jsonl, "a") as f:
                f.write(json.dumps(row) + "\n")
    print(table(rows))
    if args.budget_from:
        print(equal_time(rows, args.budget_from))
    return 0


if __name__ == "__main__":
    sys.exit(main())
