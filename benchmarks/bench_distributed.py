"""Scaling of ``wmr montecarlo`` from 1 to 2 processes on this machine (docs/distributed.md).

    PYTHONPATH=$PWD python benchmarks/bench_distributed.py [--n 4096 --t-final 10 --repeat 1]

Runs one study three ways, each in fresh processes (CPU, loopback coordinator, gloo):
1 process with 1 device, 1 process with 2 host devices (--host-devices 2), 2 processes with
1 device each; prints one table (wall, compile and chunk time, total and per-process RK4
substeps/s, and substeps per CPU-second of the chunk loops, which a loaded machine
distorts less than wall-clock rates) and compares the rows per-scenario results (exit 1
unless 2 processes give bit for bit the results of 1 process with 2 devices). On a 2-core
machine the total throughput stays flat: the processes share the same 2 cores.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _run(study, n_proc, host_devices, out, timeout):
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_", "XLA_FLAGS"))}
    env.update(PYTHONPATH=ROOT, JAX_PLATFORMS="cpu")
    port, procs, t0 = _port(), [], time.perf_counter()
    for i in range(n_proc):
        cmd = [sys.executable, "-m", "tuning", "montecarlo", *study, "--json", "--out", out]
        if host_devices > 1:
            cmd += ["--host-devices", str(host_devices)]
        if n_proc > 1:
            cmd += [
                "--coordinator",
                f"127.0.0.1:{port}",
                "--num-processes",
                str(n_proc),
                "--process-id",
                str(i),
            ]
        procs.append(
            subprocess.Popen(
                cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
            )
        )
    outs = []
    try:
        for p in procs:
            o, e = p.communicate(timeout=timeout)
            if p.returncode != 0:
                raise SystemExit(f"run failed ({n_proc} processes): {e.strip()[-500:]}")
            outs.append(o)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    wall = time.perf_counter() - t0
    s = json.loads([ln for ln in outs[0].splitlines() if ln.startswith("{")][-1])
    return wall, s["timing"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=4096)
    ap.add_argument("--t-final", type=float, default=10.0)
    ap.add_argument("--chunk", type=int, default=2048)
    ap.add_argument("--block", type=int, default=128)
    ap.add_argument("--repeat", type=int, default=1, help="runs per row (best is shown)")
    ap.add_argument("--timeout", type=float, default=1200)
    a = ap.parse_args(argv)
    study = [
        "--n",
        str(a.n),
        "--t-final",
        str(a.t_final),
        "--chunk",
        str(a.chunk),
        "--block",
        str(a.block),
        "--sens-n",
        "0",
        "--no-plots",
        "--no-progress",
    ]
    rows = (
        ("1 process, 1 device", 1, 1),
        ("1 process, 2 host devices", 1, 2),
        ("2 processes, 1 device each", 2, 1),
    )
    load = os.getloadavg()
    print(
        f"wmr montecarlo {' '.join(study)}; {os.cpu_count()} cores; "
        f"load average before: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}"
    )
    print(
        f"{'configuration':28s}{'wall s':>8s}{'compile s':>11s}{'chunks s':>10s}"
        f"{'M substeps/s':>14s}{'per process':>13s}{'per CPU-s':>11s}"
    )
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for k, (label, n_proc, dev) in enumerate(rows):
            best = None
            for r in range(a.repeat):
                out = os.path.join(tmp, f"row{k}-{r}")
                wall, t = _run(study, n_proc, dev, out, a.timeout)
                if best is None or t["chunks_s"] < best[1]["chunks_s"]:
                    best = (wall, t, out)
            wall, t, out = best
            rate = t["substeps_per_s"] / 1e6
            # CPU time of process 0's chunk loop, times the (symmetric) processes
            per_cpu = rate * t["chunks_s"] / (t["chunks_cpu_s"] * n_proc)
            print(
                f"{label:28s}{wall:8.1f}{t['compile_s']:11.1f}{t['chunks_s']:10.1f}"
                f"{rate:14.2f}{rate / n_proc:13.2f}{per_cpu:11.2f}",
                flush=True,
            )
            with np.load(os.path.join(out, "scenarios.npz")) as z:
                results.append({f: z[f] for f in z.files})
    same = [
        _compare(rows[i][0], results[i], rows[j][0], results[j])
        for i, j in ((2, 1), (2, 0), (1, 0))
    ]
    load = os.getloadavg()
    print(f"load average after: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    return 0 if same[0] else 1  # 2 processes = 1 process with as many devices


def _compare(la, a, lb, b) -> bool:
    """Print whether two rows' per-scenario results are bit-identical (else how far)."""
    bad = sorted(f for f in b if not np.array_equal(a.get(f), b[f], equal_nan=True))
    if not bad:
        print(f"{la} = {lb}: per-scenario results bit-identical")
        return True
    f = "avg_path_err_mm" if "avg_path_err_mm" in bad else bad[0]
    diff = a[f] != b[f]
    rel = float(np.max(np.abs(a[f][diff] - b[f][diff]) / np.abs(b[f][diff])))
    print(
        f"{la} vs {lb}: {int(diff.sum())} of {diff.size} scenarios differ in {f} "
        f"(max relative {rel:.1e}; fields: {', '.join(bad)})"
    )
    return False


if __name__ == "__main__":
    sys.exit(main())
