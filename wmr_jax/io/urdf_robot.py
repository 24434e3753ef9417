"""An imported URDF (``urdf.Imported``) as a robot file: the TOML text ``wmr import urdf``
writes, and the ``Robot`` that ``--robot FILE.urdf`` uses (the same ``[robot]`` table,
through ``RobotParams.from_dict``, with the defaults of what a URDF cannot say).

What a URDF cannot say, and the defaults a URDF used directly takes (printed, and written
into the TOML so both give the same robot): ``point_offset`` = track_width / 4 (a tracked
point ahead of the axle makes it directly actuated; choose yours), no rotor inertia or
gearbox (``wheel_inertia`` is the wheel alone), no ``[limits]`` (the scenario
distribution's torque limit is the preset's, scaled to the robot), the robot file's default
``mu``.
"""

from __future__ import annotations

import re

from wmr_jax.io.urdf import Imported, import_urdf

UNITS = {
    "mass": "kg",
    "com_x": "m ahead of the axle midpoint",
    "com_y": "m left of the axle midpoint",
    "com_z": "m above the floor",
    "inertia_com": "kg m^2 yaw about the COM",
    "wheel_inertia": "kg m^2 one wheel about its axle",
    "wheel_radius": "m",
    "track_width": "m",
}
NOT_IN_URDF = (
    ("rotor_inertia", "kg m^2", "one motor rotor (datasheet); with gear_ratio"),
    ("gear_ratio", "-", "the gearbox reduction; rotor_inertia * gear_ratio^2 adds to Iw"),
    ("mu", "-", "wheel-floor friction coefficient (default 0.8; about 0.6-0.9 for rubber)"),
)
NOT_IN_URDF_LIMITS = (
    ("torque_max", "N m per wheel", "at the wheel: the motor's rated torque x gear ratio"),
    (
        "stall_torque",
        "N m",
        "at the wheel: the motor's stall torque x gear ratio (with no_load_speed: the motor line)",
    ),
    ("no_load_speed", "rad/s", "at the wheel: the motor's no-load speed / gear ratio"),
    (
        "wheel_speed_max",
        "rad/s",
        "the fastest wheel speed a path may need (default: no_load_speed)",
    ),
    ("v_max", "m/s", "of the tracked point"),
)


def default_point_offset(imp: Imported) -> float:
    """The tracked point's default offset ahead of the axle midpoint [m]: track_width / 4."""
    return 0.25 * imp.values["track_width"]


def robot_table(imp: Imported) -> dict:
    """The ``[robot]`` table the robot file takes: the imported values, ``casters`` (when
    any), ``wheel_joints``, ``wheel_signs``, ``point_offset`` (the default), ``name``."""
    t = dict(imp.values)
    if imp.casters:
        t["casters"] = [[x, y] for x, y, _ in imp.casters]
    t["wheel_joints"] = dict(imp.wheel_joints)
    t["wheel_signs"] = dict(imp.wheel_signs)
    t["point_offset"] = default_point_offset(imp)
    t["name"] = imp.name
    return t


def _key(key: str, message: str) -> bool:
    return re.search(rf"\b{re.escape(key)}\b", message) is not None


def refusal(imp: Imported, e: ValueError) -> ValueError:
    """``e`` (a robot-file refusal) with the URDF elements of the keys it names."""
    msg = str(e)
    named = [k for k in imp.sources if _key(k, msg)]
    if not named:
        return ValueError(f"{imp.file} (imported URDF): {msg}")
    shown = "; ".join(f"{k} from {imp.sources[k]}" for k in named)
    return ValueError(f"{imp.file} (imported URDF): {msg} ({shown})")


def to_robot(imp: Imported):
    """The ``Robot`` of ``robot_table(imp)`` (no limits, no uncertainty). Raises ValueError
    naming the URDF elements of a refused value."""
    from wmr_jax.model._robot_file import wheel_spin
    from wmr_jax.model.params import RobotParams
    from wmr_jax.model.robot import Robot

    t = robot_table(imp)
    try:  # the declarations' checks: constraints, plausible ranges, the support polygon
        params = RobotParams.from_dict(t, where=f"{imp.file} [robot]")
    except ValueError as e:
        raise refusal(imp, e) from None
    return Robot(
        params,
        name=imp.name,
        casters=tuple((x, y) for x, y, _ in imp.casters),
        com_z=imp.values["com_z"],
        wheel_joints=(imp.wheel_joints["left"], imp.wheel_joints["right"]),
        wheel_signs=(imp.wheel_signs["left"], imp.wheel_signs["right"]),
        wheel_spin=wheel_spin(t),
    )


def defaults_note(imp: Imported) -> str:
    """One line: the defaults a URDF used directly takes."""
    return (
        f"{imp.file}: not in a URDF, defaults used: point_offset = "
        f"{default_point_offset(imp):.4g} m (track_width / 4), no rotor inertia or gearbox, "
        "mu 0.8, no [limits] (wmr import urdf writes a robot file to fill them in; "
        "docs/import.md)"
    )


def load(path, **kw):
    """(Robot, Imported) of a .urdf/.xacro file (``import_urdf`` keyword arguments)."""
    imp = import_urdf(path, **kw)
    return to_robot(imp), imp


def _num(v: float) -> str:
    """The value as TOML reads it back exactly (the robot of ``to_robot``)."""
    return repr(float(v) + 0.0)


def _support_lines(imp: Imported) -> list:
    L = []
    if imp.casters:
        pts = ", ".join(f"[{_num(x)}, {_num(y)}]" for x, y, _ in imp.casters)
        L.append(f"casters = [{pts}]  # m, axle frame: {imp.sources['casters']}")
    else:
        L.append("# casters: no other link reaches the floor plane (no tip-over check)")
    j, s = imp.wheel_joints, imp.wheel_signs
    L.append(f'wheel_joints = {{left = "{j["left"]}", right = "{j["right"]}"}}  # URDF joint names')
    L.append(
        f"wheel_signs = {{left = {s['left']}, right = {s['right']}}}  # -: 1 where a "
        "positive joint rotation rolls the wheel forward: the sign of the axis's y "
        f"component of joints {j['left']}, {j['right']} in the root frame"
    )
    return L


def to_toml(imp: Imported, *, command: str = "") -> str:
    """The robot file of ``imp``: every value with the URDF elements it came from, the
    defaults and the quantities a URDF cannot say, as comments, with how to fill them in."""
    t = robot_table(imp)
    L = [
        f"# Imported from {imp.file}" + (f" by: {command}" if command else ""),
        "# Frame: the axle midpoint on the floor, x forward, y left (docs/your_robot.md).",
        "[robot]",
        f'name = "{imp.name}"',
    ]
    for k, v in imp.values.items():
        L.append(f"{k} = {_num(v)}  # {UNITS[k]}: {imp.sources[k]}")
    L += _support_lines(imp)
    L.append(
        f"point_offset = {_num(t['point_offset'])}  # m: NOT from the URDF: the default "
        "track_width / 4; the tracked point ahead of the axle midpoint (set yours)"
    )
    L.append("# Not in a URDF: fill in from the drive's datasheet (default: absent):")
    L += [f"# {k} =   # {unit}: {how}" for k, unit, how in NOT_IN_URDF]
    L += ["", "[limits]", "# Not in a URDF (default: no limit):"]
    for k, unit, how in NOT_IN_URDF_LIMITS:
        if k in imp.joint_limits:
            v, src = imp.joint_limits[k]
            L.append(f"# {k} = {_num(v)}  # {unit}: {src}; check it against the datasheet")
        else:
            L.append(f"# {k} =   # {unit}: {how}")
    return "\n".join(L) + "\n"
