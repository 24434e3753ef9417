"""Controllers sharing one interface (init, step): SMC, SMC-TD, TDC, and registered ones.

A controller factory has the signature ``factory(nominal, td, *, sat, alloc) -> Controller``
(``sat`` a ``Saturation``, ``alloc`` an ``Allocation``; a factory may ignore them).
``register(name, factory)`` adds a user's controller so that ``make(name, ...)`` (and
therefore ``wmr_jax.simulate(controller=name)`` and the tuners) build it like the
built-ins. docs/your_robot.md shows a computed-torque PD example.
"""

from __future__ import annotations

from typing import Callable

from wmr_jax.controllers import allocation
from wmr_jax.controllers.allocation import LITERAL, WEIGHTED, Allocation
from wmr_jax.controllers.base import (
    DEFAULT_W,
    HARD,
    SMOOTH,
    Controller,
    Gains,
    Obs,
    RefSample,
    Saturation,
    gains,
    saturation,
    validate_gains,
)
from wmr_jax.controllers.smc import smc
from wmr_jax.controllers.smctd import smctd, tdc

BUILTINS = ("smc", "smctd", "tdc")
CONTROLLERS: dict[str, Callable] = {"smc": smc, "smctd": smctd, "tdc": tdc}


def register(name: str, factory: Callable, *, overwrite: bool = False) -> Callable:
    """Add ``factory(nominal, td, *, sat, alloc) -> Controller`` under ``name``.

    Refuses a built-in name ('smc', 'smctd', 'tdc') or an already registered one unless
    ``overwrite=True``. Note: compiled closed loops are cached by controller name, so
    re-registering a name in a running process should be followed by
    ``jax.clear_caches()`` and a fresh ``simulate`` call path. Returns the factory (so it
    can be used as a decorator through ``functools.partial``)."""
    if not isinstance(name, str) or not name.strip() or name != name.strip():
        raise ValueError(
            f"controller name must be a non-empty string without surrounding spaces, got {name!r}"
        )
    if not callable(factory):
        raise ValueError(
            f"controller factory for {name!r} must be callable, got {type(factory).__name__}"
        )
    if name in CONTROLLERS and not overwrite:
        what = "a built-in controller" if name in BUILTINS else "already registered"
        raise ValueError(f"controller name {name!r} is {what}; pass overwrite=True to replace it")
    CONTROLLERS[name] = factory
    return factory


def unregister(name: str) -> None:
    """Remove a user-registered controller (built-ins cannot be removed)."""
    if name in BUILTINS:
        raise ValueError(f"controller {name!r} is built in and cannot be unregistered")
    if name not in CONTROLLERS:
        raise ValueError(f"controller {name!r} is not registered")
    del CONTROLLERS[name]


def make(name: str, nominal, td: float, *, sat="smooth", alloc="weighted") -> Controller:
    """Build a registered controller by name ('smc', 'smctd', 'tdc' or a user's).

    ``sat`` ('smooth' | 'hard' | Saturation) and ``alloc`` ('weighted' | 'literal' |
    Allocation) are converted to objects here, once."""
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; choose from {sorted(CONTROLLERS)}")
    ctrl = CONTROLLERS[name](nominal, td, sat=saturation(sat), alloc=allocation.get(alloc))
    if not (callable(getattr(ctrl, "init", None)) and callable(getattr(ctrl, "step", None))):
        raise ValueError(
            f"controller factory {name!r} must return a Controller with init "
            f"and step, got {type(ctrl).__name__}"
        )
    return ctrl


__all__ = [
    "Controller",
    "Gains",
    "Obs",
    "RefSample",
    "gains",
    "validate_gains",
    "smc",
    "smctd",
    "tdc",
    "make",
    "register",
    "unregister",
    "CONTROLLERS",
    "BUILTINS",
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
