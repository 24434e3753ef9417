"""Reading a finished tuning run's files back (``tuning.load_run``) with errors that name
the file, and the environment record of report.json."""

from __future__ import annotations

import math
import os
import platform

import numpy as np

from wmr_jax.io import read_text


def environment() -> dict:
    """Package versions and the device, for report.json."""
    import jax
    import optax

    import wmr_jax

    return {
        "wmr_jax": wmr_jax.__version__,
        "jax": jax.__version__,
        "optax": optax.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "device": str(jax.devices()[0].device_kind),
        "platform": jax.default_backend(),
        "devices": jax.device_count(),
    }


def read_history(path: str, columns) -> np.ndarray:
    """history.csv (its header starting with ``columns``) as an array; a bad file is a
    ValueError naming it and the line."""
    text = read_text(path, "history file").splitlines()
    header = text[0].split(",") if text else []
    if tuple(header[: len(columns)]) != tuple(columns):
        raise ValueError(f"history file {path!r}: the header must start {','.join(columns)}")
    rows = []
    for ln, line in enumerate(text[1:], start=2):
        cells = line.split(",")
        try:
            if len(cells) != len(header):
                raise ValueError
            rows.append([float(x) if x else math.nan for x in cells])
        except ValueError:
            raise ValueError(
                f"history file {path!r} line {ln}: expected {len(header)} numbers"
            ) from None
    return np.asarray(rows, float).reshape(len(rows), len(header))


def check_run_gains(out: str, rep: dict, gains, meta: dict) -> None:
    """gains.json must be the tuned gains that report.json records (not a file copied
    from another run)."""

    def f32(v):  # both files write float32 values as their shortest decimals
        return np.broadcast_to(np.asarray(v, np.float32), (5,))

    tuned = rep["gains_tuned"]
    differ = [k for k, v in tuned.items() if not np.array_equal(f32(getattr(gains, k)), f32(v))]
    differ += [k for k in ("controller", "td", "path", "method", "seed") if meta.get(k) != rep[k]]
    if differ:
        raise ValueError(
            f"{os.path.join(out, 'gains.json')!r} is not this run's result: it differs from "
            f"report.json in {', '.join(differ)}"
        )
