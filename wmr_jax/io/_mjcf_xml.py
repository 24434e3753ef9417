"""MJCF text from a ``mujoco.MjSpec`` at full float64 precision, a scene that includes a
robot file, and MuJoCo's log file kept out of the current folder (``log_to``): the text
side of ``wmr_jax.io.export_mjcf``.

MuJoCo's writer prints 6 significant digits; ``xml_of`` rewrites every number of the
written tree from the spec's own values (``repr``: the shortest decimal that reads back to
the same float64; a float32 field as the shortest decimal of that float32).
"""

from __future__ import annotations

import contextlib
import math
import os
import xml.etree.ElementTree as ET

MISSING = 'the MJCF export needs MuJoCo: pip install "wmr-jax[mujoco]"'
INTEGRATORS = ("RK4", "Euler", "implicitfast")


def check_step(timestep, integrator) -> None:
    """ValueError unless timestep [s] is positive and integrator one of INTEGRATORS."""
    if not (math.isfinite(timestep) and timestep > 0) or integrator not in INTEGRATORS:
        raise ValueError(
            "timestep must be positive and integrator RK4|Euler|implicitfast, got "
            f"{timestep!r}, {integrator!r}"
        )


def _mujoco():
    try:
        import mujoco
    except ImportError:
        raise ValueError(MISSING) from None
    return mujoco


@contextlib.contextmanager
def log_to(folder=None):
    """MuJoCo's log file (MUJOCO_LOG.TXT, by default in the current folder) goes to
    ``folder`` (None: no file; messages still reach the console) while the block runs;
    the previous setting is restored after."""
    mujoco = _mujoco()
    old = mujoco.MjLogConfig.get()
    keep = (old.logto_file, old.logfile)
    cfg = mujoco.MjLogConfig.get()
    cfg.logto_file = folder is not None
    if folder is not None:
        cfg.logfile = os.path.join(os.fspath(folder), "MUJOCO_LOG.TXT")
    cfg.set()
    try:
        yield
    finally:
        cfg.logto_file, cfg.logfile = keep
        cfg.set()


def _n(x: float) -> str:
    """A float as MJCF text: the shortest decimal that reads back to the same float64."""
    v = float(x)
    if not math.isfinite(v):
        raise ValueError(f"MJCF value must be finite, got {v}")
    s = repr(v + 0.0)
    return s[:-2] if s.endswith(".0") else s


_INERTIAL = {"pos": "ipos", "diaginertia": "inertia"}  # <inertial> attributes of a body


def _exact_attrs(e, obj, names: dict) -> None:
    """Rewrite the numeric attributes of element ``e`` from the spec object ``obj``."""
    import numpy as np

    for attr, text in e.attrib.items():
        field = names.get(attr, attr)
        if attr in ("name", "class") or not hasattr(obj, field):
            continue
        tokens = text.split()
        try:
            [float(t) for t in tokens]
        except ValueError:
            continue  # a keyword ("true", "hinge", ...)
        vals = np.atleast_1d(np.asarray(getattr(obj, field)))
        if vals.dtype.kind not in "fiu" or vals.size < len(tokens):
            continue
        if vals.dtype == np.float32:
            vals = vals.astype(str).astype(float)  # shortest decimals of the float32s
        e.set(attr, " ".join(_n(v) for v in vals.ravel()[: len(tokens)]))


def _exact(spec, root) -> None:
    """Every number the spec holds at full precision in the writer's tree ``root``."""
    lookup = {
        "body": spec.body,
        "joint": spec.joint,
        "geom": spec.geom,
        "general": spec.actuator,
        "numeric": spec.numeric,
        "light": spec.light,
    }
    member = {"joint": "joint", "geom": "geom", "general": "actuator"}

    def walk(e, body, default):
        obj, names = None, {}
        if e.tag == "default" and "class" in e.attrib:
            default = spec.find_default(e.get("class"))
        elif default is not None and e.tag in member:
            obj = getattr(default, member[e.tag])
        elif e.tag == "inertial":
            obj, names = body, _INERTIAL
        elif e.tag in lookup and "name" in e.attrib:
            obj = lookup[e.tag](e.get("name"))
        if obj is not None:
            _exact_attrs(e, obj, names)
        for child in e:
            walk(child, obj if e.tag == "body" else body, default)

    walk(root, spec.worldbody, None)


def xml_of(spec, comment: str | None = None) -> str:
    """The MJCF text of ``spec`` (compiled first: MuJoCo's own check), its numbers at full
    float64 precision (module docstring), with ``comment`` as the first child."""
    with log_to(None):
        spec.compile()
        text = spec.to_xml()
    root = ET.fromstring(text)
    _exact(spec, root)
    if comment:
        root.insert(0, ET.Comment(f" {comment} "))
    ET.indent(root, "  ")
    return ET.tostring(root, encoding="unicode") + "\n"


def scene_xml(
    robot_file: str, *, name: str = "wmr", timestep: float = 0.01, integrator: str = "RK4"
) -> str:
    """The MJCF text of a scene that includes the robot file ``robot_file`` (a path
    relative to the scene file's folder): option (timestep [s], integrator), a floor of
    condim 1 and a light, as ``scene_spec``."""
    check_step(timestep, integrator)
    root = ET.Element("mujoco", model=f"{name} scene")
    root.append(ET.Comment(" wmr-jax export (docs/mujoco.md): the robot on a floor "))
    ET.SubElement(root, "include", file=str(robot_file))
    ET.SubElement(root, "option", timestep=_n(timestep), integrator=integrator)
    world = ET.SubElement(root, "worldbody")
    ET.SubElement(world, "light", name="light", pos="0 0 3", dir="0 0 -1")
    ET.SubElement(world, "geom", name="floor", type="plane", size="0 0 1", condim="1")
    ET.indent(root, "  ")
    return ET.tostring(root, encoding="unicode") + "\n"
