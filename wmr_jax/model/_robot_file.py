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

FIELD_KEYS = {
    "m": "kg",
    "K": "kg m",
    "I": "kg m^2",
    "Iw": "kg m^2",
    "d": "m",
    "b": "m",
    "r": "m",
    "K_y": "kg m",
}
PHYSICAL_KEYS = {
    "mass": "kg",
    "com_x": "m",
    "com_y": "m",
    "inertia_com": "kg m^2",
    "wheel_inertia": "kg m^2",
    "rotor_inertia": "kg m^2",
    "gear_ratio": "-",
    "wheel_radius": "m",
    "track_width": "m",
    "point_offset": "m",
    "caster_x": "m",
}
TEXT_KEYS = ("name", "notes")
_FIELD_REQUIRED = ("m", "K", "I", "Iw", "d", "b", "r")
_PHYS_REQUIRED = ("mass", "com_x", "inertia_com", "wheel_inertia", "wheel_radius", "track_width")
_POSITIVE = (
    "m",
    "I",
    "Iw",
    "b",
    "r",
    "mass",
    "inertia_com",
    "wheel_inertia",
    "wheel_radius",
    "track_width",
    "gear_ratio",
)
_NONNEG = ("d", "point_offset", "rotor_inertia")


def read_toml_table(path, table: str) -> dict:
    """The table ``table`` of the TOML file ``path`` (errors name the file)."""

    doc = read_toml(path, "robot file")
    if table not in doc:
        raise ValueError(f"robot file {str(path)!r} has no [{table}] table")
    if not isinstance(doc[table], dict):
        raise ValueError(
            f"robot file {str(path)!r}: {table} must be a table, got {type(doc[table]).__name__}"
        )
    return doc[table]


MAX_ABS = 1e12  # no robot quantity in SI units comes near (and squares stay finite)


def _number(where: str, key: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"{where}: {key} must be a number, got {v!r}")
    try:
        x = float(v)
    except OverflowError:
        x = math.inf if v > 0 else -math.inf  # an integer beyond any float
    if not math.isfinite(x) and isinstance(v, float):
        raise ValueError(f"{where}: {key} must be finite, got {v!r}")
    if not abs(x) <= MAX_ABS:
        raise ValueError(f"{where}: {key} = {v:.6g} is not physical (|value| <= {MAX_ABS:g})")
    if key in _POSITIVE and x <= 0:
        raise ValueError(f"{where}: {key} must be positive, got {v!r}")
    if key in _NONNEG and x < 0:
        raise ValueError(f"{where}: {key} must be non-negative, got {v!r}")
    return x


def _check_keys(where: str, table: dict) -> dict:
    if not isinstance(table, dict):
        raise ValueError(f"{where}: expected a table of keys, got {type(table).__name__}")
    known = set(FIELD_KEYS) | set(PHYSICAL_KEYS) | set(TEXT_KEYS)
    for k in table:
        if k not in known:
            raise ValueError(
                f"{where}: unknown key {k!r}; use the RobotParams fields "
                f"{', '.join(FIELD_KEYS)} or the physical quantities "
                f"{', '.join(PHYSICAL_KEYS)}"
            )
    for k in TEXT_KEYS:
        if k in table and not isinstance(table[k], str):
            raise ValueError(f"{where}: {k} must be a string, got {table[k]!r}")
    return {k: _number(where, k, v) for k, v in table.items() if k not in TEXT_KEYS}


def _require(where: str, vals: dict, keys) -> None:
    missing = [k for k in keys if k not in vals]
    if missing:
        raise ValueError(f"{where}: missing key(s) {', '.join(missing)}")


def _from_physical(where: str, v: dict) -> dict:
    _require(where, v, _PHYS_REQUIRED)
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
    if "caster_x" in v:
        cax = v["caster_x"]
        if cax == 0:
            raise ValueError(
                f"{where}: caster_x must not be 0 (the caster is ahead of or behind the axle)"
            )
        u = cx / cax  # 0 on the axle, 1 at the caster
        if not (0.0 < u < 1.0 and abs(cy) < 0.5 * b * (1.0 - u)):
            raise ValueError(
                f"{where}: com_x = {cx}, com_y = {cy} is outside the support "
                f"triangle of the wheels and the caster at caster_x = {cax}: "
                "the robot would tip over"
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
        kw = dict(v)
        kw.setdefault("K_y", 0.0)
    det = kw["m"] * kw["I"] - kw["K"] ** 2 - kw["K_y"] ** 2
    if not det > 0:
        raise ValueError(
            f"{where}: the inertia is not positive definite: m*I - K^2 - K_y^2 "
            f"= {det:.6g} must be positive (I too small for K, K_y)"
        )
    return kw
