"""Outputs of a tuning run: history.csv, report.json, gains.json, PNG plots, the table."""
from __future__ import annotations

import io
import math
import os

import numpy as np

from wmr_jax.io import atomic_write_bytes, save_gains, write_json

from .optimize import HISTORY_COLUMNS

TABLE_ROWS = (("avg path error [mm]", "avg_path_err_mm"), ("max path error [mm]", "max_path_err_mm"),
              ("rms path error [mm]", "rms_path_err_mm"), ("avg |x| error [mm]", "avg_x_err_mm"),
              ("avg |y| error [mm]", "avg_y_err_mm"), ("torque TV [N m]", "torque_tv"),
              ("control energy", "control_energy"))


def summarize(metrics: dict, status) -> dict:
    """Mean over scenarios of each metric, plus the worst scenario's max path error."""
    out = {k: float(np.mean(v)) for k, v in metrics.items()}
    out["worst_max_path_err_mm"] = float(np.max(metrics["max_path_err_mm"]))
    out["diverged"] = int(np.sum(np.asarray(status) != 0))
    return out


def write_history(path: str, history: np.ndarray) -> None:
    buf = io.StringIO()
    buf.write(",".join(HISTORY_COLUMNS) + "\n")
    for row in np.asarray(history).reshape(-1, len(HISTORY_COLUMNS)):
        vals = []
        for c, v in zip(HISTORY_COLUMNS, row):
            if c in ("step", "sims", "nonfinite"):
                vals.append(str(int(v)))
            else:
                vals.append("" if not math.isfinite(v) else f"{v:.6g}")
        buf.write(",".join(vals) + "\n")
    atomic_write_bytes(path, buf.getvalue().encode())


def table(report: dict) -> str:
    """The before/after table on the test scenarios (hard saturation)."""
    b, a = report["default"], report["tuned"]
    lines = [f"{report['controller']} on {report['path']} (payload {report['payload']}), "
             f"{report['n_test']} test scenarios (unseen in tuning), hard sat, method {report['method']}",
             f"{'':24s}{'default':>12s}{'tuned':>12s}{'ratio':>9s}"]
    for lab, k in TABLE_ROWS:
        r = b[k] / a[k] if a[k] > 0 else math.inf
        lines.append(f"{lab:24s}{b[k]:12.3f}{a[k]:12.3f}{r:9.2f}")
    lines.append(f"{'diverged scenarios':24s}{b['diverged']:12d}{a['diverged']:12d}")
    lines.append(f"improvement (avg path error): {report['improvement_factor']:.2f}x   "
                 f"wall-clock {report['wall_clock_s']:.1f} s, {report['simulations']} training "
                 f"rollouts, {report['steps_done']} steps, stop: {report['stop_reason']}")
    return "\n".join(lines)


def plot_losses(path: str, history: np.ndarray, title: str = "") -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h = np.asarray(history).reshape(-1, len(HISTORY_COLUMNS))
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.plot(h[:, 0], h[:, 1], label="train (smooth sat)")
    m = np.isfinite(h[:, 2])
    ax.plot(h[m, 0], h[m, 2], "o-", ms=3, label="held-out (hard sat)")
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("objective [mm]")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_before_after(path: str, before: dict, after: dict, title: str = "") -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    b, a = np.asarray(before["avg_path_err_mm"]), np.asarray(after["avg_path_err_mm"])
    bm, am = np.asarray(before["max_path_err_mm"]), np.asarray(after["max_path_err_mm"])
    order = np.argsort(b)
    x = np.arange(b.size)
    fig, axs = plt.subplots(1, 2, figsize=(10, 4.0))
    for ax, (u, v, lab) in zip(axs, ((b, a, "avg"), (bm, am, "max"))):
        ax.bar(x - 0.2, u[order], 0.4, label="default gains")
        ax.bar(x + 0.2, v[order], 0.4, label="tuned gains")
        ax.set_yscale("log")
        ax.set_xlabel("held-out scenario (sorted by default error)")
        ax.set_ylabel(f"{lab} path error [mm]")
        ax.grid(True, which="both", axis="y", alpha=0.3)
        ax.legend()
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_all(out: str, result, plots: bool = True) -> list:
    """gains.json, history.csv, report.json and the PNGs; returns the paths written."""
    os.makedirs(out, exist_ok=True)
    rep = result.report
    files = {"gains": os.path.join(out, "gains.json"), "history": os.path.join(out, "history.csv"),
             "report": os.path.join(out, "report.json")}
    save_gains(files["gains"], result.gains, controller=rep["controller"], reference=rep["path"],
               payload=rep["payload"], method=rep["method"], seed=rep["seed"],
               heldout_avg_path_err_mm=rep["tuned"]["avg_path_err_mm"])
    write_history(files["history"], result.history)
    if plots:
        files["loss_plot"] = os.path.join(out, "loss.png")
        files["path_error_plot"] = os.path.join(out, "path_error.png")
        t = f"{rep['controller']} on {rep['path']}, {rep['method']}"
        plot_losses(files["loss_plot"], result.history, t)
        plot_before_after(files["path_error_plot"], result.test_default, result.test_tuned, t)
    rep = dict(rep, files={k: os.path.basename(v) for k, v in files.items()})
    write_json(files["report"], rep)
    return list(files.values())
