"""Gradient tuners: optax Adam (with a divergence guard) and L-BFGS (zoom line search).

NaN safety: a step whose loss or gradient is not finite never reaches the parameters. The
update is discarded, the parameters move half-way back towards the previous iterate (a
halved retry of the last step, keeping the optimiser state), and the event is counted;
after ``Stopping.max_retries`` consecutive failures the harness stops.

The compiled steps are module-level ``jax.jit`` functions of pytrees (the problem, the
parameterisation and the objective carry their static parts), so equal configurations
share one compilation without any cache of our own.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np
import optax

from wmr_jax import replicate
from wmr_jax.xla.traces import reusable

from .base import Context, StepInfo, _positive, _positive_int, finite, norm, select, strong
from .objective import z_loss
from .stochastic import ema_update

# ----------------------------------------------------------------------------------- Adam
LR_MAX = 10.0  # Adam's largest step size in log-gain units (e^10: a factor of 22,000)


def adam_schedule(lr: float, warmup: int, lr_end: float, steps: int):
    """Linear warm-up (from lr / 10) then cosine decay to lr * lr_end at the last step."""
    warm = min(warmup, max(steps - 1, 0))
    return optax.warmup_cosine_decay_schedule(
        init_value=lr * 0.1,
        peak_value=lr,
        warmup_steps=warm,
        decay_steps=max(steps, warm + 1),
        end_value=lr * lr_end,
    )


def adam_transform(clip_norm: float):
    """clip_by_global_norm -> Adam scaling; the scheduled step size is applied by the
    caller (a traced argument, so the step count is not part of the compiled function)."""
    return optax.chain(optax.clip_by_global_norm(clip_norm), optax.scale_by_adam())


def _adam_step(z, prev_z, opt_state, lr, problem, param, objective, batch, *, clip_norm):
    v, g = jax.value_and_grad(z_loss)(z, problem, param, objective, batch)
    ok = finite(v, g)
    upd, new_state = adam_transform(clip_norm).update(jnp.where(ok, g, 0.0), opt_state, z)
    z_new = z - lr * upd
    ok = ok & finite(z_new)
    z_out = jnp.where(ok, z_new, 0.5 * (z + prev_z))
    prev_out = jnp.where(ok, z, prev_z)
    return z_out, prev_out, select(ok, new_state, opt_state), v, norm(g), ok


_adam_step = reusable(_adam_step, static_argnames=("clip_norm",))  # jax.jit, trace kept


@dataclasses.dataclass(frozen=True)
class Adam:
    """Adam on the distribution's risk, with a divergence guard.

    By default (``resample=4, ema=0.9``) every 4 steps train on a fresh batch of scenarios
    and the harness scores (and returns) the average of the iterates (stochastic.py;
    docs/tuning.md, "Why the answer depended on the seed"); ``resample=0, ema=0,
    spike=1.5`` trains on one fixed batch and returns the last iterate.

    The guard: if the training loss exceeds ``spike`` x the best training loss seen (with
    resampling: x the running average of the training losses, or that average exceeds
    ``drift`` x its lowest value: ``_guard_resampled``), the iterate returns to the best
    point (the average), the step size is halved for the rest of the run and the moments
    are reset (a rollback). The optimum of these gains sits near the discrete-time
    stability edge (large Lambda, psi / eps against t_d), where a fixed step overshoots
    into a region of much larger error and momentum keeps it there."""

    lr: float = 0.1  # peak step size, in z (log-gain) units
    spike: float = 3.0  # rollback when train loss > spike x best (resample: x running; 0: off)
    warmup: int = 5  # linear warm-up steps
    lr_end: float = 1.0  # cosine decay to lr * lr_end (1: constant after warm-up)
    clip_norm: float = 100.0  # global-norm gradient clip (loss is in mm)
    resample: int = 4  # fresh training scenarios every this many steps (0: one fixed batch)
    ema: float = 0.9  # held-out candidate: the average of the iterates with this decay (0: z)
    drift: float = 1.5  # resample: rollback when the running loss > drift x its best (0: off)
    name: ClassVar[str] = "adam"
    default_steps: ClassVar[int] = 120
    default_edge: ClassVar[str] = "ray"  # Stopping.edge=None: the edge search (edge.py)
    gradient: ClassVar[bool] = True

    def __post_init__(self):
        for n in ("lr", "clip_norm"):
            _positive("Adam", n, getattr(self, n))
        if self.lr > LR_MAX:  # z is log-gain: one step of lr scales a gain by up to e^lr
            raise ValueError(
                f"Adam.lr must be at most {LR_MAX:g} (log-gain units: a step of lr "
                f"scales a gain by up to e^lr), got {self.lr:g}"
            )
        for n in ("spike", "drift"):
            v = getattr(self, n)
            if not (v == 0 or v > 1):
                raise ValueError(f"Adam.{n} must be 0 (off) or > 1, got {v}")
        if not 0 < self.lr_end <= 1:
            raise ValueError(f"Adam.lr_end must be in (0, 1], got {self.lr_end}")
        _positive_int("Adam", "warmup", self.warmup, lo=0)
        _positive_int("Adam", "resample", self.resample, lo=0)
        e = self.ema
        if isinstance(e, bool) or not isinstance(e, (int, float)) or not 0 <= e < 1:
            raise ValueError(f"Adam.ema must be in [0, 1), got {e!r}")

    def build(self, ctx: Context) -> "_AdamRun":
        """The running method for the harness (its init, step and checkpoint arrays)."""
        return _AdamRun(self, ctx)


class _GradientRun:
    def __init__(self, cfg, ctx: Context, opt):
        self.cfg, self.ctx, self.opt, self.n = cfg, ctx, opt, ctx.train.n
        self.name = cfg.name

    def _args(self, k: int = 0):
        """The step's arguments; with ``resample`` its training batch (stochastic.py)."""
        c = self.ctx
        k_res = getattr(self.cfg, "resample", 0)
        data = c.sampler(k // k_res) if k_res and c.sampler is not None else c.train
        return c.problem, c.param, c.objective, data

    def _placed(self, state):
        """The iterate and optimiser state placed as the step's outputs are (replicated
        over the training batch's devices), so the second step does not recompile."""
        train = self.ctx.train
        return replicate(state, getattr(train, "batch", train))

    def to_arrays(self, state):
        z, prev, opt_state = state[:3]
        d = {"z": np.asarray(z), "prev_z": np.asarray(prev)}
        for i, leaf in enumerate(jax.tree_util.tree_leaves(opt_state)):
            d[f"opt_{i}"] = np.asarray(leaf)
        return d

    def from_arrays(self, d, z0):
        """The state from checkpoint arrays (their layout checked by the harness); z and
        prev_z must be finite. ValueError names the array."""
        z0 = jnp.asarray(z0)
        leaves, treedef = jax.tree_util.tree_flatten(self.opt.init(z0))
        new = []
        for i, leaf in enumerate(leaves):
            a = np.asarray(d[f"opt_{i}"])
            if a.shape != np.shape(leaf):
                raise ValueError(f"m_opt_{i} must have shape {np.shape(leaf)}, got {a.shape}")
            new.append(jnp.asarray(a, dtype=jnp.asarray(leaf).dtype))
        zs = []
        for key in ("z", "prev_z"):
            a = np.asarray(d[key], float)
            if a.shape != z0.shape or not np.all(np.isfinite(a)):
                raise ValueError(
                    f"m_{key} must be {z0.shape} finite numbers, got shape "
                    f"{a.shape}" + ("" if a.shape != z0.shape else " non-finite")
                )
            zs.append(jnp.asarray(a, z0.dtype))
        return zs[0], zs[1], strong(jax.tree_util.tree_unflatten(treedef, new))


class _AdamRun(_GradientRun):
    def __init__(self, cfg: Adam, ctx: Context):
        super().__init__(cfg, ctx, adam_transform(cfg.clip_norm))
        self.schedule = adam_schedule(cfg.lr, cfg.warmup, cfg.lr_end, ctx.steps)
        # every step's size in one compiled program (eagerly, each call of the optax
        # schedule is ~12 operations, each compiled on first use)
        self._lrs = np.asarray(jax.jit(jax.vmap(self.schedule))(np.arange(max(ctx.steps, 1))))

    def init(self, z0):
        z0 = jnp.asarray(z0)
        guard = {"best_f": math.inf, "best_z": np.asarray(z0), "scale": 1.0, "rollbacks": 0}
        guard.update(ema_m=np.zeros(np.shape(z0)), ema_t=0, ema_f=math.inf)
        return z0, z0, strong(self.opt.init(z0)), guard

    def step(self, state, k):
        z, prev, opt_state, guard = state
        z, prev, opt_state = self._placed((z, prev, opt_state))
        lr = jnp.asarray(float(self._lrs[k]) * guard["scale"], z.dtype)
        z1, prev1, s1, v, gn, ok = _adam_step(
            z, prev, opt_state, lr, *self._args(k), clip_norm=self.cfg.clip_norm
        )
        ok, v = bool(ok), float(v)
        guard, z1, prev1, s1 = self._guard(dict(guard), ok, v, z, z1, prev1, s1)
        cand = np.asarray(z)
        if self.cfg.ema and ok:
            m, t, cand = ema_update(guard["ema_m"], guard["ema_t"], z, self.cfg.ema)
            guard.update(ema_m=m, ema_t=t)
        elif self.cfg.ema:
            cand = guard["ema_m"] / (1.0 - self.cfg.ema ** guard["ema_t"])
        return (z1, prev1, s1, guard), StepInfo(
            cand.astype(np.asarray(z).dtype),
            v if ok else math.nan,
            float(gn),
            self.n,
            1,
            0 if ok else 1,
        )

    def _guard(self, guard, ok, v, z, z1, prev1, s1):
        """The divergence guard on one fixed batch: a training loss above ``spike`` x the
        best one seen rolls back to the best point with half the step."""
        spike = self.cfg.spike
        if self.cfg.resample:
            return self._guard_resampled(guard, ok, v, z, z1, prev1, s1)
        if ok and spike and math.isfinite(guard["best_f"]) and v > spike * guard["best_f"]:
            return self._rollback(guard, guard["best_z"], z.dtype)
        if ok and v < guard["best_f"]:
            guard.update(best_f=v, best_z=np.asarray(z))
        return guard, z1, prev1, s1

    def _guard_resampled(self, guard, ok, v, z, z1, prev1, s1):
        """With resampling one batch's loss is not comparable with another's: the guard
        watches the running average of the training losses (decay 0.9), ``ema_f``. A
        loss above ``spike`` x ``ema_f`` (an overshoot in one step) rolls back to the
        averaged iterate; ``ema_f`` above ``drift`` x its lowest value (the iterate has
        wandered off over several steps, which a constant step does at the stability
        edge) rolls back to the iterate where it was lowest. Each halves the step."""
        if not ok:
            return guard, z1, prev1, s1
        f, cfg = guard["ema_f"], self.cfg
        if cfg.spike and math.isfinite(f) and v > cfg.spike * f:
            zb = guard["ema_m"] / (1.0 - cfg.ema ** guard["ema_t"]) if cfg.ema else z
            return self._rollback(guard, zb if guard["ema_t"] else z, z.dtype)
        f = v if not math.isfinite(f) else 0.9 * f + 0.1 * v
        guard["ema_f"] = f
        if cfg.drift and math.isfinite(guard["best_f"]) and f > cfg.drift * guard["best_f"]:
            guard["ema_f"] = guard["best_f"]
            return self._rollback(guard, guard["best_z"], z.dtype)
        if f < guard["best_f"]:
            guard.update(best_f=f, best_z=np.asarray(z))
        return guard, z1, prev1, s1

    def _rollback(self, guard, zb, dtype):
        zb = jnp.asarray(zb, dtype)
        guard.update(scale=0.5 * guard["scale"], rollbacks=guard["rollbacks"] + 1)
        return guard, zb, zb, strong(self.opt.init(zb))

    def to_arrays(self, state):
        d = super().to_arrays(state)
        g = state[3]
        d.update(
            g_best_f=g["best_f"],
            g_best_z=g["best_z"],
            g_scale=g["scale"],
            g_rollbacks=g["rollbacks"],
            g_ema_m=g["ema_m"],
            g_ema_t=g["ema_t"],
            g_ema_f=g["ema_f"],
        )
        return d

    def from_arrays(self, d, z0):
        """The Adam state and its divergence guard: g_best_f a loss or inf, g_best_z
        finite, g_scale > 0, g_rollbacks >= 0 (ValueError naming the array)."""
        z, prev, s = super().from_arrays(d, z0)
        g = {
            "best_f": float(d["g_best_f"]),
            "best_z": np.asarray(d["g_best_z"]),
            "scale": float(d["g_scale"]),
            "rollbacks": int(d["g_rollbacks"]),
            "ema_m": np.asarray(d["g_ema_m"], float),
            "ema_t": int(d["g_ema_t"]),
            "ema_f": float(d["g_ema_f"]),
        }
        if math.isnan(g["best_f"]) or g["best_f"] == -math.inf:
            raise ValueError(f"m_g_best_f must be a loss or inf, got {g['best_f']}")
        if g["best_z"].shape != z.shape or not np.all(np.isfinite(g["best_z"])):
            raise ValueError(f"m_g_best_z must be {z.shape} finite numbers")
        if not (math.isfinite(g["scale"]) and g["scale"] > 0):
            raise ValueError(f"m_g_scale must be a positive step-size factor, got {g['scale']}")
        if g["ema_t"] < 0 or not np.all(np.isfinite(g["ema_m"])) or math.isnan(g["ema_f"]):
            raise ValueError("m_g_ema_*: the iterate average must be finite, its count >= 0")
        if g["rollbacks"] < 0:
            raise ValueError(f"m_g_rollbacks must be >= 0, got {g['rollbacks']}")
        return z, prev, s, g


# --------------------------------------------------------------------------------- L-BFGS
def lbfgs_transform(memory: int, linesearch_steps: int):
    return optax.lbfgs(
        memory_size=memory,
        linesearch=optax.scale_by_zoom_linesearch(max_linesearch_steps=linesearch_steps),
    )


@functools.partial(jax.jit, static_argnames=("memory", "linesearch_steps"))
def _lbfgs_step(
    z, prev_z, opt_state, problem, param, objective, batch, *, memory, linesearch_steps
):
    opt = lbfgs_transform(memory, linesearch_steps)

    def f(x):
        return z_loss(x, problem, param, objective, batch)

    v, g = optax.value_and_grad_from_state(f)(z, state=opt_state)
    ok = finite(v, g)
    upd, new_state = opt.update(jnp.where(ok, g, 0.0), opt_state, z, value=v, grad=g, value_fn=f)
    z_new = optax.apply_updates(z, upd)
    ok = ok & finite(z_new)
    n_ls = optax.tree_utils.tree_get(new_state, "num_linesearch_steps")
    z_out = jnp.where(ok, z_new, 0.5 * (z + prev_z))
    prev_out = jnp.where(ok, z, prev_z)
    # a failed step resets the curvature memory (its cached value/gradient are stale)
    state_out = select(ok, new_state, strong(opt.init(z_out)))
    return z_out, prev_out, state_out, v, norm(g), ok, n_ls


@dataclasses.dataclass(frozen=True)
class LBFGS:
    """optax L-BFGS with the zoom line search (strong Wolfe conditions)."""

    memory: int = 10
    linesearch_steps: int = 12
    name: ClassVar[str] = "lbfgs"
    default_steps: ClassVar[int] = 40
    gradient: ClassVar[bool] = True

    def __post_init__(self):
        _positive_int("LBFGS", "memory", self.memory)
        _positive_int("LBFGS", "linesearch_steps", self.linesearch_steps)

    def build(self, ctx: Context) -> "_LBFGSRun":
        """The running method for the harness (its init, step and checkpoint arrays)."""
        return _LBFGSRun(self, ctx)


class _LBFGSRun(_GradientRun):
    def __init__(self, cfg: LBFGS, ctx: Context):
        super().__init__(cfg, ctx, lbfgs_transform(cfg.memory, cfg.linesearch_steps))

    def init(self, z0):
        z0 = jnp.asarray(z0)
        return z0, z0, strong(self.opt.init(z0))

    def step(self, state, k):
        z, prev, opt_state = self._placed(state)
        z1, prev1, s1, v, gn, ok, n_ls = _lbfgs_step(
            z,
            prev,
            opt_state,
            *self._args(),
            memory=self.cfg.memory,
            linesearch_steps=self.cfg.linesearch_steps,
        )
        ok = bool(ok)
        grads = int(n_ls) + (1 if k == 0 else 0)
        return (z1, prev1, s1), StepInfo(
            np.asarray(z),
            float(v) if ok else math.nan,
            float(gn),
            self.n * grads,
            grads,
            0 if ok else 1,
        )
