"""Gradient-free tuners in the same harness: CMA-ES (the ``cma`` package), random search,
and a grid over uniform (all-coordinates-equal) Lambda, psi, eps.

Each step scores a population of candidates on the training batch in one vmapped call
(population x scenarios closed loops) with the same smooth-saturation objective as the
gradient tuners; the step's candidate is the best training point seen so far, which the
harness scores on the held-out batch. Non-finite losses are replaced by a large finite
value (counted) so they never steer the search.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from .base import Context, StepInfo, _positive, _positive_int
from .objective import z_loss

BAD = 1e9  # loss given to a non-finite candidate

# population x scenarios closed loops in one call; a module-level jit of pytrees
_population_loss = jax.jit(jax.vmap(z_loss, in_axes=(0, None, None, None, None)))


def _check_popsize(owner, v):
    _positive_int(owner, "popsize", v, lo=0)
    if v == 1 and owner == "CMA":  # one candidate: no parents to recombine, no spread
        raise ValueError(f"{owner}.popsize must be 0 (automatic) or at least 2, got 1")


@dataclasses.dataclass(frozen=True)
class RandomSearch:
    """Log-uniform draws inside the bounds; step k uses the key fold_in(seed, k)."""

    popsize: int = 0  # candidates per step (0: 4 + 3 ln D)
    name: ClassVar[str] = "random"
    default_steps: ClassVar[int] = 60
    gradient: ClassVar[bool] = False

    def __post_init__(self):
        _check_popsize("RandomSearch", self.popsize)

    def build(self, ctx: Context):
        """The running method for the harness (its init, step and checkpoint arrays)."""
        return _RandomRun(self, ctx)


@dataclasses.dataclass(frozen=True)
class Grid:
    """Uniform (all-coordinates-equal) Lambda, psi, eps on log grids."""

    n_grid: int = 7  # grid points per axis
    popsize: int = 0
    name: ClassVar[str] = "grid"
    default_steps: ClassVar[int] = 60
    gradient: ClassVar[bool] = False

    def __post_init__(self):
        _check_popsize("Grid", self.popsize)
        _positive_int("Grid", "n_grid", self.n_grid, lo=2)

    def build(self, ctx: Context):
        """The running method for the harness (its init, step and checkpoint arrays)."""
        return _GridRun(self, ctx)


@dataclasses.dataclass(frozen=True)
class CMA:
    """CMA-ES (the optional ``cma`` package) in z space."""

    popsize: int = 0
    sigma0: float = 0.5  # initial step in z
    resample: int = 0  # a fresh training batch every K generations, shared by the whole
    # generation (common random numbers); the candidate is then the search mean (0: off)
    name: ClassVar[str] = "cma"
    default_steps: ClassVar[int] = 60
    gradient: ClassVar[bool] = False

    def __post_init__(self):
        _check_popsize("CMA", self.popsize)
        _positive("CMA", "sigma0", self.sigma0)
        _positive_int("CMA", "resample", self.resample, lo=0)

    def build(self, ctx: Context):
        """The running method for the harness (its init, step and checkpoint arrays)."""
        return _CMARun(self, ctx)


class _Population:
    def __init__(self, cfg, ctx: Context):
        self.cfg, self.ctx, self.name = cfg, ctx, cfg.name
        self.n = ctx.train.n
        self.popsize = cfg.popsize or (4 + int(3 * math.log(ctx.param.dim)))

    def score(self, Z, k: int = 0):
        """The population's losses on the training batch (with ``resample``, step k's
        batch, the same for every candidate: tuners/stochastic.py)."""
        c, k_res = self.ctx, getattr(self.cfg, "resample", 0)
        data = c.sampler(k // k_res) if k_res and c.sampler is not None else c.train
        Z = jnp.asarray(np.asarray(Z), c.problem.q0.dtype)
        f = np.asarray(_population_loss(Z, c.problem, c.param, c.objective, data), float)
        bad = ~np.isfinite(f)
        return np.where(bad, BAD, f), int(bad.sum())

    def _best(self, state, Z, f):
        i = int(np.argmin(f))
        if f[i] < state["best_f"]:
            state = dict(state, best_f=float(f[i]), best_z=np.asarray(Z[i], float))
        return state

    def _info(self, state, P, nonfinite):
        tr = state["best_f"] if state["best_f"] < BAD else math.nan
        return StepInfo(np.asarray(state["best_z"]), tr, math.nan, P * self.n, 0, nonfinite)


class _RandomRun(_Population):
    def init(self, z0):
        return {"best_z": np.asarray(z0, float), "best_f": math.inf}

    def step(self, state, k):
        key = jax.random.fold_in(jax.random.PRNGKey(self.ctx.seed + 7919), k)
        Z = np.asarray(self.ctx.param.sample_z(key, self.popsize))
        f, nf = self.score(Z)
        state = self._best(state, Z, f)
        return state, self._info(state, len(Z), nf)

    def to_arrays(self, state):
        return {"best_z": state["best_z"], "best_f": state["best_f"]}

    def from_arrays(self, d, z0):
        """The best point so far: best_z finite with the shape of z0, best_f a loss or inf
        (ValueError naming the array)."""
        z, f = np.asarray(d["best_z"], float), float(d["best_f"])
        if z.shape != np.shape(z0) or not np.all(np.isfinite(z)):
            raise ValueError(f"m_best_z must be {np.shape(z0)} finite numbers")
        if math.isnan(f) or f == -math.inf:
            raise ValueError(f"m_best_f must be a loss or inf, got {f}")
        return {"best_z": z, "best_f": f}


class _GridRun(_Population):
    """Cell midpoints inside the bounds, visited in a seeded random order so a run cut
    short by the budget still covers the box."""

    def __init__(self, cfg, ctx):
        super().__init__(cfg, ctx)
        p, n = ctx.param, cfg.n_grid
        axes = []
        for q in p._tuned():
            if q.name == "w":
                continue
            lo, hi = p.bounds.of(q)
            axes.append(lo * (hi / lo) ** ((np.arange(n) + 0.5) / n))
        pts = list(itertools.product(*axes))
        order = np.random.default_rng(ctx.seed).permutation(len(pts))
        self.points = np.stack([p.uniform_z(*pts[i]) for i in order])

    def init(self, z0):
        return {"best_z": np.asarray(z0, float), "best_f": math.inf}

    def step(self, state, k):
        P = self.popsize
        idx = (np.arange(k * P, (k + 1) * P)) % len(self.points)  # wraps once exhausted
        Z = self.points[idx]
        f, nf = self.score(Z)
        state = self._best(state, Z, f)
        return state, self._info(state, len(Z), nf)

    to_arrays = _RandomRun.to_arrays
    from_arrays = _RandomRun.from_arrays


def _import_cma():
    try:
        import cma
    except ImportError:
        raise ValueError(
            "method 'cma' needs the optional package 'cma': "
            "pip install 'wmr-jax[cma]' (or pip install cma)"
        ) from None
    return cma


class _CMARun(_Population):
    """CMA-ES's state is a Python object, so a checkpoint stores every generation's
    (solutions, losses) instead and a resume replays ask/tell from the same seed, which
    rebuilds the identical state without simulating."""

    def __init__(self, cfg, ctx):
        super().__init__(cfg, ctx)
        self.cma = _import_cma()

    def _new(self, z0):
        opts = {
            "seed": self.ctx.seed + 1,
            "popsize": self.popsize,
            "verbose": -9,
            "verb_log": 0,
            "verb_disp": 0,
            "tolx": 1e-12,
            "tolfun": 1e-12,
            "tolflatfitness": 10**9,
            "tolstagnation": 10**9,
            "maxiter": 10**9,
        }
        return self.cma.CMAEvolutionStrategy(np.asarray(z0, float).tolist(), self.cfg.sigma0, opts)

    def init(self, z0):
        return {
            "es": self._new(z0),
            "X": [],
            "F": [],
            "best_z": np.asarray(z0, float),
            "best_f": math.inf,
        }

    def step(self, state, k):
        es = state["es"]
        X = np.asarray(es.ask(), float)
        f, nf = self.score(X, k)
        es.tell(list(X), f.tolist())
        state = self._best(dict(state, X=state["X"] + [X], F=state["F"] + [f]), X, f)
        if not self.cfg.resample:
            return state, self._info(state, len(X), nf)
        # losses on different batches do not compare: the candidate is the search mean
        tr = float(np.mean(f)) if np.all(f < BAD) else math.nan
        return state, StepInfo(np.asarray(es.mean, float), tr, math.nan, len(X) * self.n, 0, nf)

    def to_arrays(self, state):
        D, P = self.ctx.param.dim, self.popsize
        return {
            "X": np.asarray(state["X"], float).reshape(-1, P, D),
            "F": np.asarray(state["F"], float).reshape(-1, P),
            "best_z": state["best_z"],
            "best_f": state["best_f"],
        }

    def from_arrays(self, d, z0):
        """Replay the stored generations X (finite), F (finite: non-finite losses are
        stored as BAD) through a fresh CMA-ES; best_z/best_f as for random search."""
        try:
            X, F = np.asarray(d["X"], float), np.asarray(d["F"], float)
            if not (np.all(np.isfinite(X)) and np.all(np.isfinite(F))) or len(X) != len(F):
                raise ValueError("m_X and m_F must be finite, one row of F per generation")
            best = _RandomRun.from_arrays(self, d, z0)
            st = self.init(z0)
            for Xi, Fi in zip(X, F, strict=True):
                Xa = np.asarray(st["es"].ask(), float)
                if Xa.shape != Xi.shape or not np.allclose(Xa, Xi, rtol=1e-9, atol=1e-12):
                    raise ValueError("replayed CMA-ES generation differs from the checkpoint")
                st["es"].tell(list(Xi), Fi.tolist())
            st.update(X=list(X), F=list(F), **best)
        except KeyError as e:
            raise ValueError(f"checkpoint CMA-ES state is missing {e}") from None
        return st
