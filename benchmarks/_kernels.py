"""Per-kernel times of one call, from XLA's CPU runtime (shared by the ``--kernels``
profiles of bench_closed_loop.py and bench_main_job.py).

The process must start with ``--xla_cpu_enable_xprof_traceme`` in XLA_FLAGS; jax.profiler
then writes each kernel's time to a Perfetto JSON trace, summed here per kernel name.
"""

from __future__ import annotations

import collections
import glob
import gzip
import json
import os
import tempfile

import jax

# kernels and conditionals; not the loops, executions and Python frames holding them.
# "end: X" is a marker the runtime nests in each kernel X's event: not a kernel call.
SKIP = ("$", "ThunkExecutor", "Pjit", "CommonPjRt", "while", "end: ")


def profile(fn):
    """(fn()'s result, Counter of microseconds per kernel, Counter of calls per kernel)."""
    with tempfile.TemporaryDirectory() as d:
        with jax.profiler.trace(d, create_perfetto_trace=True):
            out = jax.block_until_ready(fn())
        paths = glob.glob(os.path.join(d, "**", "*trace.json.gz"), recursive=True)
        with gzip.open(paths[0]) as fh:  # the Perfetto trace (the other is xplane's)
            trace = json.load(fh)
    events = trace["traceEvents"] if isinstance(trace, dict) else trace
    dur, calls = collections.Counter(), collections.Counter()
    for e in events:
        if e.get("ph") == "X" and not e["name"].startswith(SKIP):
            dur[e["name"]] += e["dur"]
            calls[e["name"]] += 1
    return out, dur, calls


def copies(calls) -> int:
    """How many of the calls are copies."""
    return sum(c for k, c in calls.items() if k.startswith("copy"))
