"""Where the main job's time goes: python benchmarks/bench_main_job.py [wmr tune flags]

``--fresh N``: instead, run ``wmr tune --out TMP --quiet [flags]`` in 2 N fresh processes
sharing one private compile cache (``WMR_COMPILE_CACHE``): N cold (the cache emptied
before each) then N warm (the cache the last cold run filled), and print the median of
each of the run's time budget (report.json's ``time_budget``: seconds per phase, "startup"
(the process before ``tune``: interpreter, imports) first, and the share of the wall-clock
from the process's start to the report they account for) and of the process's wall-clock
(to its exit).

Runs ``wmr tune --out TMP --quiet`` (the default problem unless flags are given) once, in
this process and cold (nothing compiled before it), and prints a table: the wall time,
the phases of ``tuning.autotune`` (reference torque TV, tuning loop, test evaluations,
stress report, files and figures), and XLA's compile time per program, the small
programs of eager jnp operations summed in one
row (docs/performance_log.md#the-main-jobs-small-programs-2026-12-17). One run
per process: a second run in the same process would find everything compiled.

``--hlo``: also count the optimized HLO instructions of the programs that take longest
to compile, per Python function that emitted them (benchmarks/_hlo.py): what the
compiler's time is spent on.

``--kernels``: instead, profile the third training step of a 3-step run (XLA's CPU
kernel timings through jax.profiler, as ``bench_closed_loop.py --kernels``): how many
kernel calls one step executes, and the kernels that take longest. The profiler's own
cost makes that step much slower; the call counts are what it is for.
"""

from __future__ import annotations

import collections
import os
import shutil
import sys
import tempfile
import time

T0 = time.perf_counter()
KERNELS = "--kernels" in sys.argv
HLO = "--hlo" in sys.argv
if KERNELS:  # before jax starts: XLA's CPU runtime then reports each kernel to the profiler
    os.environ["XLA_FLAGS"] = os.environ.get("XLA_FLAGS", "") + " --xla_cpu_enable_xprof_traceme"

import jax  # noqa: E402
from jax._src import compiler  # noqa: E402 - private: the one place every compile passes

import tuning.autotune as A  # noqa: E402
from tuning import report as R  # noqa: E402
from tuning.cli import main as cli_main  # noqa: E402

BIG_S = 0.5  # programs compiling longer than this get a row of their own
compiles = collections.defaultdict(lambda: [0, 0.0])  # program name -> [count, seconds]
hlo_text = {}  # program name -> optimized HLO text (--hlo)
phases = []  # (label, seconds)


def _count_compiles():
    orig = compiler.compile_or_get_cached

    def timed(backend, computation, *a, **k):
        t = time.perf_counter()
        out = orig(backend, computation, *a, **k)
        op = getattr(computation, "operation", None)
        name = str(op.attributes["sym_name"]).strip('"') if op is not None else "?"
        dt = time.perf_counter() - t
        compiles[name][0] += 1
        compiles[name][1] += dt
        if HLO and dt >= BIG_S and name not in hlo_text:  # only the programs _hlo_rows shows
            hlo_text[name] = out.hlo_modules()[0].to_string()
        return out

    compiler.compile_or_get_cached = timed


def _time_phases():
    for mod, name, label in (
        (A, "setup", "setup: batches, reference torque TV"),
        (A, "run_harness", "tuning loop (compile + steps + held-out)"),
        (A, "_test_metrics", "test evaluations"),
        (A, "_stress", "stress report"),
        (R, "write_all", "files and figures"),
    ):
        fun = getattr(mod, name)

        def timed(*a, _fun=fun, _label=label, **k):
            t = time.perf_counter()
            out = _fun(*a, **k)
            phases.append((_label, time.perf_counter() - t))
            return out

        setattr(mod, name, timed)


def _profile_third_step(top: int = 12):
    import _kernels

    from tuning.tuners import gradient as G

    step, calls = G._adam_step, [0]

    def profiled(*a, **k):
        calls[0] += 1
        if calls[0] != 3:
            return step(*a, **k)
        out, dur, n = _kernels.profile(lambda: step(*a, **k))
        print(f"one training step: {sum(n.values())} kernel calls of {len(n)} kernels")
        print(f"  of them copies: {_kernels.copies(n)} calls")
        for name, us in dur.most_common(top):
            print(f"  {name[:50]:<50}{us / 1e3:>9.2f} ms {n[name]:>8} calls")
        return out

    G._adam_step = profiled


def _hlo_rows(top: int = 12):
    import _hlo

    for name, (_, s) in sorted(compiles.items(), key=lambda kv: -kv[1][1]):
        if s < BIG_S or name not in hlo_text:
            continue
        every, unfused = _hlo.by_source(hlo_text[name])
        n_all = sum(1 for line in hlo_text[name].splitlines() if " = " in line)
        print(f"{name}: {n_all} HLO instructions, {sum(every.values())} with a source frame")
        print(f"  {'emitted by':<50}{'all':>8}{'unfused':>9}")
        for src, n in every.most_common(top):
            print(f"  {src[:50]:<50}{n:>8}{unfused[src]:>9}")


def _fresh_run(argv, cache, out) -> dict:
    """One ``wmr tune`` in a fresh process: its wall-clock and report.json's time budget."""
    import json
    import subprocess

    env = dict(os.environ, WMR_COMPILE_CACHE=cache)
    cmd = [sys.executable, "-m", "tuning", "tune", "--out", out, "--force", "--quiet", *argv]
    t = time.perf_counter()
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL, cwd=root)
    wall = time.perf_counter() - t
    with open(os.path.join(out, "report.json")) as f:
        return dict(json.load(f)["time_budget"], process_s=wall)


def fresh(n: int, argv) -> None:
    """``--fresh N``: the median time budget of N cold and N warm fresh processes."""
    import statistics

    tmp = tempfile.mkdtemp(prefix="wmr-bench-main-")
    cache, out, runs = os.path.join(tmp, "cache"), os.path.join(tmp, "run"), {}
    try:
        for kind in ("cold", "warm"):
            for _ in range(n):
                if kind == "cold":
                    shutil.rmtree(cache, ignore_errors=True)
                runs.setdefault(kind, []).append(_fresh_run(argv, cache, out))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    names = list(dict.fromkeys(k for rs in runs.values() for r in rs for k in r["phases"]))
    print(f"wmr tune {' '.join(argv)}: median of {n} fresh processes each")
    print(f"{'seconds':<28}{'cold':>9}{'warm':>9}")

    def row(label, get):
        vals = [statistics.median(get(r) for r in runs[k]) for k in ("cold", "warm")]
        print(f"{label:<28}" + "".join(f"{v:>9.2f}" for v in vals))

    row("process wall-clock", lambda r: r["process_s"])
    row("budget's wall-clock", lambda r: r["wall_s"])  # with startup: the process's
    for name in names:
        row("  " + name, lambda r, _n=name: r["phases"].get(_n, 0.0))
    row("share accounted", lambda r: r["accounted"])
    row("share of process", lambda r: sum(r["phases"].values()) / r["process_s"])


def main(argv):
    if "--fresh" in argv:
        i = argv.index("--fresh")
        return fresh(int(argv[i + 1]), argv[:i] + argv[i + 2 :])
    argv = [a for a in argv if a != "--hlo"]
    if KERNELS:
        argv = [a for a in argv if a != "--kernels"] + ["--steps", "3", "--no-stress"]
        _profile_third_step()
    _count_compiles()
    _time_phases()
    t_import = time.perf_counter() - T0
    out = tempfile.mkdtemp(prefix="wmr-bench-main-")
    sys.argv = ["wmr", "tune", "--out", os.path.join(out, "run"), "--quiet", *argv]
    t = time.perf_counter()
    try:
        cli_main()
    finally:
        shutil.rmtree(out, ignore_errors=True)
    wall = time.perf_counter() - t
    print(f"jax {jax.__version__}, {jax.device_count()} device(s); wmr tune {' '.join(argv)}")
    print(f"{'measurement':<52}{'value':>10}")
    print(f"{'imports (jax, wmr_jax, tuning)':<52}{t_import:>9.1f}s")
    print(f"{'wmr tune, in process':<52}{wall:>9.1f}s")
    labels = [p[0] for p in phases]
    for label in dict.fromkeys(labels):
        s = sum(v for lab, v in phases if lab == label)
        n = labels.count(label)
        print(f"{'  ' + label + (f' (x{n})' if n > 1 else ''):<52}{s:>9.1f}s")
    small = [(n, c, s) for n, (c, s) in compiles.items() if s < BIG_S]
    total = sum(s for _, s in compiles.values())
    print(f"{'XLA compile, all programs':<52}{total:>9.1f}s")
    for name, (c, s) in sorted(compiles.items(), key=lambda kv: -kv[1][1]):
        if s >= BIG_S:
            print(f"{'  ' + name + (f' (x{c})' if c > 1 else ''):<52}{s:>9.1f}s")
    n_small = sum(c for _, c, _ in small)
    label = f"  {len(small)} other programs, {n_small} compiles"
    print(f"{label:<52}{sum(s for *_, s in small):>9.1f}s")
    if HLO:
        _hlo_rows()


if __name__ == "__main__":
    main(sys.argv[1:])
