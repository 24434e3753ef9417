"""Tuners: gradient (optax Adam, L-BFGS) and gradient-free (CMA-ES, random search, grid),
all config objects with ``build(ctx)``, driven by one harness (``harness.run``)."""

from .base import Context, StepInfo, Stopping
from .gradient import LBFGS, Adam
from .objective import Objective
from .parameterize import Bounds, Parameterization, parse_bounds
from .population import CMA, Grid, RandomSearch

TUNERS = {c.name: c for c in (Adam, LBFGS, CMA, RandomSearch, Grid)}
METHODS = tuple(TUNERS)


def get(name: str, **hyper):
    """A tuner config by name ('adam' | 'lbfgs' | 'cma' | 'random' | 'grid')."""
    if not isinstance(name, str) or name not in TUNERS:
        raise ValueError(f"unknown tuner {name!r}; choose from {', '.join(METHODS)}")
    return TUNERS[name](**hyper)


__all__ = [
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
