"""Matplotlib figures of single runs (labelled axes, SI units)."""
from __future__ import annotations

import numpy as np


def plot_run(res, title: str = ""):
    """Path vs reference, and x/y/path error over time, for an unbatched SimResult."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    q, qr, t = np.asarray(res.q), np.asarray(res.ref.q), np.asarray(res.t)
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.5))
    ax[0].plot(qr[:, 0], qr[:, 1], "k--", label="reference")
    ax[0].plot(q[:, 0], q[:, 1], label="robot")
    ax[0].set_xlabel("x [m]")
    ax[0].set_ylabel("y [m]")
    ax[0].axis("equal")
    ax[0].legend()
    e = (q - qr)[:, :2] * 1e3
    ax[1].plot(t, e[:, 0], label="x error")
    ax[1].plot(t, e[:, 1], label="y error")
    ax[1].plot(t, np.hypot(e[:, 0], e[:, 1]), label="path error")
    ax[1].set_xlabel("time [s]")
    ax[1].set_ylabel("error [mm]")
    ax[1].legend()
    fig.suptitle(title)
    fig.tight_layout()
    return fig
