"""The digest of the compiled closed loop: python benchmarks/hlo_digest.py [--batch N]

Compiles the benchmark's closed loop (SMC-TD, circle, the paper scenario, td = 0.1 s, 10
substeps, 5 s, vmapped over a batch) and prints the length and SHA-256 of XLA's optimised
program text with source metadata and the debug tables (paths, function names, source
lines) stripped. Run it in two checkouts (e.g. a git worktree of
an older main): equal digests mean the same compiled program, so any throughput difference
between them in ``bench_closed_loop.py`` is the machine's noise, not the code.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import re
import sys

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--batch", type=int, default=64)
args = ap.parse_args()
sys.path.insert(
    0, os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
)  # this checkout's code, not an installed copy

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

import wmr_jax  # noqa: E402
from wmr_jax.model import scenario as S  # noqa: E402

nominal = wmr_jax.RobotParams.drishti()
ref = wmr_jax.paths.get("circle").sample(nominal, 5.0, 0.1)
sc = S.paper()
scb = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (args.batch,) + x.shape), sc)
spec = wmr_jax.Spec.for_scenario(sc, controller="smctd", td=0.1, substeps=10, save=False)


def one(g, s):
    problem = wmr_jax.Problem.from_reference(ref, nominal, spec)
    return wmr_jax.closed_loop(problem, nominal, g, s).metrics


text = jax.jit(jax.vmap(one, in_axes=(None, 0))).lower(wmr_jax.gains(), scb).compile().as_text()
text = re.sub(r"metadata=\{[^}]*\}", "", text)
text = re.sub(r", source_file=[^,}]*|, source_line=\d+", "", text)
# the debug tables (file names, function names, stack frames) name the checkout's paths
# and source lines, not the program: dropped
lines = [ln for ln in text.splitlines() if not re.match(r'^\s*\d+ (\{file_name_id|")', ln)]
text = "\n".join(re.sub(r"stack_frame_id=\d+", "", ln) for ln in lines)
print(
    f"{'compiled closed loop, batch ' + str(args.batch):40s} {len(text):>9d} chars  "
    f"sha256 {hashlib.sha256(text.encode()).hexdigest()[:16]}"
)
