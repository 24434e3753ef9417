"""``Spec``: the static description of a closed loop (controller, options, model flags,
slots, loop policy), hashable and part of every compilation key; ``resolve`` decides its
open flags from a scenario."""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import numpy as np

from wmr_jax import controllers as _ctrl
from wmr_jax._util import is_concrete
from wmr_jax.model.actuator import check_delay, is_active
from wmr_jax.model.disturbances import has_noise
from wmr_jax.model.scenario import ALL_SLOTS, Scenario, active_slots


class Spec(NamedTuple):
    """Static description of the closed loop (hashable: part of the compilation key; a
    pytree node with no leaves, ``jax.tree_util.register_static``).

    Model flags (static): ``noise`` (the sensing path: noise draws and quantisation of
    ``scenario.sensing``) and ``actuator`` (input delay, torque lag, rate limit of
    ``scenario.actuator``). None (default) decides from concrete scenario values and takes
    the general path for traced ones; False drops the effect from the compiled code (no
    PRNG work or quantisation; no actuator state in the loop), and a
    scenario that has the effect then raises where its values are concrete.
    ``Spec.for_scenario`` sets the flags from a concrete (batch of) scenario(s).

    ``slots`` (static): (payload items, slip events, skid events), how many leading slots
    of each the plant evaluates at its 2 substeps + 1 stage times per control step. None
    decides from concrete values (``scenario.active_slots``) and evaluates all slots for
    traced ones. The slots left out must be empty (zero mass, slip ratio, skid velocity):
    their terms are exact zeros, so the results are those of all slots to round-off
    (tests/test_slots.py); a concrete scenario with an effect in a left-out slot raises.
    A traced scenario cannot be checked when the program is built: one with an effect in a
    left-out slot (e.g. a payload mass made a traced argument, on a problem whose slots
    came from a scenario without items) is not simulated and gets the status
    ``Status.UNSIMULATED``. To vary or differentiate such values, leave ``slots`` None (all
    slots for traced scenarios) or set enough of them.

    Attributes:
        controller: a ``Controller`` object (or a built-in's name).
        sat: the saturation, 'smooth' | 'hard'.
        alloc: the allocation, 'weighted' | 'literal'.
        td: the control period [s].
        substeps: RK4 substeps of the plant per control period.
        save: keep the trajectory (False: metrics only).
        noise: the sensing path: noise, quantisation (None: from the scenario).
        actuator: the actuator path (None: from the scenario).
        remat: reverse mode recomputes each control step (False: stores them).
        slots: (payload items, slip events, skid events) evaluated (None: from the
            scenario).
        unroll: loop policy: the unroll factor of the RK4 substep loop.
        nest_min: loop policy: horizons (control steps) above which the scan is nested
            in blocks of ~sqrt(n) steps for reverse-mode memory (``scan_remat``).
    """

    controller: object = "smctd"
    sat: str = "smooth"
    alloc: str = "weighted"
    td: float = 0.1
    substeps: int = 10
    save: bool = True
    noise: bool | None = None
    actuator: bool | None = None
    remat: bool = True
    slots: tuple | None = None
    unroll: int = 1
    nest_min: int = 1024

    @property
    def controller_name(self) -> str:
        """The controller's name ('smctd', ..., or a user's controller's ``name``)."""
        return _ctrl.name_of(self.controller)

    @classmethod
    def for_scenario(cls, scenario: Scenario, **fields) -> "Spec":
        """A Spec with ``fields`` and the model flags set from the concrete values of
        ``scenario`` (batched or not): the fastest code path that still simulates every
        effect the scenario holds. Traced scenarios leave the flags at None."""
        spec = cls(**fields)
        if not all(is_concrete(x) for x in jax.tree_util.tree_leaves(scenario)):
            return spec
        return spec._replace(
            noise=has_noise(scenario.sensing),
            actuator=is_active(scenario.actuator),
            slots=active_slots(scenario),
        )


jax.tree_util.register_static(Spec)  # a leafless pytree node: its value is in the treedef


def _flag(value, part, present, field, flag):
    concrete = all(is_concrete(x) for x in jax.tree_util.tree_leaves(part))
    if value is None:
        return present(part) if concrete else True
    if not value and concrete and present(part):
        raise ValueError(
            f"scenario.{field} is active (non-zero) but spec.{flag} is False; "
            "use Spec.for_scenario(scenario, ...)"
        )
    return bool(value)


def resolve(spec: Spec, scenario: Scenario) -> Spec:
    """Spec with its None flags decided (concrete scenario: from its values; traced: the
    general path), checking that a False flag does not drop an effect the scenario has
    and that a concrete delay is at most td."""
    act = scenario.actuator
    if all(is_concrete(x) for x in jax.tree_util.tree_leaves(act)):
        check_delay(act, spec.td)
    return spec._replace(
        controller=controller_of(spec),
        noise=_flag(spec.noise, scenario.sensing, has_noise, "sensing", "noise"),
        actuator=_flag(spec.actuator, act, is_active, "actuator", "actuator"),
        slots=_slots(spec.slots, scenario),
    )


def controller_of(spec: Spec):
    """The spec's controller object, its saturation and allocation those the spec names
    (``spec.sat`` and ``spec.alloc`` are authoritative: a ``_replace`` of either applies)."""
    c = _ctrl.get(spec.controller, sat=spec.sat, alloc=spec.alloc)
    if (c.sat.name, c.alloc.name) != (_name(spec.sat), _name(spec.alloc)):
        c = dataclasses.replace(c, sat=spec.sat, alloc=spec.alloc)
    return c


def _name(x) -> str:
    return x if isinstance(x, str) else x.name


_SLOT_NAMES = ("payload items", "slip events", "skid events")


def check_slots(slots) -> tuple:
    """``slots`` as a tuple of 3 ints in [0, ALL_SLOTS]; ValueError naming it otherwise."""
    try:
        ok = len(slots) == 3 and all(
            isinstance(n, int | np.integer) and not isinstance(n, bool) and 0 <= n <= m
            for n, m in zip(slots, ALL_SLOTS, strict=True)
        )
    except TypeError:
        ok = False
    if not ok:
        raise ValueError(
            "spec.slots must be (payload items, slip events, skid events), integers from "
            f"0 to {ALL_SLOTS}, got {slots!r}"
        )
    return tuple(int(n) for n in slots)


def _slots(value, scenario):
    concrete = all(is_concrete(x) for x in jax.tree_util.tree_leaves(scenario))
    if value is None:
        return active_slots(scenario) if concrete else ALL_SLOTS
    value = check_slots(value)
    if concrete:
        need = active_slots(scenario)
        for name, n, m in zip(_SLOT_NAMES, value, need, strict=True):
            if m > n:
                raise ValueError(
                    f"the scenario uses {m} {name} but spec.slots evaluates {n}; "
                    "use Spec.for_scenario(scenario, ...) or slots=None"
                )
    return value
