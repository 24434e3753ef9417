"""A robot from its URDF (or xacro) description: the quantities of the robot file's
``[robot]`` table (docs/your_robot.md), in its axle-midpoint frame, each with the URDF
elements it came from (docs/import.md).

Needs the ``urdf`` extra (yourdfpy parses the URDF, ``xacro`` expands a .xacro file).
The rules, applied at the zero joint configuration in the root link's frame (x forward,
z up, REP 103):

- **wheels**: the two ``continuous`` joints (or the two named); left is the one with the
  larger y. Each joint's axis must be lateral (within 0.01 of +-y); its forward sign is the
  sign of the axis's y component (positive rotation rolls the wheel forward for +y). The
  wheel radius is the radius of the child link's collision ``cylinder`` (its axis along the
  joint's); the two must agree within 1 %.
- **frame**: the origin is the midpoint of the wheel centres (the joint origins), x along the
  root link's x, on the floor plane: the wheel centres' height minus the radius (``com_z`` is
  measured from it). ``track_width`` is the centres' lateral distance; the centres must share
  x and z within ``floor_tol``.
- **casters**: every link other than the wheels whose lowest collision geometry (sphere,
  box, cylinder or mesh: its lowest vertex, ``wmr_jax.io.urdf_mesh``) reaches the floor
  plane within ``floor_tol`` (default 5 mm) is a floor contact, at the x, y of that
  lowest point (of a box's or a mesh's flat bottom: its centre, the vertices' mean).
- **mass** is every link's ``inertial/mass`` (wheels included), the centre of mass their
  mass-weighted ``inertial/origin``, ``inertia_com`` the yaw (z) inertia of all links about
  the vertical through it (each link's ``inertia`` rotated into the root frame plus its mass
  times the squared horizontal distance), ``wheel_inertia`` each wheel link's inertia about
  its joint axis (with the parallel-axis term), the mean of the two.
"""

from __future__ import annotations

import dataclasses
import io
import math
import os

import numpy as np

from wmr_jax.io import urdf_mesh
from wmr_jax.io._extras import need

FLOOR_TOL = 0.005  # m: a geometry this close to the floor plane touches it
AXIS_TOL = 0.01  # a wheel axis within this of +-y is lateral
RADIUS_RTOL = 0.01  # the two wheels' radii agree within 1 %


@dataclasses.dataclass(frozen=True)
class Imported:
    """What a URDF says of the robot, in the axle-midpoint frame (SI units).

    values       robot-file keys (mass, com_x, com_y, com_z, inertia_com, wheel_inertia,
                 wheel_radius, track_width)
    sources      key -> the URDF elements it came from (link, joint, element)
    wheel_joints {"left": joint name, "right": joint name}
    wheel_signs  {"left": +1 or -1, ...}: the forward sign of each joint's rotation
    casters      ((x, y, link name), ...): the other floor contacts
    frames       link name -> (x, y, yaw) of its origin in the axle-midpoint frame
    joint_limits key -> (value, source): the wheel joints' ``limit`` effort and velocity
    """

    name: str
    file: str
    values: dict
    sources: dict
    wheel_joints: dict
    wheel_signs: dict
    casters: tuple
    frames: dict
    joint_limits: dict


def _find_in(packages: dict, missing: list):
    def find(pkg: str) -> str:
        if pkg not in packages:
            missing.append(pkg)
            raise KeyError(pkg)
        return os.path.abspath(packages[pkg])

    return find


def expand(path, args: dict | None = None, packages: dict | None = None) -> str:
    """The URDF text of ``path``: a .xacro file expanded by the ``xacro`` package with the
    arguments ``args`` (name -> value) and ``$(find pkg)`` resolved by ``packages`` (name ->
    folder); any other file read as it is. Raises ValueError naming the file."""
    path = str(path)
    if not os.path.isfile(path):
        raise ValueError(f"URDF file {path!r} does not exist")
    if not path.endswith(".xacro"):
        if args:
            raise ValueError(f"{path}: --arg applies to a .xacro file only")
        with open(path, encoding="utf-8") as f:
            return f.read()
    xacro = need("xacro", "reading a .xacro file")
    subst = need("xacro.substitution_args", "reading a .xacro file")
    saved, missing = subst._eval_find, []
    subst._eval_find = _find_in(dict(packages or {}), missing)
    try:
        doc = xacro.process_file(path, mappings={str(k): str(v) for k, v in (args or {}).items()})
    except Exception as e:  # xacro's own errors (XacroException, NameError, KeyError, ...)
        if missing:
            raise ValueError(
                f"{path}: $(find {missing[0]}) needs the package's folder: "
                f"--package {missing[0]}=DIR"
            ) from None
        msg = " ".join(str(e).split())
        raise ValueError(f"{path}: xacro: {msg}") from None
    finally:
        subst._eval_find = saved
    return doc.toxml()


def _model(text: str, where: str):
    yourdfpy = need("yourdfpy", "reading a URDF")
    try:
        return yourdfpy.URDF.load(
            io.BytesIO(text.encode()), load_meshes=False, build_scene_graph=True
        )
    except Exception as e:  # lxml and yourdfpy errors: the file is not a URDF
        raise ValueError(f"{where}: not a URDF: {type(e).__name__}: {e}") from None


def _wheel_pair(u, names, where: str) -> tuple:
    """The two driven wheel joints: ``names`` (two joint names) or the continuous joints."""
    joints = {j.name: j for j in u.robot.joints}
    found = ", ".join(f"{j.name} ({j.type})" for j in u.robot.joints) or "none"
    if names:
        missing = [n for n in names if n not in joints]
        if len(names) != 2 or missing:
            raise ValueError(
                f"{where}: --wheels must name two joints of the URDF, got "
                f"{', '.join(names)}; its joints: {found}"
            )
        return joints[names[0]], joints[names[1]]
    cont = [j for j in u.robot.joints if j.type == "continuous"]
    if len(cont) != 2:
        raise ValueError(
            f"{where}: no recognisable differential drive: {len(cont)} continuous joints "
            f"(two expected; name them with --wheels LEFT,RIGHT); its joints: {found}"
        )
    return cont[0], cont[1]


def _wheel(u, joint, where: str) -> dict:
    """Centre, axis (root frame), forward sign and collision-cylinder radius of a wheel."""
    T = u.get_transform(joint.child, u.base_link)
    axis = T[:3, :3] @ np.asarray(joint.axis if joint.axis is not None else (1.0, 0.0, 0.0))
    if abs(abs(axis[1]) - 1.0) > AXIS_TOL:
        raise ValueError(
            f"{where}: joint {joint.name}'s axis is {np.round(axis, 4).tolist()} in "
            f"{u.base_link}'s frame, not lateral (+-y): not a differential drive wheel"
        )
    link = u.link_map[joint.child]
    for c in link.collisions:
        cyl = c.geometry.cylinder if c.geometry is not None else None
        if cyl is None:
            continue
        Tc = T @ (np.eye(4) if c.origin is None else c.origin)
        if abs(abs(Tc[:3, 2] @ axis) - 1.0) > AXIS_TOL:
            raise ValueError(
                f"{where}: link {link.name}'s collision cylinder is not along joint "
                f"{joint.name}'s axis"
            )
        return {"T": T, "axis": axis, "sign": 1 if axis[1] > 0 else -1, "r": cyl.radius}
    raise ValueError(
        f"{where}: link {link.name} (child of wheel joint {joint.name}) has no collision "
        "cylinder to give the wheel radius"
    )


def _lowest(geom, T: np.ndarray, mesh):
    """(lowest z, x, y of that point) of a collision geometry at pose T; ``mesh(filename)``:
    a mesh's vertices."""
    c = T[:3, 3]
    if geom.sphere is not None:
        return c[2] - geom.sphere.radius, c[0], c[1]
    if geom.box is not None:
        half = np.asarray(geom.box.size) / 2.0
        signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)])
        pts = c + (signs * half) @ T[:3, :3].T
        low = pts[:, 2].min()
        near = pts[pts[:, 2] <= low + 1e-9]
        return low, near[:, 0].mean(), near[:, 1].mean()
    if geom.cylinder is not None:
        a = T[:3, 2]
        half, r = geom.cylinder.length / 2.0, geom.cylinder.radius
        low = c[2] - abs(a[2]) * half - r * math.sqrt(max(0.0, 1.0 - a[2] ** 2))
        return low, c[0], c[1]
    if geom.mesh is not None:
        return urdf_mesh.lowest(mesh(geom.mesh.filename), geom.mesh.scale, T)
    return None


def _casters(u, wheel_links, floor: float, tol: float, where: str, packages: dict) -> list:
    """(x, y, link) of the floor contacts (module docstring) in the root frame; a mesh's
    file is found by ``urdf_mesh.mesh_file`` (relative names beside the file ``where``)."""
    base_dir = os.path.dirname(os.path.abspath(where))
    out = []
    for name, link in u.link_map.items():
        if name in wheel_links or not link.collisions:
            continue
        T = u.get_transform(name, u.base_link)

        def mesh(filename, link=name):
            try:
                f = urdf_mesh.mesh_file(filename, base_dir=base_dir, packages=packages, link=link)
                return urdf_mesh.vertices(f, link)
            except ValueError as e:
                raise ValueError(f"{where}: {e}") from None

        lows = []
        for c in link.collisions:
            if c.geometry is not None:
                pose = T @ (np.eye(4) if c.origin is None else c.origin)
                low = _lowest(c.geometry, pose, mesh)
                if low is not None:
                    lows.append(low)
        if lows and min(lows)[0] <= floor + tol:
            z, x, y = min(lows)
            out.append((x, y, name))
    return out


def _mass_properties(u, where: str) -> dict:
    """Total mass, centre of mass (root frame) and the links' rotated inertias."""
    parts = []
    for name, link in u.link_map.items():
        inr = link.inertial
        if inr is None or not inr.mass:
            continue
        T = u.get_transform(name, u.base_link) @ (np.eye(4) if inr.origin is None else inr.origin)
        Iin = np.zeros((3, 3)) if inr.inertia is None else np.asarray(inr.inertia, float)
        parts.append((name, float(inr.mass), T[:3, 3], T[:3, :3] @ Iin @ T[:3, :3].T))
    if not parts:
        raise ValueError(f"{where}: no link has an inertial/mass")
    m = sum(p[1] for p in parts)
    com = sum(p[1] * p[2] for p in parts) / m
    return {"m": m, "com": com, "parts": parts}


def import_urdf(
    path,
    *,
    args: dict | None = None,
    packages: dict | None = None,
    wheels=None,
    floor_tol: float = FLOOR_TOL,
) -> Imported:
    """Read ``path`` (.urdf or .xacro; ``args``, ``packages`` as in ``expand``) by the rules
    of the module docstring. ``wheels``: (left, right) joint names, else the continuous
    joints. Raises ValueError naming the file and the element (a URDF with no recognisable
    differential drive: the joints it has).

    Over 60 lines: one pass over the model, from the wheels to the mass properties, keeping
    every number next to the URDF element it is read from."""
    where = str(path)
    u = _model(expand(path, args, packages), where)
    ja, jb = _wheel_pair(u, wheels, where)
    wa, wb = _wheel(u, ja, where), _wheel(u, jb, where)
    if not wheels and wa["T"][1, 3] < wb["T"][1, 3]:
        (ja, wa), (jb, wb) = (jb, wb), (ja, wa)
    (jl, wl), (jr, wr) = (ja, wa), (jb, wb)
    cl, cr = wl["T"][:3, 3], wr["T"][:3, 3]
    if not cl[1] > cr[1]:
        raise ValueError(f"{where}: the left wheel {jl.name} is not left of {jr.name} (+y)")
    if abs(cl[0] - cr[0]) > floor_tol or abs(cl[2] - cr[2]) > floor_tol:
        raise ValueError(
            f"{where}: wheel joints {jl.name} and {jr.name} are not on one lateral axle "
            f"(origins {np.round(cl, 4).tolist()} and {np.round(cr, 4).tolist()})"
        )
    if abs(wl["r"] - wr["r"]) > RADIUS_RTOL * max(wl["r"], wr["r"]):
        raise ValueError(
            f"{where}: the wheels' collision cylinders differ in radius ({wl['r']} m on "
            f"{jl.child}, {wr['r']} m on {jr.child}); the model has one wheel radius"
        )
    r = 0.5 * (wl["r"] + wr["r"])
    mid = 0.5 * (cl + cr)
    floor = mid[2] - r
    mp = _mass_properties(u, where)
    m, com = mp["m"], mp["com"]
    inertia = sum(
        I[2, 2] + mi * ((p[0] - com[0]) ** 2 + (p[1] - com[1]) ** 2) for _, mi, p, I in mp["parts"]
    )
    spin = []
    for j, w in ((jl, wl), (jr, wr)):
        part = next((p for p in mp["parts"] if p[0] == j.child), None)
        if part is None:
            raise ValueError(f"{where}: wheel link {j.child} has no inertial/mass")
        _, mi, p, I = part
        off = p - w["T"][:3, 3]
        off = off - (off @ w["axis"]) * w["axis"]
        spin.append(w["axis"] @ I @ w["axis"] + mi * off @ off)
    casters = [
        (x - mid[0], y - mid[1], n)
        for x, y, n in _casters(u, {jl.child, jr.child}, floor, floor_tol, where, packages or {})
    ]
    vals = {
        "mass": m,
        "com_x": com[0] - mid[0],
        "com_y": com[1] - mid[1],
        "com_z": com[2] - floor,
        "inertia_com": inertia,
        "wheel_inertia": float(np.mean(spin)),
        "wheel_radius": r,
        "track_width": cl[1] - cr[1],
    }
    links = ", ".join(p[0] for p in mp["parts"])
    src = {
        "mass": f"sum of inertial/mass of links {links}",
        "com_x": "mass-weighted inertial/origin of those links",
        "inertia_com": "inertial/inertia izz (rotated) + parallel-axis terms of those links",
        "wheel_inertia": f"inertial/inertia of {jl.child} and {jr.child} about their joint axes",
        "wheel_radius": f"collision/geometry/cylinder radius of links {jl.child}, {jr.child}",
        "track_width": f"origin of joints {jl.name}, {jr.name} (y distance)",
    }
    src["com_y"] = src["com_z"] = src["com_x"]
    if casters:
        src["casters"] = "the lowest collision geometry of links " + ", ".join(
            c[2] for c in casters
        )
    frames = {}
    for name in u.link_map:
        T = u.get_transform(name, u.base_link)
        frames[name] = (
            T[0, 3] - mid[0],
            T[1, 3] - mid[1],
            math.atan2(T[1, 0], T[0, 0]),
        )
    limits = {}
    for key, attr, unit in (
        ("torque_max", "effort", "N m"),
        ("wheel_speed_max", "velocity", "rad/s"),
    ):
        got = [getattr(j.limit, attr, None) for j in (jl, jr) if j.limit is not None]
        if len(got) == 2 and all(g and g > 0 for g in got):
            limits[key] = (min(got), f"joint limit {attr} of {jl.name}, {jr.name} [{unit}]")
    return Imported(
        name=u.robot.name or os.path.basename(where),
        file=where,
        values={k: float(v) + 0.0 for k, v in vals.items()},
        sources=src,
        wheel_joints={"left": jl.name, "right": jr.name},
        wheel_signs={"left": wl["sign"], "right": wr["sign"]},
        casters=tuple((float(x), float(y), n) for x, y, n in casters),
        frames={k: tuple(float(v) for v in f) for k, f in frames.items()},
        joint_limits=limits,
    )
