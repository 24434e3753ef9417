"""Compatibility module: the closed loop and the entry points now live in ``status``,
``plant``, ``loop`` and ``sim``; this re-exports their names for today's callers.

Setting ``rollout._NEST_MIN`` (used by tests and benchmarks) sets it in ``loop``.
"""

from __future__ import annotations

import sys
import types

from . import loop as _loop
from .loop import SimResult, Spec, _scan_remat, closed_loop, scan_remat  # noqa: F401
from .plant import _fast_plant, exogenous, fast_plant, plant_rhs, plant_rhs_tv  # noqa: F401
from .sim import OpenLoopResult, _compiled, simulate, simulate_open_loop  # noqa: F401
from .status import ERROR_BOUND, NONFINITE, OK, STATUS_NAMES, Status  # noqa: F401

_FORWARDED = ("_NEST_MIN", "_UNROLL")


class _Module(types.ModuleType):
    def __getattr__(self, name):
        if name in _FORWARDED:
            return getattr(_loop, name)
        raise AttributeError(f"module {self.__name__!r} has no attribute {name!r}")

    def __setattr__(self, name, value):
        if name in _FORWARDED:
            setattr(_loop, name, value)
        else:
            super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Module
