"""CMA-ES explores, Adam polishes: the default tuner of ``wmr tune`` (issue 25).

From the default gains Adam descends into the nearest basin of the path-error loss and
stays there (Λ_x about 4, ε_x about 0.3 on every seed: 0.89-0.94 mm on the yardstick).
CMA-ES's population leaves it for a basin of larger Λ_x and a thinner boundary layer, but
on 16 fixed scenarios it fits those draws and its held-out selection may keep an early
generation. Run one after the other in one harness run, the gradient on fresh batches
from the best held-out point of the search is what finds the tuned gains (docs/tuning.md,
"The default: CMA-ES explores, Adam polishes").

``Hybrid(explore=E)``: steps 0..E-1 are CMA-ES generations on the fixed training batch
(early stopping does not end them); at step E Adam starts from the harness's best
held-out candidate so far, with its own step-size schedule over the remaining steps,
fresh training batches and the averaged iterate; the early-stopping count restarts. The
held-out selection spans both phases. A checkpoint holds both phases' arrays (``e_``
CMA-ES, ``p_`` Adam) and the phase, so a resumed run continues either.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import numpy as np

from .base import Context, _positive_int
from .gradient import Adam
from .population import CMA


@dataclasses.dataclass(frozen=True)
class Hybrid:
    """``explore`` CMA-ES generations, then Adam from the best held-out point."""

    explore: int = 40  # CMA-ES generations before Adam takes over
    cma: CMA = CMA()
    adam: Adam = Adam()
    name: ClassVar[str] = "hybrid"
    default_steps: ClassVar[int] = 160  # 40 generations + 120 Adam steps
    gradient: ClassVar[bool] = False  # the first candidates are a population's

    def __post_init__(self):
        _positive_int("Hybrid", "explore", self.explore)
        for n, cls in (("cma", CMA), ("adam", Adam)):
            if not isinstance(getattr(self, n), cls):
                raise ValueError(f"Hybrid.{n} must be a tuning.tuners.{cls.__name__}")

    @property
    def popsize(self) -> int:  # the search's population (memory.check_tune; 0: CMA's default)
        return self.cma.popsize

    @property
    def resample(self) -> int:  # the training batches the polish draws (autotune's pool)
        return self.adam.resample

    def build(self, ctx: Context) -> "_HybridRun":
        if ctx.steps <= self.explore:
            raise ValueError(
                f"Hybrid: {ctx.steps} steps leave no Adam step after {self.explore} "
                f"CMA-ES generations (give more steps or a smaller explore)"
            )
        return _HybridRun(self, ctx)


class _HybridRun:
    def __init__(self, cfg: Hybrid, ctx: Context):
        self.cfg, self.ctx, self.name, self.n = cfg, ctx, cfg.name, ctx.train.n
        self.switch_at = cfg.explore  # the harness calls switch() before this step
        self.explore = cfg.cma.build(ctx)
        self.polish = cfg.adam.build(ctx._replace(steps=ctx.steps - cfg.explore))

    def init(self, z0):
        z0 = np.asarray(z0, float)
        return {"phase": 0, "e": self.explore.init(z0), "p": self.polish.init(z0), "z0": z0}

    def switch(self, state, best_z):
        """Adam's state at ``best_z`` (the harness's best held-out point)."""
        z0 = np.asarray(best_z, float)
        return dict(state, phase=1, p=self.polish.init(z0))

    def step(self, state, k):
        if state["phase"] == 0:
            e, info = self.explore.step(state["e"], k)
            return dict(state, e=e), info
        p, info = self.polish.step(state["p"], k - self.cfg.explore)
        return dict(state, p=p), info

    def to_arrays(self, state):
        d = {"phase": np.array(state["phase"])}
        d.update({f"e_{k}": v for k, v in self.explore.to_arrays(state["e"]).items()})
        d.update({f"p_{k}": v for k, v in self.polish.to_arrays(state["p"]).items()})
        return d

    def from_arrays(self, d, z0):
        phase = int(d["phase"])
        if phase not in (0, 1):
            raise ValueError(f"m_phase must be 0 (CMA-ES) or 1 (Adam), got {phase}")
        e = self.explore.from_arrays({k[2:]: v for k, v in d.items() if k[:2] == "e_"}, z0)
        p = self.polish.from_arrays({k[2:]: v for k, v in d.items() if k[:2] == "p_"}, z0)
        return {"phase": phase, "e": e, "p": p, "z0": np.asarray(z0, float)}
