"""A ``Problem``: everything about a closed-loop study that is not tuned or sampled.

A ``Problem`` fixes the path (sampled on the control grid), the controller and its static
options (``Spec``), the controller's nominal model and the initial state. The true plants
and scenarios are a ``scenario.Batch``; ``wmr_jax.closed_loop(problem, plant, gains,
scenario)`` is the closed loop of one of them.

``Problem`` is a NamedTuple pytree whose static fields, ``spec`` (a ``Spec``) and
``label`` (a ``Label``: ``size_m``, ``path_name``), are NamedTuples registered with
``jax.tree_util.register_static``: leafless nodes whose values are part of the
compilation key, so a plain ``jax.jit`` caches correctly across problems.
``Problem.build`` is the one validation path of every entry point.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from wmr_jax import controllers as _ctrl
from wmr_jax._util import as_float, check_number, check_positive_int, check_time_step, is_concrete
from wmr_jax.model import support as _support
from wmr_jax.model.params import RobotParams
from wmr_jax.model.scenario import Batch, active_slots
from wmr_jax.paths import Path, Reference
from wmr_jax.paths import get as _get_path
from wmr_jax.simulation.spec import Spec, check_slots, controller_of

MAX_STEPS = 10_000_000  # control steps of one run (t_final / td)
STORE_BYTES = 256 * 2**20  # reverse mode stores the steps below this (Problem.for_batch)


def check_horizon(td: float, t_final: float) -> int:
    """The number of control steps of a run; refuses t_final < td and absurd horizons."""
    if t_final < td:
        raise ValueError(f"t_final ({t_final}) must be at least td ({td})")
    ratio = t_final / td  # inf for t_final = 1e308 (int() would raise OverflowError)
    if not ratio < MAX_STEPS + 0.5:  # also inf and nan
        raise ValueError(
            f"t_final / td = {t_final:g} / {td:g} = {ratio:.3g} control steps exceeds "
            f"the limit of {MAX_STEPS:,} per run"
        )
    return int(round(ratio))


class Label(NamedTuple):
    """The path's size and name (static, for reports: Table II percentages)."""

    size_m: float = 1.0  # the path's size [m]
    path_name: str = ""


jax.tree_util.register_static(Label)


class Problem(NamedTuple):
    """What is simulated: reference, controller spec, nominal model, initial state
    (``Problem.build`` validates one).

    Attributes:
        ref: the reference sampled at the controller instants.
        nominal: the controller's model.
        q0: (5,) the initial configuration.
        eta0: (2,) the initial wheel rates [rad/s].
        div_bound: a run whose path error exceeds this [m] has diverged.
        metrics_from: the metrics count samples from this time [s] on.
        spec: static: controller, sat, alloc, td, substeps, save, model flags, slots.
        label: static: the path's size and name.
        support: the robot's supports (``wmr_jax.model.support.Model``): the loop then
            checks tip-over and traction every step (``Status.TIPPED``,
            ``Status.TRACTION``); None: no check (a planar model that cannot tip).
        motor: (2,) the motor line (stall torque [N m], no-load speed [rad/s], both at
            the wheel): the plant applies at most the torque band of the wheel's speed
            at each control instant (``support.torque_band``); None: only the
            scenario's ``tau_max``.
    """

    ref: Reference
    nominal: RobotParams
    q0: jax.Array
    eta0: jax.Array
    div_bound: jax.Array
    metrics_from: jax.Array
    spec: Spec = Spec()
    label: Label = Label()
    support: _support.Model | None = None
    motor: jax.Array | None = None

    @classmethod
    def from_reference(
        cls,
        ref: Reference,
        nominal: RobotParams,
        spec: Spec = Spec(),
        *,
        q0=None,
        eta0=None,
        div_bound=1.0,
        metrics_from=0.0,
        size_m: float = 1.0,
        path_name: str = "",
        support: _support.Model | None = None,
        motor=None,
    ) -> "Problem":
        """A ``Problem`` around a reference already sampled on the control grid (no checks:
        traceable; ``build`` validates). q0, eta0 default to the reference's start."""
        dt = ref.t.dtype
        if q0 is None or eta0 is None:
            concrete = is_concrete(ref.q)
            q, qd = (np.asarray(ref.q), np.asarray(ref.qd)) if concrete else (ref.q, ref.qd)
            q0 = jnp.asarray(q[0]) if q0 is None else q0  # host slices: no eager programs
            eta0 = jnp.asarray(qd[0, 3:5]) if eta0 is None else eta0
        return cls(
            ref,
            nominal,
            jnp.asarray(q0, dt),
            jnp.asarray(eta0, dt),
            jnp.asarray(div_bound, dt),
            jnp.asarray(metrics_from, dt),
            spec,
            Label(size_m, path_name),
            support,
            None if motor is None else jnp.asarray(motor, dt),
        )

    @property
    def size_m(self) -> float:
        """The path's size [m] (static; Table II percentages)."""
        return self.label.size_m

    @property
    def path_name(self) -> str:
        """The path's name (static; for reports)."""
        return self.label.path_name

    @property
    def t_final(self) -> float:
        """The horizon [s], the last reference instant, in float64: ``n_steps * td`` to 12
        significant digits (the decimal given for a horizon on the ``td`` grid, e.g.
        26.1, never its float32 26.100000381469727) when that is the stored instant in
        the reference's dtype, else the stored instant."""
        last = np.asarray(self.ref.t)[-1]
        given = float(f"{self.n_steps * self.spec.td:.12g}")
        return given if np.asarray(given, last.dtype) == last else float(last)

    @property
    def n_steps(self) -> int:
        """The number of control steps N."""
        return int(self.ref.t.shape[0]) - 1

    def with_spec(self, **fields) -> "Problem":
        """The same problem with some ``Spec`` fields replaced (e.g. sat='hard'; the
        controller object follows a new ``sat`` or ``alloc``)."""
        spec = self.spec._replace(**fields)
        return self._replace(spec=spec._replace(controller=controller_of(spec)))

    def for_batch(self, batch: Batch, *, actuator: bool | None = None) -> "Problem":
        """The problem with the model flags (sensor noise, actuator) decided from a concrete
        batch: the fastest compiled path that still simulates every effect it holds; and
        ``spec.remat`` off when reverse mode can store the batch's steps in
        ``STORE_BYTES`` (no recomputation in the backward pass, one trace less).

        ``actuator=True`` keeps the actuator path even for a batch without delay or lag,
        so that batches with and without share one compiled program (its results at zero
        delay and lag equal the plain path's to round-off: tests/test_actuator.py).

        ``spec.slots`` becomes the payload, slip and skid slots the batch uses
        (``Spec.slots``), at least those ``spec.slots`` already holds: a problem made
        with ``with_slots(*batches)`` keeps one compiled program for all of them."""
        s = Spec.for_scenario(batch.scenario)
        if actuator is not None and not actuator and s.actuator:
            raise ValueError("actuator=False but the batch has an actuator delay or lag")
        act = s.actuator if actuator is None else bool(actuator)
        n = self.ref.t.shape[0] - 1
        itemsize = jnp.dtype(self.ref.t.dtype).itemsize
        stored = batch.n * n * self.spec.substeps * 256 * itemsize  # ~0.7 KB measured, f32
        slots = _cover(self.spec.slots, s.slots)
        return self.with_spec(noise=s.noise, actuator=act, remat=stored > STORE_BYTES, slots=slots)

    def with_slots(self, *batches: Batch) -> "Problem":
        """The problem with ``spec.slots`` covering every batch given (and what it already
        holds): ``for_batch`` and ``evaluate`` then compile one program for all of them,
        e.g. a tuner's training, held-out and test batches."""
        return self.with_spec(
            slots=_cover(self.spec.slots, active_slots(*(b.scenario for b in batches)))
        )


def _cover(have, need) -> tuple:
    """The slots ``need`` asks for, and at least those ``have`` holds (None: nothing)."""
    if have is None:
        return need
    return tuple(max(x, y) for x, y in zip(check_slots(have), need, strict=True))


def build(
    path: Path | str = "circle",
    controller="smctd",
    *,
    td: float = 0.1,
    t_final: float | None = None,
    substeps: int = 10,
    sat: str = "smooth",
    alloc: str = "weighted",
    nominal: RobotParams | None = None,
    div_bound: float = 1.0,
    metrics_from: float = 0.0,
    save: bool = False,
    q0=None,
    eta0=None,
    literal: bool = False,
    ref: Reference | None = None,
    support=None,
    motor=None,
) -> Problem:
    """A ``Problem`` for a path and a controller: the one validation path of every entry
    point (ValueError names the argument). Over 60 lines: the arguments' docs.

    Args:
      path: a ``Path`` or a built-in name ('circle', 'lawnmower', 'figure8'); ``literal``
        picks the paper-literal circle / lawn mower.
      controller: a ``Controller`` object, or a built-in's name 'smc' | 'smctd' | 'tdc' |
        'pid' built with ``sat`` 'smooth' | 'hard' and ``alloc`` 'weighted' | 'literal'
        (a given object keeps its own).
      td: the control period [s]; ``substeps`` RK4 substeps of the plant per period.
      t_final: the horizon [s] (default: the path's).
      nominal: the controller's model (default Drishti, 35 kg); the path is sampled for it.
      div_bound: a run whose path error exceeds this [m] has diverged.
      metrics_from: metrics count samples from this time [s] on.
      save: keep the trajectories (else metrics only).
      q0, eta0: the initial configuration (5,) and wheel rates (2,) (default: the
        reference's start).
      ref: a reference already sampled on the control grid, used instead of sampling.
      support: tip-over and traction checked every step: a ``wmr_jax.Robot`` with
        casters (its ``model.support.Model``) or a ``Model``; None: not checked.
      motor: (stall torque [N m], no-load speed [rad/s]) at the wheel, the DC motor's
        line (``robot.motor_line``); None: the torque limit alone.
    """
    p = _get_path(path, literal=literal) if isinstance(path, str) else path
    if not isinstance(p, Path):
        raise ValueError(f"path must be a wmr_jax.Path or a path name, got {type(path).__name__}")
    td = check_time_step("td", td)
    substeps = check_positive_int("substeps", substeps)
    t_final = p.t_final if t_final is None else check_time_step("t_final", t_final)
    check_horizon(td, t_final)
    div_bound = check_time_step("div_bound", div_bound)
    check_number("metrics_from", metrics_from, noun="number of seconds")
    if nominal is not None and not isinstance(nominal, RobotParams):
        raise ValueError(f"nominal must be a wmr_jax.RobotParams, got {type(nominal).__name__}")
    nominal = RobotParams.drishti() if nominal is None else nominal.validate()
    ctrl = _ctrl.get(controller, sat=sat, alloc=alloc)  # eager checks of the names
    ref = p.sample(nominal, t_final, td) if ref is None else ref
    spec = Spec(ctrl, ctrl.sat.name, ctrl.alloc.name, float(td), int(substeps), bool(save))
    return Problem.from_reference(
        ref,
        nominal,
        spec,
        q0=_initial("q0", q0, (5,)),
        eta0=_initial("eta0", eta0, (2,)),
        div_bound=div_bound,
        metrics_from=float(metrics_from),
        size_m=float(p.size_m),
        path_name=p.name,
        support=_support_of(support),
        motor=_motor(motor),
    )


def _motor(motor):
    """(stall torque, no-load speed), both finite and positive, or None."""
    if motor is None:
        return None
    v = np.asarray(motor, np.float64).reshape(-1)
    if v.shape != (2,) or not (np.all(np.isfinite(v)) and np.all(v > 0)):
        raise ValueError(
            "motor must be (stall_torque [N m], no_load_speed [rad/s]), both finite and "
            f"positive, got {motor!r}"
        )
    return tuple(float(x) for x in v)


def _support_of(support):
    """The loop's support model of ``support`` (a Robot with casters, a Model, None)."""
    if support is None or isinstance(support, _support.Model):
        return support
    if hasattr(support, "casters"):
        from wmr_jax.model.robot import support_model

        model = support_model(support)
        if model is not None:
            return model
    raise ValueError(
        f"support must be a wmr_jax.Robot with casters or a support Model, got "
        f"{type(support).__name__}"
    )


def _initial(name: str, v, shape):
    """An initial state given by the user: a finite float array of ``shape`` (or None)."""
    if v is None:
        return None
    v = as_float(v, name)
    if v.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {v.shape}")
    if is_concrete(v) and not bool(jnp.all(jnp.isfinite(v))):
        raise ValueError(f"{name} must be finite, got {v}")
    return v


Problem.build = staticmethod(build)  # type: ignore[attr-defined]
