"""Opt-in XLA CPU flags: ``wmr_jax.xla.configure()`` before the first JAX computation.

``configure()`` selects XLA's classic CPU emitters (``CPU_FLAGS``:
``--xla_cpu_use_fusion_emitters=false``) instead of the fusion emitters. It is not applied
by default (the closed loop carries its state as a tuple of scalars and passes the torque
into the RK4 stages through a barrier, so it does not need them); it is kept
for experiments and the benchmark (docs/performance.md, "Measurements formerly in
docstrings", has why).

Flags only take effect if set before JAX creates its CPU backend (the first computation).
A flag the user already set in ``XLA_FLAGS`` is left alone; ``WMR_JAX_NO_XLA_FLAGS=1``
makes ``configure`` a no-op.

``enable_compile_cache(DIR)`` turns on JAX's persistent compilation cache: a second run of
the same job loads its compiled programs instead of compiling them
(docs/performance_log.md#compile-time-and-the-caches). The ``wmr`` command turns it on by
default in ``default_cache_dir()`` (``$XDG_CACHE_HOME/wmr-jax``, else ``~/.cache/wmr-jax``),
bounded in size, in two subfolders it makes and marks (``_cache.py``: the folder itself and
any file it holds are never touched); ``compile_cache_setting()`` reads
``WMR_COMPILE_CACHE`` (a directory, or ``0``/``off`` for none) and
``WMR_COMPILE_CACHE_MAX_MB`` (the bound, default ``DEFAULT_MAX_MB``; docs/tuning.md,
"Compilation cache").

``host_devices(n)`` splits the CPU into ``n`` JAX devices (XLA's
``--xla_force_host_platform_device_count``), before JAX starts: ``evaluate`` and the tuner
then spread a batch over them (``wmr tune`` does this by default with 2 devices;
docs/performance_log.md#the-main-job).
"""

from __future__ import annotations

import os

CPU_FLAGS = {"xla_cpu_use_fusion_emitters": "false"}
NOT_SET = ("0", "n", "no", "f", "false", "off")  # WMR_JAX_NO_XLA_FLAGS values that do not set it


def configure(environ=os.environ) -> str:
    """Append ``CPU_FLAGS`` to ``XLA_FLAGS`` (those not already given); returns the value."""
    current = environ.get("XLA_FLAGS", "")
    if environ.get("WMR_JAX_NO_XLA_FLAGS", "").strip().lower() not in ("", *NOT_SET):
        return current
    extra = [f"--{k}={v}" for k, v in CPU_FLAGS.items() if f"--{k}" not in current]
    if extra:
        environ["XLA_FLAGS"] = " ".join([current, *extra]).strip()
    return environ.get("XLA_FLAGS", "")


DEFAULT_MAX_MB = 512  # the bound of the CLI's default cache (compiled + traced programs)
OFF = ("0", "off", "false", "no", "none")


def default_cache_dir(environ=os.environ) -> str:
    """``$XDG_CACHE_HOME/wmr-jax`` when XDG_CACHE_HOME is set (and absolute), else
    ``~/.cache/wmr-jax``."""
    xdg = environ.get("XDG_CACHE_HOME", "")
    base = xdg if os.path.isabs(xdg) else os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "wmr-jax")


def compile_cache_setting(environ=os.environ) -> tuple[str | None, int]:
    """(directory or None, bound in bytes) of the CLI's compilation cache, from
    ``WMR_COMPILE_CACHE`` (unset or empty: ``default_cache_dir()``; 0/off/false/no/none:
    no cache; else a directory) and ``WMR_COMPILE_CACHE_MAX_MB`` (a positive number of
    MiB; default ``DEFAULT_MAX_MB``). ValueError for a bad bound."""
    raw = environ.get("WMR_COMPILE_CACHE", "").strip()
    mb = environ.get("WMR_COMPILE_CACHE_MAX_MB", "").strip() or str(DEFAULT_MAX_MB)
    try:
        max_mb = float(mb)
    except ValueError:
        max_mb = -1.0
    if not max_mb > 0 or max_mb == float("inf"):
        raise ValueError(f"WMR_COMPILE_CACHE_MAX_MB must be a positive number of MiB, got {mb!r}")
    if raw.lower() in OFF:
        return None, int(max_mb * 2**20)
    return (raw or default_cache_dir(environ)), int(max_mb * 2**20)


def _has_filelock() -> bool:
    try:
        import filelock  # noqa: F401

        return True
    except ImportError:
        return False


def enable_compile_cache(
    path: str, min_compile_s: float = 0.1, max_bytes: int | None = None
) -> str:
    """Use the folder ``path`` (created if missing) for JAX's persistent compilation cache,
    for every program that takes at least ``min_compile_s`` to compile, and for the stored
    traces; returns the absolute path. The folder itself is never used: JAX's compiled
    programs go to ``path/compiled``, the traced programs of
    ``wmr_jax.xla.traces.reusable`` functions to ``path/stored-traces``, subfolders this
    makes and marks (``wmr_jax.xla._cache``; ValueError naming WMR_COMPILE_CACHE for a
    subfolder of that name it did not make, or a symlink). ``max_bytes`` bounds them
    (None: unbounded): three quarters go to JAX's compiled programs, a quarter to the
    traces, each pruned to its share when the cache is opened (the least recently written
    entries first, only entries named as JAX or the store names them, never through a
    link); with the ``filelock`` package, JAX also evicts its least recently used entries
    while it runs (``jax_compilation_cache_max_size``, which without ``filelock`` makes
    JAX refuse to read the cache, so it is only set then).

    Call before the first compilation. The cache key covers the program, the JAX/jaxlib
    versions, the backend and the XLA flags, so a changed model recompiles. An entry
    that JAX rejects on reload (on CPU, some hosts take LLVM tuning attributes for CPU
    features: docs/performance.md) is only recompiled, never wrong."""
    import jax

    from wmr_jax.xla import _cache, traces

    if not isinstance(path, str) or not path.strip():
        raise ValueError(f"WMR_COMPILE_CACHE must be a directory path, got {path!r}")
    path = os.path.abspath(os.path.expanduser(path))
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as e:
        raise ValueError(
            f"WMR_COMPILE_CACHE: cannot use {path!r} as the compile cache: {e.strerror or e}"
        ) from None
    compiled = _cache.own_folder(path, _cache.COMPILED)
    trace_dir = _cache.own_folder(path, _cache.TRACES)
    big = float("inf")  # unbounded: only planted links and special files are removed
    shares = (big, big) if max_bytes is None else (int(max_bytes) * 3 // 4, int(max_bytes) // 4)
    _cache.prune(compiled, shares[0], _cache.COMPILED_NAMES)
    _cache.prune(trace_dir, shares[1], _cache.TRACE_NAMES)
    jax.config.update("jax_compilation_cache_dir", compiled)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_s))
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    if max_bytes is not None and _has_filelock():
        _cache.safe_jax_lockfile(compiled)
        jax.config.update("jax_compilation_cache_max_size", int(max_bytes) * 3 // 4)
    traces.enable(trace_dir)  # and the traced programs (traces.py)
    return path


HOST_DEVICES_FLAG = "--xla_force_host_platform_device_count"


def host_devices(n: int, environ=os.environ) -> str:
    """Ask XLA for ``n`` CPU devices (replacing a count already in ``XLA_FLAGS``); returns
    the new ``XLA_FLAGS``. Takes effect only if JAX has not yet started its CPU backend
    (the first computation); check ``jax.local_device_count()`` afterwards."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"the number of host devices must be a positive integer, got {n!r}")
    flags = [f for f in environ.get("XLA_FLAGS", "").split() if HOST_DEVICES_FLAG not in f]
    environ["XLA_FLAGS"] = " ".join(flags + [f"{HOST_DEVICES_FLAG}={n}"])
    return environ["XLA_FLAGS"]


# Compiler options for programs that run once per job (a Monte-Carlo study's sensitivity
# and its worst paths' trajectories): LLVM at -O0 and XLA's classic CPU emitters compile
# such a program in a third to a half of the time, and its single run is short anyway
# (docs/performance_log.md#per-kernel-profiles-2026-12-15). Applied on the CPU only; a
# jaxlib that no longer knows an option gets none.
ONE_SHOT_OPTIONS = {"xla_backend_optimization_level": 0, "xla_cpu_use_fusion_emitters": False}
_one_shot_ok: bool | None = None  # whether this jaxlib accepts them (checked once)


def one_shot_options() -> dict:
    """``ONE_SHOT_OPTIONS`` when the default backend is the CPU and this jaxlib accepts
    them (checked once by compiling a trivial program), else {}."""
    global _one_shot_ok
    import jax

    if jax.default_backend() != "cpu":
        return {}
    if _one_shot_ok is None:
        try:
            jax.jit(lambda x: x + 1).lower(1.0).compile(compiler_options=ONE_SHOT_OPTIONS)
            _one_shot_ok = True
        except Exception:  # noqa: BLE001 - an option this jaxlib does not have: compile plainly
            _one_shot_ok = False
    return dict(ONE_SHOT_OPTIONS) if _one_shot_ok else {}


def one_shot_jit(fun, **jit_kwargs):
    """``jax.jit(fun, **jit_kwargs)`` compiled with ``one_shot_options()``: for a program
    that runs once (compile time matters, not its run time). The results agree with the
    default compilation to round-off, not bit for bit."""
    import jax

    return jax.jit(fun, compiler_options=one_shot_options() or None, **jit_kwargs)
