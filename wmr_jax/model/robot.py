"""A robot as its file states it: the rigid body (``[robot]``), what its drive can do
(``[limits]``) and what changes from one run to the next (``[uncertainty]``).

``load(path)`` reads all three; ``distribution(robot, ...)`` is the scenario distribution a
study of that robot uses when it is not given one: the built-in preset scaled to the robot
(docs/your_robot.md, "The default distribution"), the robot's torque limit, then the keys of
its ``[uncertainty]`` table. For Drishti every scale factor is 1 and the presets are as
documented in ``distributions.preset``.
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp

from wmr_jax._files import read_toml
from wmr_jax.model import _robot_file as _rf
from wmr_jax.model import distributions as _dists
from wmr_jax.model import placement as _placement
from wmr_jax.model import quantity as Q
from wmr_jax.model import support as _sup
from wmr_jax.model._robot_file import _check_keys, casters, read_toml_table
from wmr_jax.model.distributions import Distribution
from wmr_jax.model.params import RobotParams

# Drishti's geometry that the presets' ranges are stated against (RobotParams.drishti())
_CASTER_X = -0.374  # m, the paper's caster 0.374 m behind the axle


@dataclasses.dataclass(frozen=True)
class Limits:
    """What the drive can do, one declared quantity per field; ``inf``: not stated.

    The motor line (``stall_torque``, ``no_load_speed``, both at the wheel, after the
    gearbox) gives the available torque at wheel speed w as the voltage band
    [-ts (1 + w / w0), ts (1 - w / w0)] intersected with +-``torque_max``;
    ``wheel_speed_max`` defaults to ``no_load_speed``.
    """

    torque_max: float = Q.field(
        math.inf, units="N m", constraint="positive", plausible=(1e-3, 1e5), inf_ok=True,
        doc="the driver's torque limit per wheel: commands are clipped to +-torque_max",
    )  # fmt: skip
    wheel_speed_max: float = Q.field(
        math.inf, units="rad/s", constraint="positive", plausible=(0.1, 1e4), inf_ok=True,
        doc="a path whose reference needs a faster wheel is refused (default: no_load_speed)",
    )  # fmt: skip
    v_max: float = Q.field(
        math.inf, units="m/s", constraint="positive", plausible=(1e-3, 100.0), inf_ok=True,
        doc="a path faster than this at the tracked point is refused",
    )  # fmt: skip
    stall_torque: float = Q.field(
        math.inf, units="N m", constraint="positive", plausible=(1e-3, 1e5), inf_ok=True,
        doc="the motor's stall torque at the wheel (the motor line)",
    )  # fmt: skip
    no_load_speed: float = Q.field(
        math.inf, units="rad/s", constraint="positive", plausible=(0.1, 1e4), inf_ok=True,
        doc="the motor's no-load speed at the wheel (the motor line)",
    )  # fmt: skip

    def __post_init__(self):
        for q in LIMITS:
            object.__setattr__(self, q.name, float(q.check(getattr(self, q.name), "limits")))
        if math.isfinite(self.stall_torque) != math.isfinite(self.no_load_speed):
            raise ValueError(
                "limits: stall_torque and no_load_speed go together (the motor line), "
                f"got stall_torque = {self.stall_torque}, no_load_speed = {self.no_load_speed}"
            )
        if self.wheel_speed_max == math.inf:
            object.__setattr__(self, "wheel_speed_max", self.no_load_speed)

    def to_dict(self) -> dict:
        """The stated limits only (the JSON of gains.json: no infinities)."""
        return {
            q.name: getattr(self, q.name) for q in LIMITS if math.isfinite(getattr(self, q.name))
        }

    @classmethod
    def from_dict(cls, table: dict, where: str = "[limits]") -> "Limits":
        """The limits of a ``[limits]`` table, each key checked by its declaration.

        Raises:
            ValueError: an unknown key (with the closest known names) or a bad value,
                naming ``where``.
        """
        if not isinstance(table, dict):
            raise ValueError(f"{where}: expected a table of keys, got {type(table).__name__}")
        q = Q.by_name(LIMITS)
        for k in table:
            if k not in q:
                raise Q.unknown_key(where, k, q)
        return cls(**{k: q[k].check(v, where) for k, v in table.items()})


LIMITS = Q.declared(Limits)


@dataclasses.dataclass(frozen=True)
class Robot:
    """A robot file: ``params`` (the ``[robot]`` table as the model's RobotParams),
    ``limits``, ``uncertainty`` (the ``[uncertainty]`` table: keys of ``Distribution``
    that replace the scaled default's), and the support and naming keys of the physical
    form (docs/your_robot.md): ``caster_x`` (the one-caster shorthand) or ``casters``
    ((x, y), ...) [m], ``com_z`` [m] (None: not stated), ``mu`` [-], ``wheel_joints``
    (left, right) names or None, ``wheel_signs`` (left, right) forward signs of those
    joints (1 or -1; None: not stated, taken as 1, 1), ``name``. ``casters`` always holds
    the contact points (``caster_x`` given: ((caster_x, 0),))."""

    params: RobotParams
    limits: Limits = Limits()
    uncertainty: tuple = ()  # ((key, value), ...): hashable, checked at load
    caster_x: float | None = None
    name: str | None = None
    casters: tuple = ()
    com_z: float | None = None
    mu: float = _rf.PHYSICAL["mu"].default
    wheel_joints: tuple | None = None
    wheel_signs: tuple | None = None
    wheel_spin: float | None = None  # kg m^2, each wheel's own spin momentum per unit rate

    def __post_init__(self):
        if self.caster_x is not None:  # the shorthand wins (dataclasses.replace keeps it)
            object.__setattr__(self, "casters", ((float(self.caster_x), 0.0),))

    def to_dict(self) -> dict:
        """The record gains.json keeps: the fields, the stated limits, the rest if set."""
        d: dict = {"params": self.params.to_dict(), "limits": self.limits.to_dict()}
        if self.uncertainty:
            d["uncertainty"] = {
                k: list(v) if isinstance(v, tuple) else v for k, v in self.uncertainty
            }
        if self.caster_x is not None:
            d["caster_x"] = self.caster_x
        elif self.casters:
            d["casters"] = [list(p) for p in self.casters]
        for k in ("com_z", "mu", "name", "wheel_spin"):
            if getattr(self, k) is not None:
                d[k] = getattr(self, k)
        for k in ("wheel_joints", "wheel_signs"):
            if getattr(self, k):
                d[k] = dict(zip(("left", "right"), getattr(self, k), strict=True))
        return d

    @classmethod
    def from_dict(cls, d: dict, where: str = "robot record") -> "Robot":
        """Inverse of ``to_dict`` (a gains.json record)."""
        if not isinstance(d, dict) or "params" not in d:
            raise ValueError(f"{where}: expected a table with 'params', got {d!r}")
        unc = d.get("uncertainty") or {}
        _check_uncertainty(unc, f"{where} uncertainty")
        support = {k: d[k] for k in _SUPPORT_KEYS if d.get(k) is not None}
        return cls(
            RobotParams.from_dict(d["params"], where=f"{where} params"),
            Limits.from_dict(d.get("limits") or {}, f"{where} limits"),
            _freeze(unc),
            wheel_spin=d.get("wheel_spin"),
            **_support(support, where),
        )


_SUPPORT_KEYS = _rf.SUPPORT_KEYS + ("name",)


def _support(table: dict, where: str) -> dict:
    """The Robot keyword arguments of the support and naming keys of ``table``."""
    v = _check_keys(where, {k: table[k] for k in _SUPPORT_KEYS if k in table})
    casters(v, where)  # not both forms
    kw = {k: v[k] for k in _SUPPORT_KEYS if k in v}
    if "casters" in kw:
        kw["casters"] = tuple(tuple(p) for p in kw["casters"])
    return kw


def _freeze(table: dict) -> tuple:
    return tuple(
        (k, tuple(float(x) for x in v) if isinstance(v, list) else v)
        for k, v in sorted(table.items())
    )


def _check_uncertainty(table, where: str) -> None:
    """The keys of --dist (a Distribution), but not t_final (the study's horizon) nor
    torque_limit (``[limits]`` states it)."""
    if not isinstance(table, dict):
        raise ValueError(f"{where}: expected a table of keys, got {type(table).__name__}")
    for k in ("t_final", "torque_limit"):
        if k in table:
            other = "the study's horizon" if k == "t_final" else "[limits] torque_max"
            raise ValueError(f"{where}: {k} is not a key of [uncertainty] (it is {other})")
    try:
        _dists.from_dict(table)
    except ValueError as e:
        raise ValueError(f"{where}: {e}") from None


def load(path, table: str = "robot") -> Robot:
    """A robot file: its ``[table]`` (default ``[robot]``), and ``[limits]`` and
    ``[uncertainty]`` when present. Errors are ValueErrors naming the file and the key."""
    doc = read_toml(path, "robot file")
    rt = read_toml_table(path, table, doc)
    where = str(path)
    params = RobotParams.from_dict(rt, where=f"{where}: [{table}]")
    lim = Limits()
    if "limits" in doc:
        lim = Limits.from_dict(doc["limits"], f"{where}: [limits]")
    unc = doc.get("uncertainty", {})
    _check_uncertainty(unc, f"{where}: [uncertainty]")
    kw = _support(rt, f"{where}: [{table}]")
    return Robot(params, lim, _freeze(unc), wheel_spin=_rf.wheel_spin(rt), **kw)


def as_robot(robot) -> Robot | None:
    """A Robot from a Robot, a RobotParams (no limits, no caster) or None."""
    if robot is None or isinstance(robot, Robot):
        return robot
    if isinstance(robot, RobotParams):
        return Robot(robot)
    raise ValueError(f"robot must be a Robot or RobotParams, got {type(robot).__name__}")


def _ratio(a: float, b: float) -> float:
    """a / b, exactly 1 when they agree to float32 rounding (Drishti in either dtype)."""
    q = a / b
    return 1.0 if abs(q - 1.0) < 1e-6 else q


def scale_factors(robot: Robot) -> dict:
    """How the presets' ranges, stated for Drishti, scale to ``robot``:
    mass (payload and step masses): m / m_D; length (payload ahead of/behind the axle):
    |caster_x| / 0.374 m, else b / b_D; width (payload left/right): b / b_D; torque
    (wheel friction, an unstated torque limit): m r / (m_D r_D); inertia: mass x length x
    width; height (payload height): com_z / com_z_D (Drishti's centre of mass at its
    wheel radius, 0.096 m, as its MJCF has it; a robot without com_z: its wheel radius).
    ``mirror``: the caster is ahead of the axle (the placement range flips)."""
    p, ref = robot.params.to_dict(), RobotParams.drishti().to_dict()  # decimals as given
    km = _ratio(p["m"], ref["m"])
    kb = _ratio(p["b"], ref["b"])
    xs = [p[0] for p in robot.casters]
    kl = _ratio(max(abs(x) for x in xs), -_CASTER_X) if xs else kb
    kt = _ratio(p["m"] * p["r"], ref["m"] * ref["r"])
    kz = _ratio(p["r"] if robot.com_z is None else robot.com_z, ref["r"])
    return {
        "height": kz,
        "mass": km,
        "length": kl,
        "width": kb,
        "torque": kt,
        "inertia": km * kl * kb,
        "mirror": bool(xs) and sum(xs) > 0,
    }


def scaled(dist: Distribution, robot: Robot) -> Distribution:
    """``dist`` (ranges stated for Drishti) scaled to ``robot``: each quantity by the
    factor its declaration names (``Quantity.scale``; ``scale_factors``); a length range
    flips when the casters are ahead of the axle."""
    f = scale_factors(robot)
    kw = {}
    for q in _dists.QUANTITIES:
        if q.scale is None:
            continue
        v, k = getattr(dist, q.name), f[q.scale]
        if q.kind != "range":
            kw[q.name] = v * k if math.isfinite(v) else v
            continue
        lo, hi = v[0] * k, v[1] * k
        kw[q.name] = (-hi, -lo) if q.scale == "length" and f["mirror"] else (lo, hi)
    return dataclasses.replace(dist, **kw)


def with_limits(dist: Distribution, robot: Robot | None) -> Distribution:
    """``dist`` with the robot's stated torque limit (the lower of the two)."""
    if robot is None or not math.isfinite(robot.limits.torque_max):
        return dist
    return dataclasses.replace(dist, torque_limit=min(dist.torque_limit, robot.limits.torque_max))


def drishti() -> Robot:
    """Drishti, the paper's robot, as a robot file would state it: ``RobotParams.drishti``
    and its one caster 0.374 m behind the axle (centre of mass at the wheel radius, as its
    MJCF has it: the paper states no height)."""
    return Robot(RobotParams.drishti(), caster_x=_CASTER_X)


def check_standing(dist: Distribution, robot, where: str) -> None:
    """ValueError naming the corner (``placement.check``) where the payloads of ``dist``
    tip ``robot`` (a Robot, RobotParams or None: Drishti) over at rest; nothing for a
    robot without casters."""
    r = as_robot(robot) or drishti()
    if r.casters:
        _placement.check(dist, r, where)


def problem_physics(robot) -> dict:
    """``Problem.build``'s keyword arguments of what ``robot`` (None: Drishti) states
    beyond its rigid body: ``support`` (``support_model``) and ``motor`` (``motor_line``)."""
    return {"support": support_model(robot), "motor": motor_line(robot)}


def motor_line(robot) -> tuple | None:
    """(stall_torque, no_load_speed) of the robot's ``[limits]`` (``Problem.motor``),
    None when it states no motor line (or for Drishti)."""
    r = as_robot(robot)
    if r is None or not math.isfinite(r.limits.stall_torque):
        return None
    return (r.limits.stall_torque, r.limits.no_load_speed)


def support_model(robot, *, spin: float | None = None, safe: float | None = None):
    """The closed loop's support model (``Problem.support``, a ``support.Model``) of
    ``robot`` (a Robot, a RobotParams or None for Drishti): None when the robot states no
    casters (its tip-over and traction cannot be checked). ``com_z`` defaults to the wheel
    radius, ``spin`` to the robot file's (``Robot.wheel_spin``), else
    ``support.wheel_spin``, ``safe`` to the rest margin the placement
    keeps (``placement.margin_for``)."""
    r = as_robot(robot) or drishti()
    if not r.casters:
        return None
    p = r.params.to_dict()
    z = p["r"] if r.com_z is None else float(r.com_z)
    j = r.wheel_spin if spin is None else spin
    j = _sup.wheel_spin(r.params) if j is None else float(j)
    if safe is None:
        safe = _placement.margin_for(r, scale_factors(r)["length"])
    dt = jnp.asarray(r.params.m).dtype
    return _sup.Model(
        _sup.supports(p["b"], r.casters),
        *(jnp.asarray(v, dt) for v in (z, float(r.mu), j, max(float(safe), 1e-4))),
    )


def distribution(
    robot, preset: str | None = None, t_final: float = 25.0, *, actuator: bool = False
) -> Distribution:
    """The scenario distribution of a study of ``robot`` (a Robot, RobotParams or None for
    Drishti): ``preset`` ('paper', 'experiment', 'none'; None: 'paper' and then the robot's
    ``[uncertainty]`` keys) scaled to the robot, with its stated torque limit replacing
    the preset's (a preset's own limit, Drishti's 25 N m, is scaled when the robot states
    none). ``actuator``: the delay and lag ranges of ``distributions.ACTUATOR_RANGES``.
    With casters (Drishti's too) the payload placement is narrowed until the loaded
    robot's centre of mass keeps ``placement.margin_for`` inside the support polygon at
    rest (``placement.shrunk``); ``[uncertainty]`` keys that tip it over are refused."""
    r = as_robot(robot) or drishti()
    d = _dists.preset(preset or "paper", t_final, actuator=actuator)
    margin = _placement.margin_for(r, scale_factors(r)["length"]) if r.casters else 0.0
    d = _placement.shrunk(scaled(d, r), r, margin)  # the loaded robot stands at rest
    if math.isfinite(r.limits.torque_max):
        d = dataclasses.replace(d, torque_limit=r.limits.torque_max)
    if preset is None and r.uncertainty:
        kw = dict(r.uncertainty)
        d = dataclasses.replace(d, **kw)
        _placement.check(d, r, f"robot {r.name!r}: [uncertainty]" if r.name else "[uncertainty]")
    return d
