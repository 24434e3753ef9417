"""The harness every tuner runs in, so gradient and gradient-free tuners compare on one
footing: the held-out evaluation (hard saturation) and early stopping, best-parameter
selection, counters, history, the wall-clock budget, progress and checkpoints.
"""

from __future__ import annotations

import json
import math
import time
from typing import Callable, NamedTuple

import numpy as np

from ..store import checkpoint as ckpt
from ..store.files import canonical_json
from ..store.progress import TuneProgress
from .base import Context, Stopping

HISTORY_COLUMNS = ("step", "train_loss", "heldout_loss", "grad_norm", "time_s", "sims", "nonfinite")


class RunResult(NamedTuple):
    best_z: np.ndarray
    best_heldout: float
    history: np.ndarray  # (rows, len(HISTORY_COLUMNS) + D): the columns, then the step's z
    counters: dict  # sims, grads, nonfinite, heldout_sims, steps_done
    stop_reason: str
    elapsed_s: float


STOP_REASONS = ("steps", "budget", "early stopping", "non-finite")  # "" = not stopped


def _harness_reference(z0, width: int, counters: dict) -> dict:
    """The layout of the harness's checkpoint arrays (h_*), as ``save`` writes them."""
    ref = {
        "k_next": np.array(0),
        "elapsed": np.array(0.0),
        "best_z": np.zeros(np.shape(z0)),
        "best_val": np.array(0.0),
        "since": np.array(0),
        "history": np.zeros((0, width)),
        "stop": np.array(""),
    }
    ref.update({f"c_{k}": np.array(0) for k in counters})
    return ref


def _check_harness(path: str, h: dict, steps: int, counters: dict) -> None:
    """The values of the h_* arrays (their layout is checked already)."""

    def bad(name, what, v):
        raise ValueError(f"checkpoint {path!r}: h_{name} must be {what}, got {v!r}")

    k = int(h["k_next"])
    if not 0 <= k <= steps:
        bad("k_next", f"a step in [0, {steps}]", k)
    for name in ["since"] + [f"c_{c}" for c in counters]:
        if int(h[name]) < 0:
            bad(name, "a count >= 0", int(h[name]))
    el = float(h["elapsed"])
    if not (math.isfinite(el) and el >= 0):
        bad("elapsed", "a finite number of seconds >= 0", el)
    bv = float(h["best_val"])
    if math.isnan(bv) or bv == -math.inf:
        bad("best_val", "a finite loss or inf", bv)
    if not np.all(np.isfinite(np.asarray(h["best_z"], float))):
        bad("best_z", "finite", "non-finite values")
    if str(h["stop"]) not in STOP_REASONS + ("",):
        bad("stop", f"one of {', '.join(STOP_REASONS)} or empty", str(h["stop"]))
    if np.shape(h["history"])[0] != k:
        bad("history", f"{k} rows (one per step done, h_k_next)", np.shape(h["history"])[0])


def _resume(path, out_dir, meta, method, z0, steps: int, width: int, counters: dict):
    """(k0, elapsed, best_z, best_val, since, history, stop, method state) from the
    checkpoint ``path``; ``counters`` is updated in place. Every array is checked against
    the layout this run writes (the method's: ``method.to_arrays(method.init(z0))``), so a
    bad checkpoint is a ValueError naming the file and the array."""
    m, h, md = ckpt.load(path)
    if m != meta:
        diff = sorted(k for k in set(m) | set(meta) if m.get(k) != meta.get(k))
        raise ValueError(
            f"checkpoint in {out_dir!r} is from a different run (differs in: {', '.join(diff)})"
        )
    ckpt.check_layout(path, h, _harness_reference(z0, width, counters), "h_")
    _check_harness(path, h, steps, counters)
    ckpt.check_layout(path, md, method.to_arrays(method.init(z0)), "m_")
    try:
        state = method.from_arrays(md, z0)
    except (ValueError, KeyError, TypeError, IndexError) as e:
        raise ValueError(f"checkpoint {path!r}: {e}") from None
    for key in counters:
        counters[key] = int(h[f"c_{key}"])
    history = [list(r) for r in np.asarray(h["history"], float)]
    return (
        int(h["k_next"]),
        float(h["elapsed"]),
        np.asarray(h["best_z"]),
        float(h["best_val"]),
        int(h["since"]),
        history,
        str(h["stop"]) or None,
        state,
    )


class _Run:
    """The harness's own state of one run (what its checkpoint arrays h_* hold)."""

    def __init__(
        self,
        width,
        counters,
        best_z,
        best_val=math.inf,
        since=0,
        history=None,
        stop=None,
        elapsed0=0.0,
    ):
        self.width, self.counters = width, counters
        self.best_z, self.best_val, self.since = best_z, best_val, since
        self.history = [] if history is None else history
        self.stop, self.elapsed0, self.t0 = stop, elapsed0, time.perf_counter()

    def elapsed(self) -> float:
        return self.elapsed0 + (time.perf_counter() - self.t0)

    def history_array(self) -> np.ndarray:
        return np.asarray(self.history, float).reshape(-1, self.width)

    def arrays(self, k_next: int) -> dict:
        """The h_* arrays of a checkpoint taken before step ``k_next``."""
        harness = {
            "k_next": k_next,
            "elapsed": self.elapsed(),
            "best_z": self.best_z,
            "best_val": self.best_val,
            "since": self.since,
            "history": self.history_array(),
            "stop": self.stop or "",
        }
        harness.update({f"c_{k}": v for k, v in self.counters.items()})
        return harness

    def step(self, k: int, info, heldout_loss, o: Stopping, last: bool) -> float:
        """Count step ``k``'s work, score it on the held-out batch when due (keeping the
        best, counting towards early stopping), stop after too many non-finite retries,
        and append its history row. Returns its held-out loss (NaN when not scored)."""
        c = self.counters
        c["sims"] += info.sims
        c["grads"] += info.grads
        c["nonfinite"] += info.nonfinite
        c["retries_in_row"] = c["retries_in_row"] + 1 if info.nonfinite else 0
        held = math.nan
        if (k % o.eval_every == 0 or last) and math.isfinite(info.train):
            held = float(heldout_loss(info.z))
            c["heldout_evals"] += 1
            if math.isfinite(held) and held < self.best_val * (1 - o.min_delta):
                self.best_z, self.best_val, self.since = np.asarray(info.z), held, 0
            else:
                self.since += 1
                if self.since >= o.patience:
                    self.stop = "early stopping"
        if c["retries_in_row"] >= o.max_retries:
            self.stop = "non-finite"
        row = [k, info.train, held, info.grad_norm, self.elapsed(), c["sims"], c["nonfinite"]]
        self.history.append(row + list(np.asarray(info.z, float).ravel()))
        return held


def _start(method, z0, heldout_loss, width: int, steps: int, resume_from, out_dir, meta):
    """(the run's state, the first step, the method's state): resumed from the checkpoint
    ``resume_from`` when given, else fresh."""
    counters = {"sims": 0, "grads": 0, "nonfinite": 0, "heldout_evals": 0, "retries_in_row": 0}
    if resume_from is not None:
        k0, elapsed0, best_z, best_val, since, history, stop, state = _resume(
            resume_from, out_dir, meta, method, z0, steps, width, counters
        )
        return _Run(width, counters, best_z, best_val, since, history, stop, elapsed0), k0, state
    run_state = _Run(width, counters, np.asarray(z0))
    if not method.cfg.gradient:
        # gradient-free candidates never include the start: score it too, so a short
        # search never returns gains worse on the held-out batch than it started from
        run_state.best_val = float(heldout_loss(np.asarray(z0)))
        counters["heldout_evals"] += 1
    return run_state, 0, method.init(z0)


def run(
    method,
    ctx: Context,
    stopping: Stopping,
    z0,
    heldout_loss: Callable[[np.ndarray], float],
    *,
    out_dir: str | None = None,
    resume: bool = False,
    meta: dict | None = None,
    progress: bool = True,
    callback: Callable | None = None,
    label: str = "tune",
) -> RunResult:
    """Iterate ``method`` for ctx.steps steps (or until early stopping / the budget).

    Every ``stopping.eval_every`` steps (and at the last step) the candidate is scored on
    the held-out batch with ``heldout_loss``; the best candidate so far is the result.
    ``callback(k, info, heldout)`` is called after each step (it may raise to stop).
    """
    o = stopping
    width = len(HISTORY_COLUMNS) + int(np.asarray(z0).size)
    meta = json.loads(canonical_json(meta or {}))  # as stored: plain JSON types
    path = None if out_dir is None else f"{out_dir}/{ckpt.FILENAME}"
    resume_from = path if resume and path is not None and ckpt.exists(out_dir) else None
    st, k0, state = _start(method, z0, heldout_loss, width, ctx.steps, resume_from, out_dir, meta)

    def save(k_next):
        if path is not None:
            ckpt.save(path, meta, st.arrays(k_next), method.to_arrays(state))

    bar = TuneProgress(ctx.steps, label, progress, start=k0)
    st.t0 = time.perf_counter()
    k = k0
    while st.stop is None and k < ctx.steps:
        if o.budget_s is not None and st.elapsed() >= o.budget_s:
            st.stop = "budget"
            break
        state, info = method.step(state, k)
        held = st.step(k, info, heldout_loss, o, last=k == ctx.steps - 1)
        bar.update(k, info.train, held, st.best_val)
        k += 1
        if st.stop is not None or k % o.checkpoint_every == 0 or k == ctx.steps:
            save(k)
        if callback is not None:
            callback(k - 1, info, held)
    bar.close()
    stop = st.stop or "steps"
    st.stop = None if stop == "budget" else stop  # a budget stop stays resumable
    save(k)
    return RunResult(st.best_z, st.best_val, st.history_array(), st.counters, stop, st.elapsed())
