"""The ``[robot]`` table of a robot TOML file (docs/your_robot.md) -> RobotParams fields.

Two forms, not mixed: the RobotParams field names (m, K, I, Iw, d, b, r, K_y) or physical
quantities converted as in docs/model.md §1:
    g_x = com_x - point_offset, g_y = com_y,
    K = -mass g_x, K_y = -mass g_y, I = inertia_com + mass (g_x^2 + g_y^2),
    Iw = wheel_inertia + rotor_inertia gear_ratio^2.
Every error is a ValueError that names the file/table and the key.
"""

from __future__ import annotations

import math

from wmr_jax._files import read_toml
from wmr_jax.model import quantity as Q

_FIELDS = ("m", "K", "I", "Iw", "d", "b", "r", "K_y")
# the RobotParams fields, the model's derived quantities (docs/model.md §1): (lo, hi,
# units, constraint); outside these SI ranges a robot is a typo or a unit error, and the
# simulation would only report DIVERGED or meaningless errors (docs/reliability.md)
BOUNDS = {
    "m": (1e-3, 1e6, "kg", "positive"),
    "I": (0.0, 1e8, "kg m^2", "positive"),
    "Iw": (0.0, 1e6, "kg m^2", "positive"),
    "d": (0.0, 100.0, "m", "nonneg"),
    "b": (1e-3, 100.0, "m", "positive"),
    "r": (1e-3, 10.0, "m", "positive"),
    "K": (-1e8, 1e8, "kg m", "real"),
    "K_y": (-1e8, 1e8, "kg m", "real"),
}


# the RobotParams field form: the model's derived quantities (validated by RobotParams)
FIELD_KEYS = {f: BOUNDS[f][2] for f in _FIELDS}
_FIELD_REQUIRED = tuple(f for f in _FIELDS if f != "K_y")


def _q(name, units, doc, **kw) -> Q.Quantity:
    return Q.Quantity(name, units, doc, **kw)


BODY = (
    _q("mass", "kg", "total mass: chassis, battery, wheels, rotors", constraint="positive",
       plausible=(0.05, 5000.0), required=True),
    _q("com_x", "m", "centre of mass ahead of the axle midpoint", plausible=(-5.0, 5.0),
       required=True),
    _q("com_y", "m", "centre of mass left of the axle midpoint", plausible=(-5.0, 5.0),
       default=0.0),
    _q("com_z", "m", "centre of mass above the floor (tip-over; default: the wheel radius)",
       constraint="nonneg", plausible=(0.0, 5.0)),
    _q("inertia_com", "kg m^2", "yaw inertia about the centre of mass", constraint="positive",
       plausible=(1e-6, 1e4), required=True),
    _q("wheel_inertia", "kg m^2", "each wheel's spin inertia", constraint="positive",
       plausible=(1e-9, 100.0), required=True),
    _q("rotor_inertia", "kg m^2", "each motor rotor's inertia (with gear_ratio)",
       constraint="nonneg", plausible=(0.0, 1.0), default=0.0),
    _q("gear_ratio", "-", "gearbox ratio (rotor turns per wheel turn)", constraint="positive",
       plausible=(0.1, 5000.0)),
    _q("wheel_radius", "m", "driven wheel radius", constraint="positive",
       plausible=(0.005, 1.5), required=True),
    _q("track_width", "m", "wheel separation (axle length)", constraint="positive",
       plausible=(0.02, 5.0), required=True),
    _q("point_offset", "m", "tracked point ahead of the axle midpoint", constraint="nonneg",
       plausible=(0.0, 5.0), default=0.0),
    _q("caster_x", "m", "one caster on the centre line (negative: behind the axle)",
       constraint="nonzero", plausible=(-5.0, 5.0)),
    _q("casters", "m", "caster contact points [[x, y], ...] in the axle-midpoint frame",
       kind="points", plausible=(-5.0, 5.0)),
    _q("mu", "-", "wheel-floor friction coefficient (traction; default 0.8)",
       constraint="positive", plausible=(0.01, 3.0), default=0.8),
    _q("wheel_joints", "-", "the wheel joints' names (URDF/MJCF); the model's order is "
       "right, left", kind="names", choices=("left", "right")),
    _q("wheel_signs", "-", "each wheel joint's forward sign: 1 where a positive joint "
       "rotation rolls the wheel forward (its axis points left, +y), -1 where it rolls it "
       "backward (axis -y); the model's wheel rate and torque are the joint's times it "
       "(default: 1, 1)", kind="signs", choices=("left", "right")),
    _q("name", "-", "the robot's name", kind="text"),
    _q("notes", "-", "free text", kind="text"),
)  # fmt: skip
"""The physical form of the ``[robot]`` table, one declaration per key (docs/your_robot.md)."""

PHYSICAL = Q.by_name(BODY)
TEXT_KEYS = tuple(q.name for q in BODY if q.kind in ("text", "names", "signs"))
PHYSICAL_KEYS = {q.name: q.units for q in BODY if q.name not in TEXT_KEYS}
MAX_ABS = Q.MAX_ABS


SUPPORT_KEYS = ("caster_x", "casters", "com_z", "mu", "wheel_joints", "wheel_signs")
"""The physical keys RobotParams does not hold (the ``Robot``'s support and naming)."""


def dropped_by_body(path, table: str, doc: dict) -> None:
    """Warn when a robot file (its parsed ``doc``) holds what the rigid body alone
    (``RobotParams``) leaves out: ``[limits]``, ``[uncertainty]`` or support keys
    (``wmr_jax.load_robot``)."""
    import warnings

    body = doc.get(table) if isinstance(doc.get(table), dict) else {}
    extra = [f"[{k}]" for k in ("limits", "uncertainty") if k in doc and table == "robot"]
    extra += [k for k in SUPPORT_KEYS if k in body]
    if extra:
        warnings.warn(
            f"{path}: RobotParams.from_toml reads the rigid body only, not its "
            f"{', '.join(extra)}; wmr_jax.load_robot({str(path)!r}) reads the whole robot",
            stacklevel=3,
        )


def read_toml_table(path, table: str, doc: dict | None = None) -> dict:
    """The table ``table`` of the TOML file ``path`` (errors name the file); ``doc``: the
    file already parsed (read here when None)."""
    doc = read_toml(path, "robot file") if doc is None else doc
    if table not in doc:
        raise ValueError(f"robot file {str(path)!r} has no [{table}] table")
    if not isinstance(doc[table], dict):
        raise ValueError(
            f"robot file {str(path)!r}: {table} must be a table, got {type(doc[table]).__name__}"
        )
    return doc[table]


def _number(where: str, key: str, v) -> float:
    if key in PHYSICAL:
        return PHYSICAL[key].number(v, where)
    lo, hi, units, c = BOUNDS[key]
    return Q.Quantity(key, units, "a RobotParams field", constraint=c).number(v, where)


def _check_keys(where: str, table: dict) -> dict:
    """The table's values checked by their declarations (numbers as floats)."""
    if not isinstance(table, dict):
        raise ValueError(f"{where}: expected a table of keys, got {type(table).__name__}")
    known = set(FIELD_KEYS) | set(PHYSICAL)
    for k in table:
        if k not in known:
            raise Q.unknown_key(where, k, known)
    out = {}
    for k, v in table.items():
        out[k] = PHYSICAL[k].check(v, where) if k in PHYSICAL else _number(where, k, v)
    return out


def _require(where: str, vals: dict, keys) -> None:
    missing = [k for k in keys if k not in vals]
    if missing:
        raise ValueError(f"{where}: missing key(s) {', '.join(missing)}")


def _from_physical(where: str, v: dict) -> dict:
    _require(where, v, [q.name for q in BODY if q.required])
    if ("rotor_inertia" in v) != ("gear_ratio" in v):
        raise ValueError(
            f"{where}: rotor_inertia and gear_ratio go together (the rotor's "
            "inertia is reflected through the gearbox as rotor_inertia * "
            "gear_ratio^2)"
        )
    m, cx, cy = v["mass"], v["com_x"], v.get("com_y", 0.0)
    d, b = v.get("point_offset", 0.0), v["track_width"]
    if abs(cy) >= 0.5 * b:
        raise ValueError(
            f"{where}: com_y = {cy} puts the centre of mass outside the wheel "
            f"track (|com_y| must be below track_width / 2 = {0.5 * b})"
        )
    poly = support_polygon(b, casters(v, where))
    if poly is not None and not support_margin(poly, cx, cy) > 0:
        raise ValueError(
            f"{where}: com_x = {cx}, com_y = {cy} is outside the support polygon of the "
            f"wheels and the casters {casters(v, where)}: the robot would tip over"
        )
    gx, gy = cx - d, cy
    iw = v["wheel_inertia"] + v.get("rotor_inertia", 0.0) * v.get("gear_ratio", 0.0) ** 2
    return {
        "m": m,
        "K": -m * gx,
        "I": v["inertia_com"] + m * (gx * gx + gy * gy),
        "Iw": iw,
        "d": d,
        "b": b,
        "r": v["wheel_radius"],
        "K_y": -m * gy + 0.0,
    }  # + 0.0: no -0.0


def wheel_spin(table: dict) -> float | None:
    """Each wheel's own spin momentum per unit rate [kg m^2] of a physical-form table:
    ``wheel_inertia + gear_ratio * rotor_inertia`` (the rotor turns n times faster: the
    momentum takes n J_rotor, the reflected inertia n^2 J_rotor); None for the field form."""
    if "wheel_inertia" not in table:
        return None
    return float(table["wheel_inertia"]) + float(table.get("rotor_inertia", 0.0)) * float(
        table.get("gear_ratio", 0.0)
    )


def params_kwargs(table: dict, where: str = "[robot]") -> dict:
    """RobotParams keyword arguments from a ``[robot]`` table (either form)."""
    v = _check_keys(where, table)
    fields = [k for k in v if k in FIELD_KEYS]
    phys = [k for k in v if k in PHYSICAL_KEYS]
    if fields and phys:
        raise ValueError(
            f"{where}: mixes RobotParams fields ({', '.join(fields)}) with "
            f"physical quantities ({', '.join(phys)}); use one form"
        )
    if phys:
        kw = _from_physical(where, v)
    else:
        _require(where, v, _FIELD_REQUIRED)
        kw = {k: x for k, x in v.items() if k in FIELD_KEYS}
        kw.setdefault("K_y", 0.0)
    det = kw["m"] * kw["I"] - kw["K"] ** 2 - kw["K_y"] ** 2
    if not det > 0:
        raise ValueError(
            f"{where}: the inertia is not positive definite: m*I - K^2 - K_y^2 "
            f"= {det:.6g} must be positive (I too small for K, K_y)"
        )
    return kw


def casters(v: dict, where: str) -> tuple:
    """The caster contact points ((x, y), ...) of a checked physical table: ``casters``,
    or ``caster_x`` as the one-caster shorthand ((caster_x, 0),); () when neither."""
    if "caster_x" in v and "casters" in v:
        raise ValueError(f"{where}: give caster_x (one caster) or casters, not both")
    if "caster_x" in v:
        return ((v["caster_x"], 0.0),)
    return tuple(v.get("casters", ()))


def support_polygon(track: float, points) -> tuple | None:
    """The support polygon (convex hull, counter-clockwise) of the two wheel contacts
    (0, +-track/2) and the caster ``points``; None without casters (a line)."""
    if not points:
        return None
    pts = sorted({(0.0, 0.5 * track), (0.0, -0.5 * track), *map(tuple, points)})

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    hull: list = []
    for seq in (pts, pts[::-1]):  # Andrew's monotone chain: lower, then upper hull
        part: list = []
        for p in seq:
            while len(part) >= 2 and cross(part[-2], part[-1], p) <= 0:
                part.pop()
            part.append(p)
        hull += part[:-1]
    return tuple(hull) if len(hull) >= 3 else None


def support_margin(poly, x: float, y: float) -> float:
    """The signed distance [m] of (x, y) to the edges of the convex polygon ``poly``
    (counter-clockwise): positive inside, negative outside (an upper bound of the true
    distance outside, exact inside)."""
    out = math.inf
    for (x0, y0), (x1, y1) in zip(poly, poly[1:] + poly[:1], strict=True):
        ex, ey = x1 - x0, y1 - y0
        out = min(out, (ex * (y - y0) - ey * (x - x0)) / math.hypot(ex, ey))
    return out
