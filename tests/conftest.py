"""Shared fixtures. The suite runs in float32 (JAX's default) unless a test asks for x64
with the ``x64`` fixture (physics invariants are checked in float64).

Tiers: ``python -m pytest`` runs the default tier (``-m "not slow"`` in pyproject.toml);
``python -m pytest -m slow`` the slow one (notebooks, spawned processes, the peers, long
tuning runs); .ci/run runs both. The session uses JAX's persistent compilation cache in
``.pytest_cache/jax`` (``WMR_TEST_JAX_CACHE=DIR`` elsewhere, ``=off`` for none), so a
program compiled by an earlier module, tier or run is loaded instead of compiled again."""

import collections
import gc
import os

os.environ.setdefault("MPLBACKEND", "Agg")
# the wmr command caches compiled programs in the user's cache directory by default
# (wmr_jax.xla.compile_cache_setting): off for the tests and the processes they start,
# unless the caller chose a cache
if not os.environ.get("WMR_COMPILE_CACHE", "").strip():
    os.environ["WMR_COMPILE_CACHE"] = "off"

import jax
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_CACHE = os.environ.get("WMR_TEST_JAX_CACHE", os.path.join(ROOT, ".pytest_cache", "jax"))
if _CACHE != "off":
    jax.config.update("jax_compilation_cache_dir", _CACHE)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.3)


@pytest.fixture
def x64():
    with jax.enable_x64(True):
        yield


COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"


@pytest.fixture
def compiles():
    """A Counter of the XLA compilations during the test, by program name (e.g.
    "jit(_adam_step)"), from ``jax.monitoring``; the persistent cache is off meanwhile, so
    that every compilation is counted whatever an earlier test or run left there."""
    seen = collections.Counter()

    def listener(event, duration, **kw):
        if event == COMPILE_EVENT:
            seen[kw.get("fun_name", "?")] += 1

    was = jax.config.jax_enable_compilation_cache
    jax.config.update("jax_enable_compilation_cache", False)
    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        yield seen
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)
        jax.config.update("jax_enable_compilation_cache", was)


@pytest.fixture(autouse=True, scope="module")
def _free_compiled_programs():
    """Drop every compiled program after each test module. Each program holds ~50 memory
    mappings of JIT code; the suite compiles over a thousand, and a process may hold
    65530 (vm.max_map_count): LLVM then aborts the process ("Unable to allocate section
    memory"), which is how a full run ended at ~90 %."""
    yield
    jax.clear_caches()
    gc.collect()


@pytest.fixture(autouse=True)
def _restore_precision():
    """A test that runs a command in process (``--dtype``, reproduce's float64) sets JAX's
    x64 flag for the process: put it back, so no later test runs in the wrong dtype."""
    x64 = bool(jax.config.jax_enable_x64)
    yield
    if bool(jax.config.jax_enable_x64) != x64:
        jax.config.update("jax_enable_x64", x64)
