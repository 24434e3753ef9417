"""Files: gains JSON (schema 1), JSON/TOML reading with errors that name the file, atomic
writes. No pickle anywhere.

Gains file, schema 1 (docs/your_robot.md):
    {"schema": 1, "controller": "smctd", "td": 0.1, "path": "circle",
     "coordinates": ["x_c", "y_c", "phi", "theta_r", "theta_l"],
     "units": {"lam": [...], "psi": [...], "eps": [...], "w": [...]},
     "lam": [5 floats], "psi": [...], "eps": [...], "w": [...], ...further metadata}
Values are written from float64 (float32 values as the shortest decimal that reads back
to the same float32), so 0.01 is written 0.01. Files without "schema" (before schema 1)
are still read.
"""

from __future__ import annotations

import json
import math
import os
import stat
import tempfile

import numpy as np

from wmr_jax import controllers as _ctrl
from wmr_jax._files import kind_of, read_checked_json, read_json, read_text, read_toml  # noqa: F401
from wmr_jax._util import clean_floats, has_bool, short_repr
from wmr_jax.controllers.base import Gains

SCHEMA = 1
COORDINATES = ("x_c", "y_c", "phi", "theta_r", "theta_l")


def units_of(controller) -> dict:
    """The per-coordinate units of a controller's gains, from its declarations (a gain
    stated in m-units for x and y is in rad-units for phi and the wheel angles)."""
    c = _ctrl.get(controller)
    out: dict = {}
    for q in c.GAINS:
        rot = "rad" + q.units[1:] if q.units.startswith("m") else q.units
        out[q.name] = [q.units] * 2 + [rot] * 3
    out["td"] = "s"
    return out


UNITS = units_of("smctd")  # the sliding-mode family's
_RESERVED = ("schema", "coordinates", "units") + tuple(
    sorted({q.name for c in _ctrl.BUILTINS.values() for q in c.GAINS})
)


def _controller_for(g=None, name=None):
    """The built-in controller a gains file is about: its stored name, else 'smctd' for
    sliding-mode gains (and no gains), else the first built-in whose gains type ``g`` is."""
    if name is None and (g is None or isinstance(g, Gains)):
        return _ctrl.get("smctd")
    found = [c() for c in _ctrl.BUILTINS.values() if isinstance(g, c.Gains)]
    if name is None and not found:
        raise ValueError(f"gains must be a built-in controller's gains, got {type(g).__name__}")
    return _ctrl.get(name) if name is not None else found[0]


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


def check_output(path: str) -> None:
    """Refuse (ValueError naming the path) to replace anything but a regular file: a
    directory, device node, FIFO or socket, or a symlink to one, is never renamed over."""
    try:
        mode = os.stat(path).st_mode  # follows a symlink: what it points to counts
    except FileNotFoundError:
        return  # a new path (or a dangling symlink, replaced by the file)
    except OSError as e:
        raise ValueError(f"cannot write {str(path)!r}: {e.strerror}") from None
    if stat.S_ISREG(mode):
        return
    link = " (through a symlink)" if os.path.islink(path) else ""
    raise ValueError(
        f"refusing to write {str(path)!r}: it is {kind_of(mode)}{link}, not a regular file"
    )


def atomic_write_bytes(path: str, data: bytes) -> None:
    """Write then rename, so a reader never sees a partial file; the file's mode is
    0666 & ~umask like any other program's (mkstemp alone would leave it 0600). Only a
    regular file or a new path is replaced (``check_output``)."""
    check_output(path)
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=d, prefix=".tmp-", suffix=os.path.basename(path))
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def jsonable(x):
    """JSON types: arrays to lists (float32 as they read); nan, inf, -inf to null, "inf", "-inf"."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if hasattr(x, "dtype") and np.issubdtype(np.asarray(x).dtype, np.floating):
        return jsonable(clean_floats(x))
    if hasattr(x, "tolist"):
        return jsonable(np.asarray(x).tolist())
    if isinstance(x, float) and not math.isfinite(x):
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    return x


_jsonable = jsonable  # the name earlier versions used


def write_json(path: str, obj) -> None:
    """Write ``obj`` (made JSON-safe by ``jsonable``) to ``path`` atomically."""
    text = json.dumps(jsonable(obj), indent=2, allow_nan=False) + "\n"
    atomic_write_bytes(path, text.encode())


def gains_to_dict(g: Gains, /, **meta) -> dict:
    """The schema-1 gains document: the four 5-vectors, coordinates, units and ``meta``
    (controller, td, path and anything else JSON-serialisable)."""
    bad = [k for k in meta if k in _RESERVED]
    if bad:
        raise ValueError(f"gains metadata may not set {', '.join(bad)} (written by the library)")
    if "td" in meta and meta["td"] is not None:
        from wmr_jax._util import check_time_step

        meta = dict(meta, td=check_time_step("td", meta["td"]))
    if (
        "controller" in meta
        and meta["controller"] is not None
        and not isinstance(meta["controller"], str)
    ):
        raise ValueError(f"controller must be a name, got {short_repr(meta['controller'])}")
    d = {"schema": SCHEMA}
    for k in ("controller", "td", "path"):
        if k in meta:
            d[k] = meta.pop(k)
    ctrl = _controller_for(g, d.get("controller"))
    ctrl.validate(g)
    d["coordinates"] = list(COORDINATES)
    d["units"] = units_of(ctrl)
    for k in ctrl.Gains._fields:
        d[k] = clean_floats(np.asarray(getattr(g, k)))
    d.update(meta)
    return jsonable(d)


def save_gains(file, g: Gains, /, **meta) -> None:
    """Write gains as schema-1 JSON; give ``controller``, ``td`` and ``path`` (the path's
    name) so that a reader can run them as tuned, plus any further metadata."""
    atomic_write_bytes(
        file, (json.dumps(gains_to_dict(g, **meta), indent=2, allow_nan=False) + "\n").encode()
    )


def _has_str(v) -> bool:
    """Whether a JSON value holds a string anywhere (iterative: nesting depth is free)."""
    todo = [v]
    while todo:
        x = todo.pop()
        if isinstance(x, str):
            return True
        if isinstance(x, list):
            todo.extend(x)
    return False


def _vector(path, k, v):
    if _has_str(v):  # numpy would read "1.0" as a number
        raise ValueError(
            f"gains file {str(path)!r}: {k} must be numbers, got a string in {short_repr(v)}"
        )
    if has_bool(v):
        raise ValueError(
            f"gains file {str(path)!r}: {k} must be numbers, got a boolean in {short_repr(v)}"
        )
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError, OverflowError, RecursionError):
        raise ValueError(
            f"gains file {str(path)!r}: {k} must be numbers, got {short_repr(v)}"
        ) from None
    if a.shape not in ((), (5,)):
        raise ValueError(f"gains file {str(path)!r}: {k} must have 5 values, got shape {a.shape}")
    return a.tolist()  # plain floats: no float64 -> float32 warning when x64 is off


def _check_settings(where: str, meta: dict) -> None:
    """The stored run settings: controller (a registered name), sat, alloc (names) and
    nominal (a robot table, RobotParams.from_dict); each may be absent or null."""
    from wmr_jax import controllers as _ctrl
    from wmr_jax.model.params import RobotParams

    c = meta.get("controller")
    if c is not None and not isinstance(c, str):
        raise ValueError(f"{where}: controller must be a name, got {short_repr(c)}")
    if c is not None and c not in _ctrl.BUILTINS:
        raise ValueError(
            f"{where}: controller {c!r} is not a built-in controller; choose from "
            f"{', '.join(_ctrl.BUILTINS)}"
        )
    for key, names in (
        ("sat", tuple(_ctrl.base.SATURATIONS)),
        ("alloc", tuple(_ctrl.allocation.ALLOCATIONS)),
    ):
        v = meta.get(key)
        if v is not None and (not isinstance(v, str) or v not in names):
            raise ValueError(f"{where}: {key} must be one of {sorted(names)}, got {short_repr(v)}")
    nom = meta.get("nominal")
    if nom is not None:
        if not isinstance(nom, dict):
            raise ValueError(
                f"{where}: nominal must be a robot table (RobotParams fields), "
                f"got {short_repr(nom)}"
            )
        RobotParams.from_dict(nom, where=f"{where} nominal")


def _check_meta(path, d: dict, ctrl) -> dict:
    meta = {k: v for k, v in d.items() if k not in ctrl.Gains._fields}
    where = f"gains file {str(path)!r}"
    sch = meta.get("schema", 0)
    if isinstance(sch, bool) or not isinstance(sch, int) or sch < 0:
        raise ValueError(f"{where}: schema must be an integer, got {short_repr(sch)}")
    if sch > SCHEMA:
        raise ValueError(f"{where}: schema {sch} is newer than this wmr-jax reads ({SCHEMA})")
    meta["schema"] = sch
    if "coordinates" in meta and meta["coordinates"] != list(COORDINATES):
        raise ValueError(
            f"{where}: coordinates must be {list(COORDINATES)}, got "
            f"{short_repr(meta['coordinates'])}"
        )
    if "units" in meta and meta["units"] != units_of(ctrl):
        raise ValueError(
            f"{where}: units must be the library's {short_repr(units_of(ctrl))} (or "
            f"absent), got {short_repr(meta['units'])}"
        )
    if meta.get("path") is not None and not isinstance(meta["path"], str):
        raise ValueError(f"{where}: path must be the path's name, got {short_repr(meta['path'])}")
    _check_settings(where, meta)
    if meta.get("td") is not None:
        td = meta["td"]
        if (
            isinstance(td, bool)
            or not isinstance(td, (int, float))
            or not (math.isfinite(td) and td > 0)
        ):
            raise ValueError(
                f"{where}: td must be a positive number of seconds, got {short_repr(td)}"
            )
        meta["td"] = float(td)
    return meta


def load_gains_file(path, *, checked: bool = False) -> tuple[Gains, dict]:
    """Read and validate a gains file: (gains, metadata).

    The metadata dict holds everything but the gains: "schema" (0 for files written
    before schema 1), and when present "controller", "td" [s], "path", "coordinates",
    "units" and whatever else was stored. Gains: shapes (5,) (scalars broadcast),
    lam/eps > 0, psi/w >= 0; 'w' is optional (the standard allocation weights). The
    stored settings are checked too (each may be absent): controller a registered name,
    td > 0, sat 'hard' | 'smooth', alloc 'weighted' | 'literal', nominal a robot table,
    path a string, units exactly ``UNITS``, coordinates exactly ``COORDINATES``.
    ``checked``: a file the tool wrote (a run folder's gains.json), read by
    ``read_checked_json`` (no symlink, no FIFO, bounded)."""
    d = (read_checked_json if checked else read_json)(path, "gains file")
    if not isinstance(d, dict):
        raise ValueError(f"gains file {str(path)!r}: expected a JSON object with lam, psi, eps")
    _check_settings(f"gains file {str(path)!r}", {"controller": d.get("controller")})
    ctrl = _controller_for(name=d.get("controller"))
    kw = _gain_vectors(path, d, ctrl)
    meta = _check_meta(path, d, ctrl)
    try:
        return ctrl.gains(**kw), meta
    except ValueError as e:
        raise ValueError(f"gains file {str(path)!r}: {e}") from None


def _gain_vectors(path, d: dict, ctrl, prefix: str = "") -> dict:
    """The gain vectors of a table ``d`` (the controller's gains; the allocation weights
    'w' optional), each checked by ``_vector``; ``prefix`` names a nested table."""
    names = ctrl.Gains._fields
    missing = [prefix + k for k in names if k not in d and k != "w"]
    if missing:
        raise ValueError(f"gains file {str(path)!r}: missing key(s) {', '.join(missing)}")
    return {k: _vector(path, prefix + k, d[k]) for k in names if k in d}


def tv_reference(meta: dict, file=None) -> Gains | None:
    """The gains a ``wmr tune`` run's chatter budget was relative to (gains.json's
    ``tv_reference``: lam, psi, eps, w), or None in a file without one. ValueError names
    the file and the key."""
    ref = meta.get("tv_reference")
    if ref is None:
        return None
    where = f"gains file {str(file)!r}" if file else "gains file"
    if not isinstance(ref, dict):
        raise ValueError(
            f"{where}: tv_reference must be a table with lam, psi, eps, got {short_repr(ref)}"
        )
    ctrl = _controller_for(name=meta.get("controller"))
    kw = _gain_vectors(file, ref, ctrl, "tv_reference.")
    try:
        return ctrl.gains(**kw)
    except ValueError as e:
        raise ValueError(f"{where}: tv_reference: {e}") from None


def _distribution_record(d, where: str):
    """A Distribution from gains.json's record (JSON: pairs as lists, inf as "inf")."""
    from wmr_jax.model import distributions

    if not isinstance(d, dict):
        raise ValueError(f"{where}: distribution must be a table of keys, got {short_repr(d)}")
    d = {k: (math.inf if v == "inf" else v) for k, v in d.items()}
    try:
        return distributions.from_dict(d)
    except ValueError as e:
        raise ValueError(f"{where}: {e}") from None


def tuned_for(meta: dict, file=None) -> dict:
    """What a gains file says the gains were tuned on (``wmr tune`` records it):
    {"robot": Robot or None (Drishti), "distribution": Distribution or None, "t_final":
    float or None, "batches": {seed, n_train, n_heldout, n_test} or None, "path": the
    path's name or None, "path_file": the CSV it was read from or None, "smooth": the
    path's smoothing [m] or None}. Files written before the record hold only some."""
    from wmr_jax.model.robot import Robot

    where = f"gains file {str(file)!r}" if file else "gains file"
    out: dict = {
        "robot": None,
        "distribution": None,
        "t_final": None,
        "batches": None,
        "path": meta.get("path"),
        "path_file": meta.get("path_file"),
        "smooth": meta.get("smooth"),
    }
    if isinstance(meta.get("robot"), dict):
        out["robot"] = Robot.from_dict(meta["robot"], f"{where} robot")
    if meta.get("distribution") is not None:
        out["distribution"] = _distribution_record(meta["distribution"], where)
    if meta.get("t_final") is not None:
        from wmr_jax._util import check_number

        out["t_final"] = float(check_number(f"{where}: t_final", meta["t_final"], positive=True))
    b = meta.get("batches")
    if isinstance(b, dict):
        keys = ("seed", "n_train", "n_heldout", "n_test")
        if not all(isinstance(b.get(k), int) and b[k] >= 0 for k in keys):
            raise ValueError(f"{where}: batches must hold integers {', '.join(keys)}")
        out["batches"] = {k: b[k] for k in keys}
    for k in ("path_file",):
        if out[k] is not None and not isinstance(out[k], str):
            raise ValueError(f"{where}: {k} must be a file name, got {short_repr(out[k])}")
    return out


def stored_settings(meta: dict, given: dict, *, force: bool = False, file=None) -> dict:
    """Settings to run a gains file with: each key of ``given`` (e.g. controller, td, sat,
    alloc; None = not given) takes the value stored in ``meta`` when not given, the given
    one when nothing is stored. A given value that contradicts the stored one is refused
    (ValueError naming both) unless ``force``, in which case the given value wins. Keys
    neither given nor stored come back as None."""
    out = {}
    for key, arg in given.items():
        stored = meta.get(key)
        if arg is not None and stored is not None and arg != stored and not force:
            where = f" {str(file)!r}" if file is not None else ""
            raise ValueError(
                f"{key} = {arg!r} contradicts the gains file{where}'s {key} = "
                f"{stored!r} (force to override)"
            )
        out[key] = arg if arg is not None else stored
    return out


def load_gains(path) -> Gains:
    """Read and validate a gains file (``load_gains_file`` without the metadata)."""
    return load_gains_file(path)[0]
