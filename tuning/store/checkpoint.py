"""Checkpoints of a tuning run: one .npz of plain arrays (no pickle), written atomically.

Keys: ``meta`` (a JSON string: the run's configuration, for the resume check), ``h_*``
harness arrays (step, best parameters, history, counters) and ``m_*`` the method's state
(optimiser state leaves, CMA-ES generations). Loading never unpickles (allow_pickle=False).
"""

from __future__ import annotations

import io
import json
import os
import zipfile

import numpy as np

from wmr_jax._files import MAX_ARRAY_BYTES, read_checked

from .files import atomic_write_bytes, canonical_json

FILENAME = "checkpoint.npz"


def save(path: str, meta: dict, harness: dict, method: dict) -> None:
    arrays = {"meta": np.array(canonical_json(meta))}
    arrays.update({f"h_{k}": np.asarray(v) for k, v in harness.items()})
    arrays.update({f"m_{k}": np.asarray(v) for k, v in method.items()})
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def load(path: str):
    """-> (meta, harness, method) or raise ValueError with a one-line reason."""
    raw = io.BytesIO(read_checked(path, "checkpoint", MAX_ARRAY_BYTES))  # no link, no FIFO
    try:
        with np.load(raw, allow_pickle=False) as f:
            data = {k: f[k] for k in f.files}
    except OSError as e:
        raise ValueError(f"cannot read checkpoint {path!r}: {e.strerror or e}") from None
    except (ValueError, zipfile.BadZipFile, EOFError, KeyError) as e:
        raise ValueError(
            f"checkpoint {path!r} is unreadable ({type(e).__name__}: {e})".splitlines()[0]
        ) from None
    if "meta" not in data:
        raise ValueError(f"checkpoint {path!r} is unreadable (no meta record)")
    try:
        meta = json.loads(str(data["meta"]))
    except json.JSONDecodeError:
        raise ValueError(f"checkpoint {path!r} is unreadable (bad meta record)") from None
    harness = {k[2:]: v for k, v in data.items() if k.startswith("h_")}
    method = {k[2:]: v for k, v in data.items() if k.startswith("m_")}
    return meta, harness, method


# the dtype kinds a stored array may have, by the kind of the array it stands for
_KINDS = {"f": "fiu", "i": "iu", "u": "iu", "b": "b", "U": "U", "c": "fiuc"}
_KIND_NAMES = {
    "f": "numbers",
    "i": "integers",
    "u": "integers",
    "b": "booleans",
    "U": "a string",
    "c": "numbers",
}


def _shape_text(shape) -> str:
    """A reference shape; a leading 0 (a growing axis, e.g. generations) reads 'n'."""
    if shape and shape[0] == 0:
        return "(" + ", ".join(["n"] + [str(d) for d in shape[1:]]) + ")"
    return str(tuple(shape))


def _shape_ok(shape, ref) -> bool:
    if tuple(shape) == tuple(ref):
        return True
    return bool(ref) and ref[0] == 0 and len(shape) == len(ref) and shape[1:] == ref[1:]


def check_layout(path: str, arrays: dict, reference: dict, prefix: str) -> None:
    """Every array of ``reference`` (e.g. ``method.to_arrays(method.init(z0))``) must be
    in ``arrays`` with a compatible dtype (numbers for numbers, integers for integers,
    strings for strings) and the same shape (any length along a leading axis of length 0
    in the reference). ValueError naming the file and the array (``prefix`` + key)."""
    for key, ref in reference.items():
        name, ref = prefix + key, np.asarray(ref)
        if key not in arrays:
            raise ValueError(f"checkpoint {path!r}: missing array {name}")
        a = np.asarray(arrays[key])
        kinds = _KINDS.get(ref.dtype.kind, ref.dtype.kind)
        if a.dtype.kind not in kinds:
            what = _KIND_NAMES.get(ref.dtype.kind, str(ref.dtype))
            raise ValueError(f"checkpoint {path!r}: {name} must be {what}, got dtype {a.dtype}")
        if not _shape_ok(a.shape, ref.shape):
            raise ValueError(
                f"checkpoint {path!r}: {name} must have shape "
                f"{_shape_text(ref.shape)}, got {a.shape}"
            )


def exists(out_dir: str | None) -> bool:
    return bool(out_dir) and os.path.exists(os.path.join(out_dir, FILENAME))
