"""benchmarks/_hlo.py (``bench_main_job.py --hlo``) attributes a compiled program's HLO
instructions to the Python functions that emitted them: checked on a program whose two
functions emit known, separate work."""

import os
import sys

import jax
import jax.numpy as jnp
from jax import lax

sys.path.insert(
    0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks")
)
import _hlo  # noqa: E402


def _loop_part(x):
    return lax.fori_loop(0, 3, lambda i, v: jnp.tanh(v) * 1.5 + 0.25, x)


def _sort_part(x):
    return jnp.sort(x)


def test_instructions_are_attributed_to_their_functions():
    def program(x):
        return _sort_part(_loop_part(x))

    text = jax.jit(program).lower(jnp.ones(8)).compile().as_text()
    every, unfused = _hlo.by_source(text)
    here = os.path.basename(__file__)
    assert every[f"{here}:_sort_part"] >= 1
    assert every[f"{here}:_loop_part.<locals>.<lambda>"] >= 3  # tanh, multiply, add of the body
    # every counted instruction carries a frame of this file (nothing else traced it)
    assert all(k.startswith(here + ":") for k in every)
    assert all(unfused[k] <= every[k] for k in every)
    framed = sum(1 for line in text.splitlines() if " = " in line and "stack_frame_id=" in line)
    assert sum(every.values()) == framed
