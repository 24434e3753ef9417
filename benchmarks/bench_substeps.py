"""The training fidelity: RK4 substeps per control period vs accuracy and gradient cost.

    python benchmarks/bench_substeps.py [--gains G] [--substeps 10,5,4,2] [--reps 5]

For each number of substeps: the mean avg path error and torque TV of the default gains
(and of ``--gains G``, e.g. a ``wmr tune`` result) on the 32 test scenarios of
``wmr tune``'s seed 0 (hard saturation, the circle, 25.1 s), and the wall-clock of one
training gradient (value and gradient of the training loss on the 16 training scenarios,
the median of ``--reps`` calls after the compile). ``wmr tune`` trains at 4 substeps
(``Objective.train_substeps``) and evaluates at 10.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gains", default=None, help="a gains file to score beside the defaults")
    ap.add_argument("--substeps", default="10,5,4,2")
    ap.add_argument("--reps", type=int, default=5)
    args = ap.parse_args(argv)

    import jax
    import numpy as np

    import wmr_jax
    import wmr_jax.io
    from tuning.tuners import Objective
    from tuning.tuners.objective import Data, gains_loss
    from tuning.tuners.scenarios import Scenarios

    sets = {"default": wmr_jax.gains()}
    if args.gains:
        sets["tuned"] = wmr_jax.io.load_gains_file(args.gains)[0]
    base = wmr_jax.Problem.build(sat="hard")
    train, _, test = Scenarios(seed=0).batches(base.t_final)
    base = base.with_slots(train, test)
    obj = Objective(tv_budget=None, train_substeps=None)
    grad = jax.jit(jax.value_and_grad(lambda g, p, b: gains_loss(p, obj, g, b)))
    print(f"{'substeps':>8s}  " + "  ".join(f"{k + ' [mm]':>14s}{'TV':>8s}" for k in sets), end="")
    print(f"{'gradient [s]':>14s}")
    for k in (int(s) for s in args.substeps.split(",")):
        p = base.with_spec(substeps=k)
        cells = []
        for g in sets.values():
            m, _ = wmr_jax.evaluate(p.for_batch(test), g, test)
            cells.append(
                f"{np.mean(m['avg_path_err_mm']):14.4f}{np.mean(np.asarray(m['torque_tv'])):8.3f}"
            )
        pt, d = p.for_batch(train), Data(train)
        jax.block_until_ready(grad(sets["default"], pt, d))  # compile
        times = []
        for _ in range(args.reps):
            t0 = time.perf_counter()
            jax.block_until_ready(grad(sets["default"], pt, d))
            times.append(time.perf_counter() - t0)
        print(f"{k:8d}  " + "  ".join(cells) + f"{statistics.median(times):14.3f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
