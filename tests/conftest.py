"""Shared fixtures. The suite runs in float32 (JAX's default) unless a test asks for x64
with the ``x64`` fixture (physics invariants are checked in float64)."""

import collections
import gc
import os

os.environ.setdefault("MPLBACKEND", "Agg")

import jax
import pytest


@pytest.fixture
def x64():
    with jax.enable_x64(True):
        yield


COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"


@pytest.fixture
def compiles():
    """A Counter of the XLA compilations during the test, by program name (e.g.
    "jit(_adam_step)"), from ``jax.monitoring``."""
    seen = collections.Counter()

    def listener(event, duration, **kw):
        if event == COMPILE_EVENT:
            seen[kw.get("fun_name", "?")] += 1

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        yield seen
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)


@pytest.fixture(autouse=True, scope="module")
def _free_compiled_programs():
    """Drop every compiled program after each test module. Each program holds ~50 memory
    mappings of JIT code; the suite compiles over a thousand, and a process may hold
    65530 (vm.max_map_count): LLVM then aborts the process ("Unable to allocate section
    memory"), which is how a full run ended at ~90 %."""
    yield
    jax.clear_caches()
    gc.collect()
