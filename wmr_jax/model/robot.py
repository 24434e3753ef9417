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

from wmr_jax._files import read_toml
from wmr_jax.model import distributions as _dists
from wmr_jax.model._robot_file import MAX_ABS, read_toml_table
from wmr_jax.model.distributions import Distribution
from wmr_jax.model.params import RobotParams

LIMIT_KEYS = {
    "torque_max": "N m per wheel",
    "wheel_speed_max": "rad/s",
    "v_max": "m/s",
}

# Drishti's geometry that the presets' ranges are stated against (RobotParams.drishti())
_CASTER_X = -0.374  # m, the paper's caster 0.374 m behind the axle


@dataclasses.dataclass(frozen=True)
class Limits:
    """What the drive can do; ``inf`` means not stated (no limit).

    torque_max       N m per wheel: the motor's command is clipped to +-torque_max by the
                     plant and the controller (``Scenario.tau_max``), in tuning, the stress
                     report, Monte Carlo and every export
    wheel_speed_max  rad/s: a path whose reference needs a faster wheel is refused
    v_max            m/s of the tracked point: a path faster than this is refused
    """

    torque_max: float = math.inf
    wheel_speed_max: float = math.inf
    v_max: float = math.inf

    def __post_init__(self):
        for k in LIMIT_KEYS:
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
                raise ValueError(
                    f"limits {k} must be a positive number ({LIMIT_KEYS[k]}), got {v!r}"
                )
            object.__setattr__(self, k, float(v))

    def to_dict(self) -> dict:
        """The stated limits only (the JSON of gains.json: no infinities)."""
        return {k: getattr(self, k) for k in LIMIT_KEYS if math.isfinite(getattr(self, k))}

    @classmethod
    def from_dict(cls, table: dict, where: str = "[limits]") -> "Limits":
        if not isinstance(table, dict):
            raise ValueError(f"{where}: expected a table of keys, got {type(table).__name__}")
        unknown = sorted(set(table) - set(LIMIT_KEYS))
        if unknown:
            raise ValueError(
                f"{where}: unknown key(s) {', '.join(unknown)}; the limits are "
                + ", ".join(f"{k} [{u}]" for k, u in LIMIT_KEYS.items())
            )
        for k, v in table.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ValueError(f"{where}: {k} must be a number, got {v!r}")
            if not (0 < v <= MAX_ABS):
                raise ValueError(
                    f"{where}: {k} must be a positive finite number ({LIMIT_KEYS[k]}), got {v!r}"
                )
        return cls(**{k: float(v) for k, v in table.items()})


@dataclasses.dataclass(frozen=True)
class Robot:
    """A robot file: ``params`` (the ``[robot]`` table), ``limits``, ``uncertainty`` (the
    ``[uncertainty]`` table: keys of ``Distribution`` that replace the scaled default's),
    ``caster_x`` [m] (from the physical form; sets the payload placement range), ``name``."""

    params: RobotParams
    limits: Limits = Limits()
    uncertainty: tuple = ()  # ((key, value), ...): hashable, checked at load
    caster_x: float | None = None
    name: str | None = None

    def to_dict(self) -> dict:
        """The record gains.json keeps: the fields, the stated limits, the rest if set."""
        d: dict = {"params": self.params.to_dict(), "limits": self.limits.to_dict()}
        if self.uncertainty:
            d["uncertainty"] = {
                k: list(v) if isinstance(v, tuple) else v for k, v in self.uncertainty
            }
        if self.caster_x is not None:
            d["caster_x"] = self.caster_x
        if self.name:
            d["name"] = self.name
        return d

    @classmethod
    def from_dict(cls, d: dict, where: str = "robot record") -> "Robot":
        """Inverse of ``to_dict`` (a gains.json record)."""
        if not isinstance(d, dict) or "params" not in d:
            raise ValueError(f"{where}: expected a table with 'params', got {d!r}")
        unc = d.get("uncertainty") or {}
        _check_uncertainty(unc, f"{where} uncertainty")
        return cls(
            RobotParams.from_dict(d["params"], where=f"{where} params"),
            Limits.from_dict(d.get("limits") or {}, f"{where} limits"),
            _freeze(unc),
            None if d.get("caster_x") is None else float(d["caster_x"]),
            d.get("name"),
        )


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
    params = RobotParams.from_toml(path, table=table)
    doc = read_toml(path, "robot file")
    rt = read_toml_table(path, table)
    where = str(path)
    lim = Limits()
    if "limits" in doc:
        lim = Limits.from_dict(doc["limits"], f"{where}: [limits]")
    unc = doc.get("uncertainty", {})
    _check_uncertainty(unc, f"{where}: [uncertainty]")
    cx = rt.get("caster_x")
    name = rt.get("name")
    return Robot(params, lim, _freeze(unc), None if cx is None else float(cx), name)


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
    width. ``mirror``: the caster is ahead of the axle (the placement range flips)."""
    p, ref = robot.params.to_dict(), RobotParams.drishti().to_dict()  # decimals as given
    km = _ratio(p["m"], ref["m"])
    kb = _ratio(p["b"], ref["b"])
    kl = _ratio(abs(robot.caster_x), -_CASTER_X) if robot.caster_x else kb
    kt = _ratio(p["m"] * p["r"], ref["m"] * ref["r"])
    return {
        "mass": km,
        "length": kl,
        "width": kb,
        "torque": kt,
        "inertia": km * kl * kb,
        "mirror": bool(robot.caster_x and robot.caster_x > 0),
    }


def scaled(dist: Distribution, robot: Robot) -> Distribution:
    """``dist`` (ranges stated for Drishti) scaled to ``robot`` (``scale_factors``)."""
    f = scale_factors(robot)

    def mul(rng, k):
        return (rng[0] * k, rng[1] * k)

    px = mul(dist.payload_px, f["length"])
    if f["mirror"]:
        px = (-px[1], -px[0])
    tl = dist.torque_limit * f["torque"] if math.isfinite(dist.torque_limit) else math.inf
    return dataclasses.replace(
        dist,
        payload_mass=mul(dist.payload_mass, f["mass"]),
        step_mass=mul(dist.step_mass, f["mass"]),
        payload_px=px,
        payload_py=mul(dist.payload_py, f["width"]),
        inertia_delta=mul(dist.inertia_delta, f["inertia"]),
        viscous=mul(dist.viscous, f["torque"]),
        coulomb=mul(dist.coulomb, f["torque"]),
        torque_limit=tl,
    )


def with_limits(dist: Distribution, robot: Robot | None) -> Distribution:
    """``dist`` with the robot's stated torque limit (the lower of the two)."""
    if robot is None or not math.isfinite(robot.limits.torque_max):
        return dist
    return dataclasses.replace(dist, torque_limit=min(dist.torque_limit, robot.limits.torque_max))


def distribution(
    robot, preset: str | None = None, t_final: float = 25.0, *, actuator: bool = False
) -> Distribution:
    """The scenario distribution of a study of ``robot`` (a Robot, RobotParams or None for
    Drishti): ``preset`` ('paper', 'experiment', 'none'; None: 'paper' and then the robot's
    ``[uncertainty]`` keys) scaled to the robot, with its stated torque limit replacing
    the preset's (a preset's own limit, Drishti's 25 N m, is scaled when the robot states
    none). ``actuator``: the delay and lag ranges of ``distributions.ACTUATOR_RANGES``."""
    r = as_robot(robot)
    d = _dists.preset(preset or "paper", t_final, actuator=actuator)
    if r is None:
        return d
    d = scaled(d, r)
    if math.isfinite(r.limits.torque_max):
        d = dataclasses.replace(d, torque_limit=r.limits.torque_max)
    if preset is None and r.uncertainty:
        kw = dict(r.uncertainty)
        d = dataclasses.replace(d, **kw)
    return d
