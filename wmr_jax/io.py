"""Files: gains JSON and atomic writes. No pickle anywhere."""
from __future__ import annotations

import json
import math
import os
import tempfile

import numpy as np

from .controllers.base import Gains, gains as _make_gains


def atomic_write_bytes(path: str, data: bytes) -> None:
    """Write then rename, so a reader never sees a partial file."""
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=d, prefix=".tmp-", suffix=os.path.basename(path))
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if hasattr(x, "tolist"):
        return _jsonable(np.asarray(x).tolist())
    if isinstance(x, float) and not math.isfinite(x):
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    return x


def write_json(path: str, obj) -> None:
    atomic_write_bytes(path, (json.dumps(_jsonable(obj), indent=2, allow_nan=False) + "\n").encode())


def read_json(path: str, what: str = "file"):
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as e:
        raise ValueError(f"cannot read {what} {path!r}: {e.strerror}") from None
    try:
        return json.loads(data.decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{what} {path!r} is not valid JSON ({e})") from None


def gains_to_dict(g: Gains, **meta) -> dict:
    d = {k: np.asarray(getattr(g, k), dtype=float).tolist() for k in Gains._fields}
    d.update(meta)
    return d


def save_gains(path: str, g: Gains, **meta) -> None:
    """Write gains as JSON: {"lam": [5], "psi": [5], "eps": [5], "w": [5], ...meta}."""
    write_json(path, gains_to_dict(g, **meta))


def load_gains(path: str) -> Gains:
    """Read and validate a gains file (shapes (5,), lam/eps > 0, psi/w >= 0).

    'w' is optional (defaults to the standard allocation weights); scalars broadcast."""
    d = read_json(path, "gains file")
    if not isinstance(d, dict):
        raise ValueError(f"gains file {path!r}: expected a JSON object with lam, psi, eps")
    missing = [k for k in ("lam", "psi", "eps") if k not in d]
    if missing:
        raise ValueError(f"gains file {path!r}: missing key(s) {', '.join(missing)}")
    kw = {}
    for k in ("lam", "psi", "eps", "w"):
        if k not in d:
            continue
        try:
            a = np.asarray(d[k], dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"gains file {path!r}: {k} must be numbers, got {d[k]!r}") from None
        if a.shape not in ((), (5,)):
            raise ValueError(f"gains file {path!r}: {k} must have 5 values, got shape {a.shape}")
        kw[k] = a.tolist()  # plain floats: no float64 -> float32 warning when x64 is off
    try:
        return _make_gains(**kw)
    except ValueError as e:
        raise ValueError(f"gains file {path!r}: {e}") from None
