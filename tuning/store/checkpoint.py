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
    try:
        with np.load(path, allow_pickle=False) as f:
            data = {k: f[k] for k in f.files}
    except OSError as e:
        raise ValueError(f"cannot read checkpoint {path!r}: {e.strerror or e}") from None
    except (ValueError, zipfile.BadZipFile, EOFError, KeyError) as e:
        raise ValueError(f"checkpoint {path!r} is unreadable ({type(e).__name__}: {e})".splitlines()[0]) from None
    if "meta" not in data:
        raise ValueError(f"checkpoint {path!r} is unreadable (no meta record)")
    try:
        meta = json.loads(str(data["meta"]))
    except json.JSONDecodeError:
        raise ValueError(f"checkpoint {path!r} is unreadable (bad meta record)") from None
    harness = {k[2:]: v for k, v in data.items() if k.startswith("h_")}
    method = {k[2:]: v for k, v in data.items() if k.startswith("m_")}
    return meta, harness, method


def exists(out_dir: str | None) -> bool:
    return bool(out_dir) and os.path.exists(os.path.join(out_dir, FILENAME))
