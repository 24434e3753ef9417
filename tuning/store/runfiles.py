"""A tuning run's files: gains.json's record of what the gains were tuned on, reading a
finished run back (``tuning.load_run``) with errors that name the file, and the
environment record of report.json."""

from __future__ import annotations

import io
import math
import os
import platform

import numpy as np

from wmr_jax._files import read_checked_text
from wmr_jax.controllers.base import Gains
from wmr_jax.io import atomic_write_bytes, gains_to_dict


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


def write_history(path: str, history: np.ndarray, columns, names=()) -> None:
    """history.csv: one row per step, the harness's ``columns`` then ``names``, the
    columns of the step's candidate gains."""
    cols = tuple(columns) + tuple(names)
    buf = io.StringIO()
    h = np.asarray(history, float).reshape(-1, len(cols))
    buf.write(",".join(cols) + "\n")
    for row in h:
        vals = []
        for c, v in zip(cols, row, strict=True):
            if c in ("step", "sims", "nonfinite"):
                vals.append(str(int(v)))
            else:
                vals.append("" if not math.isfinite(v) else f"{v:.6g}")
        buf.write(",".join(vals) + "\n")
    atomic_write_bytes(path, buf.getvalue().encode())


def read_history(path: str, columns) -> np.ndarray:
    """history.csv (its header starting with ``columns``) as an array; a bad file is a
    ValueError naming it and the line."""
    text = read_checked_text(path, "history file").splitlines()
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


def gains_record(report: dict, gains: Gains, extra: dict | None = None) -> dict:
    """gains.json (schema 1): the gains with what they were tuned for and how they did
    (sat 'hard': the controller they were selected and tested with, whatever saturation
    the training loss used)."""
    t = report["test_tuned"]
    spec = report["config"]["problem"]["spec"]
    return gains_to_dict(
        gains,
        controller=report["controller"],
        td=report["td"],
        path=report["path"],
        sat="hard",
        alloc=spec["alloc"],
        substeps=spec["substeps"],
        method=report["method"],
        seed=report["seed"],
        nominal=report["config"]["problem"]["nominal"],
        tv_reference=report["config"]["search"]["tv_reference"],  # the chatter budget's
        **tuned_for(report),
        evaluation={
            "batch": "test",
            "n": t["n"],
            "diverged": t["diverged"],
            "mean_avg_path_err_mm": t["avg_path_err_mm"]["mean"],
            # the improvement factor, over the scenarios both gains finished
            "n_both": report["improvement"]["n_both"],
            "default_mean_both_mm": report["improvement"]["before_mean"],
            "tuned_mean_both_mm": report["improvement"]["after_mean"],
            "ratio": report["improvement"]["factor"],
            "ratio_ci95": report["improvement"].get("factor_ci95"),
            "saturation": "hard",
        },
        **(extra or {}),
    )


def tuned_for(report: dict) -> dict:
    """What the gains were tuned on, as gains.json records it (``wmr_jax.io.tuned_for``
    reads it back): the true robot (None: Drishti) with its limits, the distribution, the
    horizon and the seeded batches (scenarios n_train + n_heldout onwards are the test
    batch), so that simulate, stress and montecarlo given the file default to them."""
    sc = report["config"]["scenarios"]
    return {
        "robot": sc["robot"],
        "distribution": sc["distribution"],
        "t_final": report["config"]["problem"]["t_final"],
        "batches": {k: sc[k] for k in ("seed", "n_train", "n_heldout", "n_test")},
    }
