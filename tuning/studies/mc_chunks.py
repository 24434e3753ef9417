"""The chunk files of a Monte-Carlo study (``DIR/chunks/chunk_NNNNNN.npz``): where they
are, and reading one back, trusted only when it is this study's and of the chunk layout
(else it is recomputed)."""

from __future__ import annotations

import io
import os

import jax
import numpy as np

import wmr_jax
from wmr_jax.model import distributions as _dists

from ..store import distributed as _dist
from ..store.files import load_npz
from .mc_outputs import METRIC_KEYS


def chunk_path(out_dir: str, c: int) -> str:
    return os.path.join(out_dir, "chunks", f"chunk_{c:06d}.npz")


def chunk_keys() -> tuple:
    """The arrays of a finished chunk (what ``mc_program.compile_chunk``'s function returns)."""
    return (
        METRIC_KEYS + ("status", "t_fail", "index") + tuple("param_" + k for k in _dists.TABLE_KEYS)
    )


def load_chunk(path: str, start: int, count: int, ident: str):
    """A finished chunk of this study, or None when missing, unreadable, another study's
    or not of the chunk layout (every key of ``chunk_keys``, each a numeric array of
    length ``count``, index = start .. start+count-1, status codes of ``Status``); it is
    then recomputed."""
    if not os.path.isfile(path):
        return None
    try:
        d = load_npz(path)
    except ValueError:
        return None
    if str(d.pop("identity", "")) != ident:
        return None
    out = {}
    for k in chunk_keys():
        v = d.get(k)
        if (
            v is None
            or v.shape != (count,)
            or v.dtype == bool
            or not np.issubdtype(v.dtype, np.number)
        ):
            return None
        out[k] = v
    if (
        not np.issubdtype(out["status"].dtype, np.integer)
        or not np.isin(out["status"], [int(s) for s in wmr_jax.simulation.status.Status]).all()
    ):
        return None
    if not np.array_equal(out["index"], np.arange(start, start + count)):
        return None
    return out


def load_shared(path: str, start: int, count: int, ident: str):
    """``load_chunk`` as process 0 sees it, on every process (one process: itself), so
    all processes agree on what to compute and only process 0 reads the directory."""
    if jax.process_count() == 1:
        return load_chunk(path, start, count, ident)
    data = None
    if jax.process_index() == 0:
        d = load_chunk(path, start, count, ident)
        if d is not None:
            buf = io.BytesIO()
            np.savez(buf, **d)
            data = buf.getvalue()
    data = _dist.broadcast_bytes(data)
    return None if data is None else dict(load_npz(io.BytesIO(data)))
