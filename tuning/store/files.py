"""Atomic files without pickle: npz archives of plain arrays, JSON, CSV text.

Every file is written to a temporary name in its directory and renamed into place, so a
reader (or a resumed run) never sees a partial file; files follow the umask like any
other program's."""
from __future__ import annotations

import hashlib
import io
import json
import math
import os
import tempfile
import zipfile

import numpy as np

from wmr_jax.io import read_json

__all__ = ["save_npz", "load_npz", "atomic_write_bytes", "write_json", "read_json",
           "identity", "canonical_json"]


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


def atomic_write_bytes(path: str, data: bytes) -> None:
    """Write then rename, so a reader never sees a partial file; mode 0666 & ~umask."""
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=d, prefix=".tmp-", suffix=os.path.basename(path))
    try:
        os.fchmod(fd, 0o666 & ~_umask())   # mkstemp creates 0600 whatever the umask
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
    """Plain JSON types: arrays to lists, non-finite floats to null / "inf" / "-inf"."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if hasattr(x, "tolist"):
        return jsonable(np.asarray(x).tolist())
    if isinstance(x, float) and not math.isfinite(x):
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    return x


def write_json(path: str, obj) -> None:
    text = json.dumps(jsonable(obj), indent=2, allow_nan=False) + "\n"
    atomic_write_bytes(path, text.encode())


def save_npz(path: str, arrays: dict) -> None:
    buf = io.BytesIO()
    np.savez(buf, **{k: np.asarray(v) for k, v in arrays.items()})
    atomic_write_bytes(path, buf.getvalue())


def load_npz(path: str) -> dict:
    """All arrays of an npz file (never unpickles); ValueError with a one-line reason."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except OSError as e:
        raise ValueError(f"cannot read {path!r}: {e.strerror or e}") from None
    except (ValueError, zipfile.BadZipFile, EOFError, KeyError) as e:
        raise ValueError(f"{path!r} is unreadable ({type(e).__name__})") from None


def canonical_json(obj) -> str:
    return json.dumps(jsonable(obj), sort_keys=True, separators=(",", ":"), allow_nan=False)


def identity(config: dict) -> str:
    """A short stable hash of a run's configuration (what decides its results)."""
    return hashlib.sha256(canonical_json(config).encode()).hexdigest()[:16]
