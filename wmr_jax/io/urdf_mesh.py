"""The lowest point of a URDF collision ``mesh`` (the caster rule of ``wmr_jax.io.urdf``
applied to meshes), read with trimesh (a dependency of yourdfpy, the ``urdf`` extra).

A mesh's file is found as ROS finds it: ``package://NAME/REST`` in the folder that
``--package NAME=DIR`` gives, ``file://PATH`` at PATH, any other name relative to the
folder of the URDF (or xacro) file. The mesh's ``scale`` (one number or three) applies
along its own axes before the geometry's pose; the lowest point is its lowest vertex, and
where several vertices share that height (within ``FLAT_TOL``: a flat bottom), the mean
of their x, y.
"""

from __future__ import annotations

import functools
import os

import numpy as np

from wmr_jax.io._extras import need

FLAT_TOL = 1e-6  # m: vertices this close to the lowest one are the flat bottom it lies on


def mesh_file(filename: str, *, base_dir: str, packages: dict, link: str) -> str:
    """The path of a collision mesh ``filename`` of ``link`` (module docstring). Raises
    ValueError naming the link and the file (a package not given, a file not there)."""
    name = str(filename)
    if name.startswith("package://"):
        pkg, _, rest = name[len("package://") :].partition("/")
        if pkg not in packages:
            raise ValueError(
                f"link {link}: collision mesh {name!r} needs the package's folder: "
                f"--package {pkg}=DIR"
            )
        path = os.path.join(os.path.abspath(packages[pkg]), rest)
    elif name.startswith("file://"):
        path = name[len("file://") :]
    else:
        path = name if os.path.isabs(name) else os.path.join(base_dir, name)
    if not os.path.isfile(path):
        raise ValueError(
            f"link {link}: collision mesh file {path!r} (from {name!r}) does not exist"
        )
    return path


@functools.lru_cache(maxsize=32)
def _vertices(path: str, _mtime: int) -> np.ndarray:
    trimesh = need("trimesh", "reading a URDF collision mesh")
    try:
        m = trimesh.load(path, force="mesh")
    except Exception as e:  # trimesh's own errors: an unreadable or unknown format
        raise ValueError(f"{type(e).__name__}: {e}") from None
    v = np.asarray(getattr(m, "vertices", ()), float).reshape(-1, 3)
    if v.shape[0] == 0:
        raise ValueError("the file holds no vertices")
    return v


def vertices(path: str, link: str) -> np.ndarray:
    """The mesh file's vertices (n, 3) in its own frame, unscaled. Raises ValueError naming
    the link and the file."""
    try:
        return _vertices(path, os.stat(path).st_mtime_ns)
    except ValueError as e:
        raise ValueError(f"link {link}: collision mesh file {path!r}: {e}") from None


def lowest(verts: np.ndarray, scale, T: np.ndarray) -> tuple:
    """(lowest z, x, y) of the mesh ``verts`` scaled by ``scale`` at pose ``T`` (4 x 4)."""
    s = np.ones(3) if scale is None else np.broadcast_to(np.asarray(scale, float), (3,))
    pts = (verts * s) @ T[:3, :3].T + T[:3, 3]
    low = pts[:, 2].min()
    flat = pts[pts[:, 2] <= low + FLAT_TOL]
    return float(low), float(flat[:, 0].mean()), float(flat[:, 1].mean())
