"""The cold start with and without the tuner's step compiled in a background thread
(tuning/tuners/precompile.py): python benchmarks/bench_precompile.py [--rounds N]

Each round runs two fresh processes with no compile cache (``WMR_COMPILE_CACHE=off``),
off then on: the default problem's ``setup`` (``z0=None``: no thread; ``z0``: the step
compiles in a thread while the reference torque TV's evaluation program compiles), its
``join()``, then the first training step. Prints, per run, the seconds from setup's
start to setup's end, to the join and to the end of the first step, the process's CPU
seconds and the first training loss (the same both ways). Timings on a shared machine
are noisy: alternate, and say the load.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def one(mode: str) -> str:
    sys.path.insert(0, ROOT)
    from tuning.cli.common import host_devices

    with host_devices(None, default=2):  # as wmr tune on this machine
        import jax

        jax.local_device_count()
    import numpy as np

    import tuning.autotune as A
    from tuning.tuners.batches import setup

    sc, tuner = A.Scenarios(), A.get_tuner("adam")
    problem = A.default_problem(sc)
    param = A.Search().parameterization(problem.spec.controller)
    z0 = np.asarray(param.from_gains(param.base))
    t0, c0 = time.perf_counter(), time.process_time()
    out = setup(problem, sc, tuner, A.Objective(), param, 120, z0=z0 if mode == "on" else None)
    t_setup = time.perf_counter() - t0
    out[-1]()  # join
    t_join = time.perf_counter() - t0
    method = tuner.build(out[0])
    _, info = method.step(method.init(z0), 0)
    t_step = time.perf_counter() - t0
    return (
        f"{mode:>4s}{t_setup:10.2f}{t_join:10.2f}{t_step:12.2f}"
        f"{time.process_time() - c0:8.2f}{info.train:14.6f}"
    )


def main(argv) -> None:
    if argv[:1] == ["--one"]:
        print("RESULT " + one(argv[1]))
        return
    rounds = int(argv[argv.index("--rounds") + 1]) if "--rounds" in argv else 3
    env = dict(os.environ, WMR_COMPILE_CACHE="off")
    print(f"{'mode':>4s}{'setup':>10s}{'joined':>10s}{'first step':>12s}{'cpu':>8s}{'loss':>14s}")
    for _ in range(rounds):
        for mode in ("off", "on"):
            cmd = [sys.executable, os.path.abspath(__file__), "--one", mode]
            res = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True)
            line = next(x for x in res.stdout.splitlines() if x.startswith("RESULT "))
            print(line[len("RESULT ") :], flush=True)
    print("load average:", " ".join(f"{x:.2f}" for x in os.getloadavg()))


if __name__ == "__main__":
    main(sys.argv[1:])
