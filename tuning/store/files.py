"""Atomic files without pickle: npz archives of plain arrays, JSON, CSV text.

Every file is written to a temporary name in its directory and renamed into place, so a
reader (or a resumed run) never sees a partial file; files follow the umask like any
other program's."""

from __future__ import annotations

import hashlib
import io
import json
import os
import zipfile

import numpy as np

from wmr_jax._files import MAX_ARRAY_BYTES, read_checked
from wmr_jax.io import atomic_write_bytes, jsonable, read_json, write_json

__all__ = [
    "save_npz",
    "load_npz",
    "atomic_write_bytes",
    "write_json",
    "read_json",
    "identity",
    "canonical_json",
    "save_figure",
    "program_identity",
]


def save_npz(path: str, arrays: dict) -> None:
    buf = io.BytesIO()
    np.savez(buf, **{k: np.asarray(v) for k, v in arrays.items()})
    atomic_write_bytes(path, buf.getvalue())


def load_npz(path, what: str = "archive") -> dict:
    """All arrays of an npz file (never unpickles); ValueError with a one-line reason. A
    path is read by ``read_checked`` (a regular file of a run folder: no symlink, no
    FIFO, at most ``MAX_ARRAY_BYTES``); a file object is read as it is."""
    if isinstance(path, (str, os.PathLike)):
        path = str(path)
        data = io.BytesIO(read_checked(path, what, MAX_ARRAY_BYTES))
    else:
        data = path
    try:
        with np.load(data, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except OSError as e:
        raise ValueError(f"cannot read {path!r}: {e.strerror or e}") from None
    except (ValueError, zipfile.BadZipFile, EOFError, KeyError) as e:
        raise ValueError(f"{path!r} is unreadable ({type(e).__name__})") from None


def save_figure(fig, path: str, **kw) -> None:
    """``fig.savefig`` to memory, then written atomically: a full disk or a kill never
    leaves a truncated image, and only a regular file or a new path is replaced. The
    format is the file's extension (png when it has none)."""
    fmt = os.path.splitext(path)[1].lstrip(".").lower() or "png"
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, **kw)
    atomic_write_bytes(path, buf.getvalue())


def canonical_json(obj) -> str:
    return json.dumps(jsonable(obj), sort_keys=True, separators=(",", ":"), allow_nan=False)


_PROGRAM: dict = {}


def program_identity() -> dict:
    """The package version and a digest of the program that runs (every .py file of
    ``wmr_jax`` and ``tuning``): part of a run's identity, so a resume never mixes results of
    two versions."""
    if not _PROGRAM:
        import wmr_jax

        tuning_root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        h = hashlib.sha256()
        for name, root in (
            ("wmr_jax", os.path.dirname(os.path.abspath(wmr_jax.__file__))),
            ("tuning", tuning_root),
        ):
            for d, dirs, names in sorted(os.walk(root)):
                dirs.sort()
                for f in sorted(n for n in names if n.endswith(".py")):
                    p = os.path.join(d, f)
                    h.update(f"{name}/{os.path.relpath(p, root)}\0".encode())
                    with open(p, "rb") as fh:
                        h.update(fh.read())
        _PROGRAM.update(version=wmr_jax.__version__, digest=h.hexdigest()[:16])
    return dict(_PROGRAM)


def identity(config: dict) -> str:
    """A short stable hash of a run's configuration (what decides its results)."""
    return hashlib.sha256(canonical_json(config).encode()).hexdigest()[:16]
