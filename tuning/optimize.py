"""Gradient-based tuners (optax Adam, L-BFGS) and the harness every tuner runs in.

A tuner ("method") is an object with
    init(z0) -> state                      the starting state (a pytree)
    step(state, k) -> state, StepInfo      one iteration
    to_arrays(state) / from_arrays(d, z0)  checkpointing with plain arrays
The harness (``run``) owns everything else: the held-out evaluation (hard saturation) and
early stopping, best-parameter selection, counters, history, wall-clock budget, progress
bar and checkpoints, so that gradient and gradient-free tuners are compared on one footing.

NaN safety: a step whose loss or gradient is not finite never reaches the parameters. The
update is discarded, the parameters move half-way back towards the previous iterate (a
halved retry of the last step, keeping the optimiser state), and the event is counted;
after ``max_retries`` consecutive failures the run stops.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import sys
import time
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from . import checkpoint as ckpt
from . import objective as O

GRADIENT_METHODS = ("adam", "lbfgs")
FREE_METHODS = ("cma", "random", "grid")
METHODS = GRADIENT_METHODS + FREE_METHODS
HISTORY_COLUMNS = ("step", "train_loss", "heldout_loss", "grad_norm", "time_s", "sims",
                   "nonfinite")


@dataclasses.dataclass(frozen=True)
class Options:
    """Hyperparameters of the tuners and the harness (all have working defaults)."""

    lr: float = 0.1               # Adam peak learning rate, in z (log-gain) units
    spike: float = 1.5            # Adam rollback when train loss > spike x best (0: off)
    warmup: int = 5               # Adam linear warm-up steps
    lr_end: float = 1.0           # cosine decay to lr * lr_end (1: constant after warm-up)
    clip_norm: float = 100.0      # global-norm gradient clip (loss is in mm)
    lbfgs_memory: int = 10
    linesearch_steps: int = 12
    popsize: int = 0              # CMA-ES / random / grid candidates per step (0: CMA default)
    sigma0: float = 0.5           # CMA-ES initial step in z
    n_grid: int = 7               # grid points per axis (lam, psi, eps uniform)
    eval_every: int = 5           # held-out evaluation period (steps)
    patience: int = 12            # evaluations without improvement before stopping
    min_delta: float = 1e-3       # relative improvement that counts
    checkpoint_every: int = 5
    budget_s: float | None = None  # wall-clock budget (a run stopped by it is not resumable
                                   # bit-for-bit: use steps for reproducible runs)
    max_retries: int = 5

    def __post_init__(self):
        for n in ("lr", "clip_norm", "sigma0"):
            v = getattr(self, n)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"option {n} must be positive, got {v}")
        if not (self.spike == 0 or self.spike > 1):
            raise ValueError(f"option spike must be 0 (off) or > 1, got {self.spike}")
        if not 0 < self.lr_end <= 1:
            raise ValueError(f"option lr_end must be in (0, 1], got {self.lr_end}")
        for n in ("lbfgs_memory", "linesearch_steps", "eval_every", "patience",
                  "checkpoint_every", "max_retries"):
            if int(getattr(self, n)) < 1:
                raise ValueError(f"option {n} must be >= 1, got {getattr(self, n)}")
        if self.n_grid < 2:
            raise ValueError(f"option n_grid must be >= 2, got {self.n_grid}")
        if self.popsize < 0:
            raise ValueError(f"option popsize must be >= 0, got {self.popsize}")
        if self.warmup < 0:
            raise ValueError(f"option warmup must be >= 0, got {self.warmup}")
        if self.budget_s is not None and not self.budget_s > 0:
            raise ValueError(f"option budget_s must be positive, got {self.budget_s}")


class StepInfo(NamedTuple):
    z: np.ndarray          # the candidate this step proposes for held-out evaluation
    train: float           # training loss at z (nan when not finite)
    grad_norm: float       # nan for gradient-free methods
    sims: int              # closed-loop rollouts spent (forward or forward+backward)
    grads: int             # gradient evaluations
    nonfinite: int         # non-finite losses/gradients met (skipped or retried)


class Context(NamedTuple):
    """What a method needs to build its loss: static parts are hashable."""

    problem: O.Problem     # smooth-saturation problem (tuning)
    cfg: O.ObjectiveConfig
    param: Any             # parameterize.Parameterization
    train: O.Data
    steps: int
    seed: int
    options: Options


def _param_key(param):
    b = param._base()
    return (param.controller, param.tune_w, tuple(param.bounds),
            tuple(tuple(np.asarray(getattr(b, k), float).ravel()) for k in b._fields))


def _loss_closure(ctx: Context):
    spec, cfg, param = ctx.problem.spec, ctx.cfg, ctx.param

    def loss(z, arrays, data):
        return O.gains_loss(arrays._replace(spec=spec), cfg, param.to_gains(z), data)

    return loss


def _arrays(ctx: Context):
    return ctx.problem._replace(spec=None)


def _finite(*xs):
    return functools.reduce(jnp.logical_and, [jnp.all(jnp.isfinite(x)) for x in xs])


def _norm(g):
    return jnp.sqrt(jnp.sum(g * g))


def _strong(tree):
    """Drop weak types so the state's avals are the same before and after a step (a
    weakly typed scalar from init would otherwise retrace the step once)."""
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype=jnp.asarray(x).dtype), tree)


def _select(ok, a, b):
    return jax.tree_util.tree_map(lambda x, y: jnp.where(ok, x, y), a, b)


# ----------------------------------------------------------------------------------- Adam
def adam_schedule(lr: float, warmup: int, lr_end: float, steps: int):
    """Linear warm-up (from lr / 10) then cosine decay to lr * lr_end at the last step."""
    warm = min(warmup, max(steps - 1, 0))
    return optax.warmup_cosine_decay_schedule(
        init_value=lr * 0.1, peak_value=lr, warmup_steps=warm,
        decay_steps=max(steps, warm + 1), end_value=lr * lr_end)


def adam_transform(clip_norm: float):
    """clip_by_global_norm -> Adam scaling; the scheduled step size is applied by the
    caller (a traced argument, so the step count is not part of the compiled function)."""
    return optax.chain(optax.clip_by_global_norm(clip_norm), optax.scale_by_adam())


@functools.lru_cache(maxsize=8)
def _adam_step(spec, cfg, pkey, clip_norm, param_holder):
    ctx_param = param_holder.param
    loss = lambda z, a, d: O.gains_loss(a._replace(spec=spec), cfg, ctx_param.to_gains(z), d)
    opt = adam_transform(clip_norm)

    @jax.jit
    def step(z, prev_z, opt_state, lr, arrays, data):
        v, g = jax.value_and_grad(loss)(z, arrays, data)
        ok = _finite(v, g)
        g0 = jnp.where(ok, g, 0.0)
        upd, new_state = opt.update(g0, opt_state, z)
        z_new = z - lr * upd
        ok = ok & _finite(z_new)
        z_out = jnp.where(ok, z_new, 0.5 * (z + prev_z))
        prev_out = jnp.where(ok, z, prev_z)
        state_out = _select(ok, new_state, opt_state)
        return z_out, prev_out, state_out, v, _norm(g), ok

    return opt, step


class _Holder:
    """Hashable by key, carrying an unhashable parameterisation to the compile cache."""

    def __init__(self, param):
        self.param, self.key = param, _param_key(param)

    def __hash__(self):
        return hash(self.key)

    def __eq__(self, other):
        return isinstance(other, _Holder) and self.key == other.key


class _GradientMethod:
    def __init__(self, ctx: Context):
        self.ctx = ctx
        self.arrays = _arrays(ctx)
        self.n = ctx.train.n

    def to_arrays(self, state):
        z, prev, opt_state = state
        d = {"z": np.asarray(z), "prev_z": np.asarray(prev)}
        for i, leaf in enumerate(jax.tree_util.tree_leaves(opt_state)):
            d[f"opt_{i}"] = np.asarray(leaf)
        return d

    def from_arrays(self, d, z0):
        z0 = jnp.asarray(z0)
        template = self.opt.init(z0)
        leaves, treedef = jax.tree_util.tree_flatten(template)
        try:
            new = [jnp.asarray(d[f"opt_{i}"], dtype=jnp.asarray(l).dtype).reshape(jnp.shape(l))
                   for i, l in enumerate(leaves)]
            z = jnp.asarray(d["z"], z0.dtype).reshape(z0.shape)
            prev = jnp.asarray(d["prev_z"], z0.dtype).reshape(z0.shape)
        except (KeyError, ValueError, TypeError) as e:
            raise ValueError(f"checkpoint optimiser state does not match this run ({e})") from None
        return z, prev, _strong(jax.tree_util.tree_unflatten(treedef, new))


class Adam(_GradientMethod):
    """Adam with a divergence guard: if the training loss at the current iterate exceeds
    ``spike`` x the best training loss seen, the iterate returns to that best point, the
    step size is halved for the rest of the run and the moments are reset (counted as a
    rollback). The optimum of these gains sits near the discrete-time stability edge
    (large Lambda, psi / eps against t_d), where a fixed step size overshoots into a
    region of much larger error and momentum keeps it there."""

    name = "adam"

    def __init__(self, ctx: Context):
        super().__init__(ctx)
        o = ctx.options
        self.opt, self._step = _adam_step(ctx.problem.spec, ctx.cfg, _param_key(ctx.param),
                                          o.clip_norm, _Holder(ctx.param))
        self.schedule = adam_schedule(o.lr, o.warmup, o.lr_end, ctx.steps)

    def init(self, z0):
        z0 = jnp.asarray(z0)
        guard = {"best_f": math.inf, "best_z": np.asarray(z0), "scale": 1.0, "rollbacks": 0}
        return z0, z0, _strong(self.opt.init(z0)), guard

    def step(self, state, k):
        z, prev, opt_state, guard = state
        lr = jnp.asarray(float(self.schedule(k)) * guard["scale"], z.dtype)
        z1, prev1, s1, v, gn, ok = self._step(z, prev, opt_state, lr, self.arrays, self.ctx.train)
        ok, v = bool(ok), float(v)
        guard = dict(guard)
        spike = self.ctx.options.spike
        if ok and spike and math.isfinite(guard["best_f"]) and v > spike * guard["best_f"]:
            zb = jnp.asarray(guard["best_z"], z.dtype)
            guard.update(scale=0.5 * guard["scale"], rollbacks=guard["rollbacks"] + 1)
            z1, prev1, s1 = zb, zb, _strong(self.opt.init(zb))
        elif ok and v < guard["best_f"]:
            guard.update(best_f=v, best_z=np.asarray(z))
        return (z1, prev1, s1, guard), StepInfo(np.asarray(z), v if ok else math.nan,
                                                float(gn), self.n, 1, 0 if ok else 1)

    def to_arrays(self, state):
        d = super().to_arrays(state[:3])
        g = state[3]
        d.update(g_best_f=g["best_f"], g_best_z=g["best_z"], g_scale=g["scale"],
                 g_rollbacks=g["rollbacks"])
        return d

    def from_arrays(self, d, z0):
        z, prev, s = super().from_arrays(d, z0)
        try:
            g = {"best_f": float(d["g_best_f"]), "best_z": np.asarray(d["g_best_z"]),
                 "scale": float(d["g_scale"]), "rollbacks": int(d["g_rollbacks"])}
        except KeyError as e:
            raise ValueError(f"checkpoint Adam state is missing {e}") from None
        return z, prev, s, g


# --------------------------------------------------------------------------------- L-BFGS
@functools.lru_cache(maxsize=8)
def _lbfgs_step(spec, cfg, pkey, memory, ls_steps, param_holder):
    param = param_holder.param

    def loss(z, arrays, data):
        return O.gains_loss(arrays._replace(spec=spec), cfg, param.to_gains(z), data)

    opt = optax.lbfgs(memory_size=memory,
                      linesearch=optax.scale_by_zoom_linesearch(max_linesearch_steps=ls_steps))

    @jax.jit
    def step(z, prev_z, opt_state, arrays, data):
        f = lambda x: loss(x, arrays, data)
        v, g = optax.value_and_grad_from_state(f)(z, state=opt_state)
        ok = _finite(v, g)
        upd, new_state = opt.update(jnp.where(ok, g, 0.0), opt_state, z, value=v, grad=g, value_fn=f)
        z_new = optax.apply_updates(z, upd)
        ok = ok & _finite(z_new)
        n_ls = optax.tree_utils.tree_get(new_state, "num_linesearch_steps")
        z_out = jnp.where(ok, z_new, 0.5 * (z + prev_z))
        prev_out = jnp.where(ok, z, prev_z)
        # a failed step resets the curvature memory (its cached value/gradient are stale)
        state_out = _select(ok, new_state, _strong(opt.init(z_out)))
        return z_out, prev_out, state_out, v, _norm(g), ok, n_ls

    return opt, step


class LBFGS(_GradientMethod):
    name = "lbfgs"

    def __init__(self, ctx: Context):
        super().__init__(ctx)
        o = ctx.options
        self.opt, self._step = _lbfgs_step(ctx.problem.spec, ctx.cfg, _param_key(ctx.param),
                                           o.lbfgs_memory, o.linesearch_steps, _Holder(ctx.param))

    def init(self, z0):
        z0 = jnp.asarray(z0)
        return z0, z0, _strong(self.opt.init(z0))

    def step(self, state, k):
        z, prev, opt_state = state
        z1, prev1, s1, v, gn, ok, n_ls = self._step(z, prev, opt_state, self.arrays, self.ctx.train)
        ok = bool(ok)
        grads = int(n_ls) + (1 if k == 0 else 0)
        return (z1, prev1, s1), StepInfo(np.asarray(z), float(v) if ok else math.nan,
                                         float(gn), self.n * grads, grads, 0 if ok else 1)


def make_method(name: str, ctx: Context):
    if name == "adam":
        return Adam(ctx)
    if name == "lbfgs":
        return LBFGS(ctx)
    from . import baselines

    if name == "cma":
        return baselines.CMA(ctx)
    if name == "random":
        return baselines.RandomSearch(ctx)
    if name == "grid":
        return baselines.Grid(ctx)
    raise ValueError(f"unknown method {name!r}; choose from {', '.join(METHODS)}")


# -------------------------------------------------------------------------------- harness
class Progress:
    """A one-line progress bar on stderr (a line every ~5 % when stderr is not a tty)."""

    def __init__(self, total: int, label: str, enabled: bool = True, stream=None):
        self.total, self.label, self.enabled = total, label, enabled
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.every = max(1, total // 20)

    def update(self, k: int, train: float, held: float, best: float, elapsed: float):
        if not self.enabled:
            return
        done = k + 1
        if not self.tty and done % self.every and done != self.total:
            return
        w = 24
        fill = int(w * done / max(self.total, 1))
        msg = (f"{self.label} [{'#' * fill}{'.' * (w - fill)}] {done}/{self.total} "
               f"loss {train:8.3f} mm  held-out {held:8.3f}  best {best:8.3f}  {elapsed:6.1f} s")
        self.stream.write(("\r" + msg) if self.tty else (msg + "\n"))
        self.stream.flush()

    def close(self):
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()


class RunResult(NamedTuple):
    best_z: np.ndarray
    best_heldout: float
    history: np.ndarray      # (rows, len(HISTORY_COLUMNS))
    counters: dict           # sims, grads, nonfinite, heldout_sims, steps_done
    stop_reason: str
    elapsed_s: float


def run(method, ctx: Context, z0, heldout_loss: Callable[[np.ndarray], float], *,
        out_dir: str | None = None, resume: bool = False, meta: dict | None = None,
        progress: bool = True, callback: Callable | None = None, label: str = "tune") -> RunResult:
    """Iterate ``method`` for ctx.steps steps (or until early stopping / the budget).

    Every ``eval_every`` steps (and at the last step) the candidate is scored on the
    held-out batch with ``heldout_loss``; the best candidate so far is the result.
    ``callback(k, info, heldout)`` is called after each step (it may raise to stop).
    """
    o = ctx.options
    meta = dict(meta or {})
    path = None if out_dir is None else f"{out_dir}/{ckpt.FILENAME}"
    counters = {"sims": 0, "grads": 0, "nonfinite": 0, "heldout_evals": 0, "retries_in_row": 0}
    history: list = []
    best_z, best_val, since = np.asarray(z0), math.inf, 0
    k0, elapsed0, stop = 0, 0.0, None
    state = None
    if resume and path is not None and ckpt.exists(out_dir):
        m, h, md = ckpt.load(path)
        if m != meta:
            diff = sorted(k for k in set(m) | set(meta) if m.get(k) != meta.get(k))
            raise ValueError(f"checkpoint in {out_dir!r} is from a different run "
                             f"(differs in: {', '.join(diff)})")
        try:
            k0 = int(h["k_next"])
            elapsed0 = float(h["elapsed"])
            best_z = np.asarray(h["best_z"])
            best_val = float(h["best_val"])
            since = int(h["since"])
            history = [list(r) for r in np.asarray(h["history"]).reshape(-1, len(HISTORY_COLUMNS))]
            for key in counters:
                counters[key] = int(h[f"c_{key}"])
            stop = str(h["stop"]) or None
        except (KeyError, ValueError, TypeError) as e:
            raise ValueError(f"checkpoint {path!r} is unreadable (missing or bad {e})") from None
        state = method.from_arrays(md, z0)
    if state is None:
        state = method.init(z0)
        if method.name in FREE_METHODS:
            # gradient-free candidates never include the start: score it too, so a short
            # search never returns gains worse on the held-out batch than it started from
            best_val = float(heldout_loss(np.asarray(z0)))
            counters["heldout_evals"] += 1

    def save(k_next):
        if path is None:
            return
        harness = {"k_next": k_next, "elapsed": elapsed0 + (time.perf_counter() - t0),
                   "best_z": best_z, "best_val": best_val, "since": since,
                   "history": np.asarray(history, float).reshape(-1, len(HISTORY_COLUMNS)),
                   "stop": stop or ""}
        harness.update({f"c_{k}": v for k, v in counters.items()})
        ckpt.save(path, meta, harness, method.to_arrays(state))

    bar = Progress(ctx.steps, label, progress)
    t0 = time.perf_counter()
    k = k0
    while stop is None and k < ctx.steps:
        if o.budget_s is not None and elapsed0 + time.perf_counter() - t0 >= o.budget_s:
            stop = "budget"
            break
        state, info = method.step(state, k)
        counters["sims"] += info.sims
        counters["grads"] += info.grads
        counters["nonfinite"] += info.nonfinite
        counters["retries_in_row"] = counters["retries_in_row"] + 1 if info.nonfinite else 0
        held = math.nan
        last = k == ctx.steps - 1
        if (k % o.eval_every == 0 or last) and math.isfinite(info.train):
            held = float(heldout_loss(info.z))
            counters["heldout_evals"] += 1
            if math.isfinite(held) and held < best_val * (1 - o.min_delta):
                best_z, best_val, since = np.asarray(info.z), held, 0
            else:
                since += 1
                if since >= o.patience:
                    stop = "early stopping"
        if counters["retries_in_row"] >= o.max_retries:
            stop = "non-finite"
        el = elapsed0 + time.perf_counter() - t0
        history.append([k, info.train, held, info.grad_norm, el, counters["sims"], counters["nonfinite"]])
        bar.update(k, info.train, held, best_val, el)
        k += 1
        if stop is not None or k % o.checkpoint_every == 0 or k == ctx.steps:
            save(k)
        if callback is not None:
            callback(k - 1, info, held)
    bar.close()
    if stop is None:
        stop = "steps"
    if stop == "budget":   # resumable with a larger budget
        stop = None
        save(k)
        stop = "budget"
    else:
        save(k)
    return RunResult(best_z, best_val, np.asarray(history, float).reshape(-1, len(HISTORY_COLUMNS)),
                     counters, stop, elapsed0 + time.perf_counter() - t0)
