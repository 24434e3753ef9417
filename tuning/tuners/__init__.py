"""Tuners: gradient (optax Adam, L-BFGS) and gradient-free (CMA-ES, random search, grid),
all config objects with ``build(ctx)``, driven by one harness (``harness.run``)."""

from .base import Context, StepInfo, Stopping
from .gradient import LBFGS, Adam
from .hybrid import Hybrid
from .objective import Objective
from .parameterize import Bounds, Parameterization, parse_bounds
from .population import CMA, Grid, RandomSearch

TUNERS = {c.name: c for c in (Adam, LBFGS, CMA, RandomSearch, Grid, Hybrid)}
METHODS = tuple(TUNERS)


def get(name: str, **hyper):
    """A tuner config by name ('hybrid' | 'adam' | 'lbfgs' | 'cma' | 'random' | 'grid').
    For 'hybrid', Adam's and CMA-ES's hyperparameters go to its two phases (``lr``,
    ``resample``, ``ema`` to Adam, ``popsize`` to CMA-ES)."""
    if not isinstance(name, str) or name not in TUNERS:
        raise ValueError(f"unknown tuner {name!r}; choose from {', '.join(METHODS)}")
    if name == "hybrid":
        cma = {k: hyper.pop(k) for k in ("popsize", "sigma0") if k in hyper}
        adam = {k: hyper.pop(k) for k in list(hyper) if k in Adam.__dataclass_fields__}
        return Hybrid(cma=CMA(**cma), adam=Adam(**adam), **hyper)
    return TUNERS[name](**hyper)


__all__ = [
    "Hybrid",
    "Adam",
    "LBFGS",
    "CMA",
    "RandomSearch",
    "Grid",
    "Objective",
    "Stopping",
    "Context",
    "StepInfo",
    "Bounds",
    "Parameterization",
    "parse_bounds",
    "TUNERS",
    "METHODS",
    "get",
]
