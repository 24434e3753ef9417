"""The time budget of a run: seconds per phase, with JAX's compile time as a phase of its
own, and the share of the wall-clock the phases account for.

    budget = Budget()
    with budget.phase("training"):
        ...                       # nested phases count for themselves, not their parent
    budget.record(wall_s)         # {"phases": {name: s}, "wall_s": ..., "accounted": ...}
    budget.record(wall_s, startup_s=time.perf_counter() - process_start() - wall_s)

Compile time is what JAX reports to ``jax.monitoring`` for tracing, lowering and the
backend compile (or the persistent cache's load) of each program: it is taken out of the
phase it happened in and counted under "compile". Only the thread that opened the phase
is timed, its compiles included; work in other threads (figures drawn, the tuner's step
compiled in the background) counts where the main thread waits for it.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time

import jax

COMPILE_EVENTS = (
    "/jax/core/compile/jaxpr_trace_duration",
    "/jax/core/compile/jaxpr_to_mlir_module_duration",
    "/jax/core/compile/backend_compile_duration",
)
_IMPORTED = time.perf_counter()
_active: list = []  # the Budgets being recorded (innermost last)
_lock = threading.Lock()
_registered = False


def _on_event(event: str, duration: float, **_kw) -> None:
    if event in COMPILE_EVENTS and _active and _active[-1].thread == threading.get_ident():
        _active[-1]._compiled(float(duration))


def _register() -> None:
    global _registered
    with _lock:
        if not _registered:
            jax.monitoring.register_event_duration_secs_listener(_on_event)
            _registered = True


class Budget:
    """Seconds per named phase of one run, compile time apart (module docstring)."""

    def __init__(self):
        _register()
        self.thread = threading.get_ident()  # the thread whose phases (and compiles) count
        self.seconds: dict = {"compile": 0.0}
        self._stack: list = []  # [name, start, time in nested phases and compiles]

    def _compiled(self, s: float) -> None:
        self.seconds["compile"] += s
        if self._stack:
            self._stack[-1][2] += s

    @contextlib.contextmanager
    def phase(self, name: str):
        """Time the block as phase ``name`` (summed over its uses)."""
        frame = [name, time.perf_counter(), 0.0]
        self._stack.append(frame)
        if len(self._stack) == 1:
            _active.append(self)
        try:
            yield
        finally:
            took = time.perf_counter() - frame[1]
            self._stack.pop()
            if not self._stack:
                _active.remove(self)
            else:
                self._stack[-1][2] += took
            self.seconds[name] = self.seconds.get(name, 0.0) + max(took - frame[2], 0.0)

    def record(self, wall_s: float, startup_s: float | None = None) -> dict:
        """report.json's ``time_budget``: seconds per phase, the wall-clock they are a part
        of, and the share of it they account for. With ``startup_s`` (the process's
        seconds before the run: interpreter, imports, argument parsing), a first phase
        "startup" and the wall-clock is the process's."""
        phases = dict(self.seconds)
        if startup_s is not None:
            phases = {"startup": max(startup_s, 0.0), **phases}
            wall_s += max(startup_s, 0.0)
        total = sum(phases.values())
        return {
            "phases": {k: round(v, 3) for k, v in phases.items()},
            "wall_s": round(wall_s, 3),
            "accounted": round(total / wall_s, 4) if wall_s > 0 else None,
        }


def process_start() -> float:
    """``time.perf_counter()`` at this process's start: from /proc/self/stat's start time
    (Linux, 10 ms resolution), else when this module was imported."""
    try:
        with open("/proc/self/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        started = int(fields[19]) / os.sysconf("SC_CLK_TCK")  # s after boot
        age = time.clock_gettime(time.CLOCK_BOOTTIME) - started
    except (OSError, ValueError, IndexError, AttributeError):
        return _IMPORTED
    now = time.perf_counter()
    return now - age if 0 <= age < now - _IMPORTED + 3600 else _IMPORTED


def line(record: dict) -> str:
    """One line of the printed time budget: each phase's seconds and the share covered."""
    parts = [f"{k} {v:.1f}" for k, v in record["phases"].items()]
    share = record["accounted"]
    cover = "" if share is None else f" ({100 * share:.0f} % of {record['wall_s']:.1f} s)"
    return "time budget [s]: " + ", ".join(parts) + cover
