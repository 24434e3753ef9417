"""The tuner's step compiled while the evaluation program compiles (``wmr tune``'s cold
start: the two largest programs, compiled one after the other before, now side by side).

    join = background(lambda: first_step(tuner, placeholder_ctx, z0), "wmr-precompile")
    ...                    # the main thread: the reference torque TV (evaluation program)
    join()                 # before the harness's first step; re-raises the thread's error

The step of a tuner depends on the chatter budget's reference torque TV only through its
values (a traced argument), so ``placeholder`` stands in ones of the same shape, dtype and
placement, and one step of a tuner built on it (result discarded) compiles, or loads from
the persistent cache, exactly the program the real first step calls. JAX compiles and
runs programs from any thread; the traces kept across runs (``wmr_jax.xla.traces``) take a
lock for their misses.
"""

from __future__ import annotations

import threading
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from .objective import Data


def background(fn: Callable[[], object], name: str) -> Callable[[], object]:
    """Run ``fn()`` in a daemon thread now; returns a function that waits for it and
    returns its result, or raises in the caller's thread what ``fn`` raised."""
    box: dict = {}

    def work():
        try:
            box["out"] = fn()
        except BaseException as e:  # noqa: BLE001 - re-raised in the caller's thread
            box["error"] = e

    th = threading.Thread(target=work, name=name, daemon=True)
    th.start()

    def join():
        th.join()
        if "error" in box:
            raise box["error"]
        return box.get("out")

    return join


def placeholder(placed_batch, budget: bool) -> Data:
    """Training ``Data`` on ``placed_batch`` whose reference torque TV (with a budget) is
    ones, shaped, typed and placed as ``jnp.asarray`` of the evaluated one."""
    if not budget:
        return Data(placed_batch)
    dtype = np.asarray(placed_batch.scenario.tau_max).dtype
    return Data(placed_batch, jnp.ones((placed_batch.n,), dtype))


def first_step(tuner, ctx, z0) -> None:
    """One step of ``tuner`` built on ``ctx`` from ``z0`` (discarded): its programs
    compiled. ``ctx.sampler`` must be None (step 0 then trains on ``ctx.train``)."""
    method = tuner.build(ctx)
    jax.block_until_ready(method.step(method.init(np.asarray(z0)), 0)[1].z)


def wanted(steps: int) -> bool:
    """Whether to precompile: a run with steps to take, in one process (a run of several
    processes runs its sharded programs in lockstep, one at a time)."""
    return steps > 0 and jax.process_count() == 1
