"""One memory estimate for a run, against the memory this process may really use.

``run_bytes`` counts what a run allocates: the scenarios' drawn values, the per-scenario
results kept on the host, the working memory of one vectorised block of the closed loop
(forward), and for a tuner the gradient's working memory of the training batch (reverse
mode through the horizon, with the loop's checkpointing). The per-scenario constants were
measured with XLA's ``memory_analysis`` on CPU in float32 (forward 0.7-1.7 kB per
scenario; gradient 9-15 kB plus about 70 B per control step) and are rounded up; float64
doubles them.

``available_bytes`` is the smaller of the physical memory and the cgroup limit (v2
``memory.max``, v1 ``memory.limit_in_bytes``), so a container's limit counts, not the
host's RAM. ``check`` refuses a run that needs more than ``FRACTION`` of it, before any
work, with one line naming the flag that sets the largest term.
"""

from __future__ import annotations

import os

import jax

FWD_BYTES = 2048  # one scenario of a vectorised block, forward, float32
GRAD_BYTES = 16384  # one training scenario of the gradient, float32 ...
GRAD_STEP_BYTES = 80  # ... plus this per control step of the horizon
DRAW_BYTES = 256  # one scenario's drawn values (payload, friction, slip, noise, ...)
FRACTION = 0.75  # of the memory the process may use

CGROUP_ROOT = "/sys/fs/cgroup"
PROC_CGROUP = "/proc/self/cgroup"
_UNLIMITED = 2**60  # cgroup v1 writes "no limit" as a huge page-aligned number


def run_terms(
    *, block=0, batch=0, grad_batch=0, steps=0, itemsize=4, results=0, result_bytes=0
) -> dict:
    """Bytes of each part of a run (keys: draws, results, block, gradient)."""
    scale = itemsize / 4
    return {
        "draws": int(batch * DRAW_BYTES * scale),
        "results": int(results * result_bytes),
        "block": int(block * FWD_BYTES * scale),
        "gradient": int(grad_batch * (GRAD_BYTES + GRAD_STEP_BYTES * steps) * scale),
    }


def _read_limit(path: str) -> int | None:
    try:
        with open(path, encoding="ascii") as f:
            text = f.read().strip()
    except (OSError, UnicodeDecodeError):
        return None
    if text == "max":
        return None
    try:
        v = int(text)
    except ValueError:
        return None
    return v if 0 < v < _UNLIMITED else None


def _cgroup_paths() -> list[str]:
    """The memory-limit files of this process's cgroup (v2, then v1), own path first."""
    own = {"v2": "", "v1": ""}
    try:
        with open(PROC_CGROUP, encoding="utf-8") as f:
            for line in f:
                _, ctrl, path = line.rstrip("\n").split(":", 2)
                if ctrl == "":
                    own["v2"] = path.lstrip("/")
                elif "memory" in ctrl.split(","):
                    own["v1"] = path.lstrip("/")
    except (OSError, ValueError):
        pass
    v2 = os.path.join(CGROUP_ROOT, "memory.max")
    v1 = os.path.join(CGROUP_ROOT, "memory", "memory.limit_in_bytes")
    return [
        os.path.join(CGROUP_ROOT, own["v2"], "memory.max"),
        v2,
        os.path.join(CGROUP_ROOT, "memory", own["v1"], "memory.limit_in_bytes"),
        v1,
    ]


def cgroup_limit() -> int | None:
    """The cgroup memory limit [bytes] of this process (None: none set or not readable)."""
    limits = [v for v in map(_read_limit, _cgroup_paths()) if v is not None]
    return min(limits) if limits else None


def physical_memory() -> int | None:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def available_bytes() -> tuple[int | None, str]:
    """(bytes this process may use, where that number comes from)."""
    cg, phys = cgroup_limit(), physical_memory()
    if cg is not None and (phys is None or cg < phys):
        return cg, "cgroup limit"
    return phys, "physical memory"


def check(terms: dict, flags: dict, values: dict) -> int:
    """Refuse (ValueError, one line) a run whose ``terms`` exceed ``FRACTION`` of the
    available memory, naming the flag of the largest term (``flags``: term -> flag,
    ``values``: flag -> its value). Returns the total."""
    need = sum(terms.values())
    mem, source = available_bytes()
    if mem is None or need <= FRACTION * mem:
        return need
    big = max((k for k in terms if k in flags), key=terms.get)
    flag = flags[big]
    parts = ", ".join(f"{k} {v / 2**30:.1f}" for k, v in terms.items() if v)
    raise ValueError(
        f"{flag} = {values[flag]}: the run needs about {need / 2**30:.1f} GiB for its results "
        f"and working memory (GiB: {parts}); this process may use {mem / 2**30:.1f} GiB "
        f"({source}): lower {flag}"
    )


def check_tune(problem, scenarios, tuner) -> int:
    """Refuse, before any work, a run whose batches cannot fit in the memory this process
    may use : the gradient of the training batch (a population
    tuner: its forward runs), the held-out/test evaluation chunks, every drawn scenario."""
    pop = getattr(tuner, "popsize", None)
    n_all = scenarios.n_train + scenarios.n_heldout + scenarios.test_size
    terms = run_terms(
        block=max(16, 0 if pop is None else (pop or 16) * scenarios.n_train),
        batch=n_all,
        grad_batch=scenarios.n_train if pop is None else 0,
        steps=problem.n_steps,
        itemsize=8 if jax.config.read("jax_enable_x64") else 4,
        results=n_all,
        result_bytes=256,
    )
    big = "Scenarios.n_train (--scenarios)"
    flags = {"gradient": big, "block": big, "draws": big, "results": big}
    if scenarios.n_train < scenarios.n_heldout:
        flags.update(draws="Scenarios.n_heldout (--heldout)", results=flags["draws"])
    values = {big: scenarios.n_train, "Scenarios.n_heldout (--heldout)": scenarios.n_heldout}
    return check(terms, flags, values)
