"""Matplotlib figures of single runs (labelled axes, SI units).

Figures are built with matplotlib's object API (``matplotlib.figure.Figure``), so library
code never selects or switches the caller's backend and never touches pyplot's global
state; save them with ``fig.savefig(path)`` (PNG, SVG or PDF by the file's extension).
"""

from __future__ import annotations

import math

import numpy as np

COORDS = ("x_c", "y_c", "phi", "theta_r", "theta_l")


def scale_to_data(ax, values, margin: float = 0.1) -> None:
    """The y axis scaled to ``values`` (a sequence of arrays) with ``margin`` of their range
    on each side, not to the limit lines drawn on it: a limit far outside the data no longer
    flattens the traces (it stays in the legend, with its value)."""
    lo = min(float(np.min(v)) for v in values)
    hi = max(float(np.max(v)) for v in values)
    pad = margin * max(hi - lo, 1e-3 * max(abs(lo), abs(hi)), 1e-9)
    ax.set_ylim(lo - pad, hi + pad)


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
    lines when ``tau_max`` (2,) or a scalar is finite) and, with sliding-mode ``gains``
    (lam and eps: SMC, SMC-TD, TDC), the sliding variables s / eps of (20) (|s / eps| <= 1
    is the boundary layer; other controllers' gains draw no such panel). Returns a Figure."""
    from matplotlib.figure import Figure

    if res.q is None or np.ndim(res.q) != 2:
        raise ValueError("plot_run needs one unbatched run with its trajectory (save=True)")
    q, qr, t = np.asarray(res.q), np.asarray(res.ref.q), np.asarray(res.t)
    gains = gains if hasattr(gains, "lam") and hasattr(gains, "eps") else None  # s of (20)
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
                        label=f"limit ({'right' if k == 0 else 'left'}) +-{lim[k]:g} N m"
                        if sign > 0
                        else None,
                    )
    scale_to_data(ax[2], [tau])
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


def metrics_label(name: str, res) -> str:
    """A legend entry with a run's metrics: avg and max path error [mm], torque total
    variation [N m]."""
    m = {k: float(np.asarray(v)) for k, v in res.metrics.items()}
    return (
        f"{name}: avg {m['avg_path_err_mm']:.3g} mm, max {m['max_path_err_mm']:.3g} mm, "
        f"TV {m['torque_tv']:.3g} N m"
    )


def plot_compare(runs: dict, title: str = "", *, tau_max=None):
    """Several unbatched runs with their trajectories (e.g. ``{"default": res_a, "tuned":
    res_b}`` on the same path and scenario) on one set of axes per quantity: the tracked
    path against the reference, the path error and the wheel torques (right solid, left
    dashed) against time, each run's metrics in its legend entry (``metrics_label``);
    torque-limit lines when ``tau_max`` is finite. Returns a Figure."""
    from matplotlib.figure import Figure

    if not runs:
        raise ValueError("plot_compare needs at least one run")
    for name, res in runs.items():
        if res.q is None or np.ndim(res.q) != 2:
            raise ValueError(
                f"plot_compare: run {name!r} is not one unbatched run with its "
                "trajectory (save=True)"
            )
    fig = Figure(figsize=(16.0, 4.8))
    ax = fig.subplots(1, 3)
    first = next(iter(runs.values()))
    qr = np.asarray(first.ref.q)
    ax[0].plot(qr[:, 0], qr[:, 1], "k--", lw=1, label="reference")
    for i, (name, res) in enumerate(runs.items()):
        c = f"C{i}"
        q, t, tau = np.asarray(res.q), np.asarray(res.t), np.asarray(res.tau)
        err = np.hypot(*(q - np.asarray(res.ref.q))[:, :2].T) * 1e3
        lab = metrics_label(name, res)
        ax[0].plot(q[:, 0], q[:, 1], c, label=lab)
        ax[1].plot(t, err, c, label=lab)
        ax[2].step(t[:-1], tau[:, 0], c, where="post", label=f"{name}: right wheel")
        ax[2].step(t[:-1], tau[:, 1], c, ls="--", where="post", label=f"{name}: left wheel")
    if tau_max is not None:
        lim = np.broadcast_to(np.asarray(tau_max, dtype=float), (2,))
        if np.all(np.isfinite(lim)):
            for sign in (1, -1):
                ax[2].axhline(
                    sign * lim.max(),
                    color="r",
                    ls=":",
                    lw=1,
                    label=f"torque limit +-{lim.max():g} N m" if sign > 0 else None,
                )
    scale_to_data(ax[2], [np.asarray(r.tau) for r in runs.values()])
    ax[0].set(xlabel="x [m]", ylabel="y [m]", title="tracked path")
    ax[0].set_aspect("equal", adjustable="datalim")
    ax[1].set(xlabel="time [s]", ylabel="path error [mm]", title="path error")
    ax[2].set(xlabel="time [s]", ylabel="wheel torque [N m]", title="wheel torques")
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig
