"""Matplotlib figures of single runs (labelled axes, SI units).

Figures are built with matplotlib's object API (``matplotlib.figure.Figure``), so library
code never selects or switches the caller's backend and never touches pyplot's global
state; save them with ``fig.savefig(path)`` (PNG, SVG or PDF by the file's extension).
"""

from __future__ import annotations

import math

import numpy as np

COORDS = ("x_c", "y_c", "phi", "theta_r", "theta_l")


def sliding_variables(res, gains) -> np.ndarray:
    """s = ed + Lambda e of (20) along an unbatched run, (N+1, 5), heading error wrapped."""
    q, qr = np.asarray(res.q), np.asarray(res.ref.q)
    e = q - qr
    e[:, 2] = np.arctan2(np.sin(e[:, 2]), np.cos(e[:, 2]))
    ed = np.asarray(res.qdot) - np.asarray(res.ref.qd)
    return ed + np.asarray(gains.lam, dtype=float) * e


def plot_run(res, title: str = "", *, tau_max=None, gains=None):
    """An unbatched ``SimResult`` (saved trajectory): the tracked path against the
    reference, the x / y / path errors, the wheel torques against time (with the limit
    lines when ``tau_max`` (2,) or a scalar is finite) and, with ``gains``, the sliding
    variables s / eps of (20) (|s / eps| <= 1 is the boundary layer). Returns a Figure."""
    from matplotlib.figure import Figure

    if res.q is None or np.ndim(res.q) != 2:
        raise ValueError("plot_run needs one unbatched run with its trajectory (save=True)")
    q, qr, t = np.asarray(res.q), np.asarray(res.ref.q), np.asarray(res.t)
    npanel = 4 if gains is not None else 3
    fig = Figure(figsize=(5.0 * npanel, 4.5))
    ax = fig.subplots(1, npanel)
    ax[0].plot(qr[:, 0], qr[:, 1], "k--", label="reference")
    ax[0].plot(q[:, 0], q[:, 1], label="robot")
    ax[0].set_xlabel("x [m]")
    ax[0].set_ylabel("y [m]")
    ax[0].set_aspect("equal", adjustable="datalim")
    ax[0].legend()
    e = (q - qr)[:, :2] * 1e3
    ax[1].plot(t, e[:, 0], label="x error")
    ax[1].plot(t, e[:, 1], label="y error")
    ax[1].plot(t, np.hypot(e[:, 0], e[:, 1]), label="path error")
    ax[1].set_xlabel("time [s]")
    ax[1].set_ylabel("error [mm]")
    ax[1].legend()
    tau = np.asarray(res.tau)
    ax[2].step(t[:-1], tau[:, 0], where="post", label="right wheel")
    ax[2].step(t[:-1], tau[:, 1], where="post", label="left wheel")
    if tau_max is not None:
        lim = np.broadcast_to(np.asarray(tau_max, dtype=float), (2,))
        for k, ls in ((0, ":"), (1, "-.")):
            if math.isfinite(lim[k]):
                for sign in (1, -1):
                    ax[2].axhline(
                        sign * lim[k],
                        color="r",
                        ls=ls,
                        lw=1,
                        label=f"limit ({'right' if k == 0 else 'left'})" if sign > 0 else None,
                    )
    ax[2].set_xlabel("time [s]")
    ax[2].set_ylabel("wheel torque [N m]")
    ax[2].legend()
    if gains is not None:
        s = sliding_variables(res, gains) / np.asarray(gains.eps, dtype=float)
        for i, name in enumerate(COORDS):
            ax[3].plot(t, s[:, i], label=name)
        ax[3].axhspan(-1, 1, color="0.9", zorder=0)
        ax[3].set_xlabel("time [s]")
        ax[3].set_ylabel("s / eps [-] (sliding variables (20))")
        ax[3].legend()
    fig.suptitle(title)
    fig.tight_layout()
    return fig
