"""Controllers as objects: each declares its gains, its state and its step
(``base.Controller``); SMC, SMC-TD and TDC (the sliding-mode family, gains ``Gains``) and
a PID with feedforward (``PIDGains``).

A controller object is static configuration (a frozen dataclass: its saturation and
allocation), held by ``Spec`` and so part of every compilation key; the nominal model and
the gains are traced inputs of its step. Your own controller is a subclass of
``Controller`` passed as ``Problem.build(controller=MyLaw())``: no registry
(docs/extending.md). The built-ins are also named ('smc', 'smctd', 'tdc', 'pid').
"""

from __future__ import annotations

import importlib
import pkgutil
from types import MappingProxyType

from wmr_jax.controllers import allocation
from wmr_jax.controllers.allocation import LITERAL, WEIGHTED, Allocation
from wmr_jax.controllers.base import (
    DEFAULT_W,
    HARD,
    SMC_GAINS,
    SMOOTH,
    Controller,
    Gains,
    Obs,
    RefSample,
    Saturation,
    SlidingMode,
    gains,
    saturation,
    validate_gains,
)
from wmr_jax.controllers.pid import PID, PIDGains
from wmr_jax.controllers.smc import SMC
from wmr_jax.controllers.smctd import SMCTD, TDC


def _discover() -> dict:
    """Every ``Controller`` subclass with a ``name`` defined in a module of this package:
    a new controller is one new module here (docs/extending.md). The sliding-mode family
    first (SMC-TD the default), then the others in module order."""
    found = {}
    for m in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        mod = importlib.import_module(f"{__name__}.{m.name}")
        for obj in vars(mod).values():
            if (
                isinstance(obj, type)
                and issubclass(obj, Controller)
                and obj.__module__ == mod.__name__
                and obj.name
            ):
                found[obj.name] = obj
    first = [n for n in ("smc", "smctd", "tdc") if n in found]
    return {n: found[n] for n in first + sorted(set(found) - set(first))}


BUILTINS = MappingProxyType(_discover())
"""The built-in controllers by name (read-only)."""


def get(controller, *, sat="smooth", alloc="weighted") -> Controller:
    """A controller object from itself or a built-in name ('smc', 'smctd', 'tdc',
    'pid'), built with ``sat`` and ``alloc`` (names or objects). ValueError names an
    unknown controller, saturation or allocation."""
    if isinstance(controller, Controller):
        return controller
    if isinstance(controller, type) and issubclass(controller, Controller):
        return controller(sat=sat, alloc=alloc)
    if not isinstance(controller, str) or controller not in BUILTINS:
        raise ValueError(
            f"unknown controller {controller!r}; choose from {', '.join(BUILTINS)} "
            "or pass a wmr_jax.controllers.Controller object"
        )
    return BUILTINS[controller](sat=sat, alloc=alloc)


def name_of(controller) -> str:
    """The name of a controller object or name."""
    return controller if isinstance(controller, str) else controller.name


__all__ = [
    "Controller",
    "SlidingMode",
    "Gains",
    "PIDGains",
    "Obs",
    "RefSample",
    "gains",
    "validate_gains",
    "SMC",
    "SMCTD",
    "TDC",
    "PID",
    "SMC_GAINS",
    "BUILTINS",
    "get",
    "name_of",
    "DEFAULT_W",
    "Allocation",
    "WEIGHTED",
    "LITERAL",
    "Saturation",
    "SMOOTH",
    "HARD",
    "saturation",
    "allocation",
]
