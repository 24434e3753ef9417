"""Shared fixtures. The suite runs in float32 (JAX's default) unless a test asks for x64
with the ``x64`` fixture (physics invariants are checked in float64)."""

import gc
import os

os.environ.setdefault("MPLBACKEND", "Agg")

import jax
import pytest


@pytest.fixture
def x64():
    with jax.enable_x64(True):
        yield


@pytest.fixture(autouse=True, scope="module")
def _free_compiled_programs():
    """Drop every compiled program after each test module. Each program holds ~50 memory
    mappings of JIT code; the suite compiles over a thousand, and a process may hold
    65530 (vm.max_map_count): LLVM then aborts the process ("Unable to allocate section
    memory"), which is how a full run ended at ~90 %."""
    yield
    jax.clear_caches()
    gc.collect()
