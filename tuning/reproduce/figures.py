"""Figures analogous to the paper's Figs. 2-8 and 10-15, drawn from the saved runs
(matplotlib's object API: no pyplot, no global backend). One function per figure; each
takes ``(runs, lit, save)`` with ``save(fig, name)`` writing the PNG."""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import numpy as np
from matplotlib.figure import Figure

from wmr_jax.model import payload as P

from ..store.files import save_figure
from .config import CONTROLLERS, PATHS, STUDIES, Config

STYLE = {
    "smc": dict(color="tab:red", lw=1.2, label="SMC (G = psi)"),
    "smc_bound": dict(color="tab:orange", lw=1.2, ls="--", label="SMC (G from (23))"),
    "smctd": dict(color="tab:blue", lw=1.4, label="SMC-TD"),
    "smc_tuned": dict(color="tab:purple", lw=1.2, ls="-.", label="SMC, tuned"),
    "smctd_tuned": dict(color="tab:green", lw=1.4, ls=":", label="SMC-TD, tuned"),
}
KEYS = list(CONTROLLERS)  # the paper-setting comparison; tuned runs get their own figure
ERROR_LABEL = {"x": "|x_c error| [mm]", "y": "|y_c error| [mm]", "path": "path error [mm]"}


# -------------------------------------------------------------------------------- helpers
def _save(fig, out_dir, name, dpi, written):
    save_figure(fig, os.path.join(out_dir, name), dpi=dpi)
    written.append(name)


def _figure(figsize, *grid, **kw):
    """A new figure and its axes (``Figure.subplots``)."""
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(*grid, **kw)


def _finish_xy(fig, ax, title):
    """Labels, equal aspect, legend and grid of an x-y path plot."""
    ax.set_xlabel("x_c [m]")
    ax.set_ylabel("y_c [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8, loc="best")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()


def _heading_arrows(ax, q, every):
    idx = np.arange(0, q.shape[0], every)
    ax.quiver(
        q[idx, 0],
        q[idx, 1],
        np.cos(q[idx, 2]),
        np.sin(q[idx, 2]),
        angles="xy",
        scale_units="inches",
        scale=2.2,
        width=0.005,
        color="0.4",
        label="desired heading",
    )


def _payload_series(scenario, t):
    return np.asarray(jax.vmap(lambda s: P.total_mass(scenario.payload, s))(jnp.asarray(t)))


def _slip_spans(scenario):
    s = scenario.slip
    t0, dur = np.asarray(s.t0), np.asarray(s.dur)
    k = np.asarray(s.kappa_r) + np.asarray(s.kappa_l)
    return [(a, a + d) for a, d, kk in zip(t0, dur, k, strict=False) if kk > 0]


def _error_plot(ax, t, series, ylabel, log_if=20.0):
    peaks = []
    for key, e in series.items():
        ax.plot(t, e, **STYLE[key])
        peaks.append(max(float(np.max(e)), 1e-6))
    if max(peaks) / min(peaks) > log_if:
        ax.set_yscale("log")
        low = min(float(np.percentile(e[1:], 5)) for e in series.values()) / 2
        ax.set_ylim(bottom=max(1e-3, low))
        ylabel += " (log scale)"
    ax.set_xlabel("time t [s]")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)


def _errors(run, study, what):
    """|x error|, |y error| or the path error [mm] of each controller over time."""
    qr = run["ref"]["q"]
    out = {}
    for k in KEYS:
        e = (run["traj"][study][k]["q"] - qr)[:, :2] * 1e3
        out[k] = {"x": np.abs(e[:, 0]), "y": np.abs(e[:, 1]), "path": np.hypot(e[:, 0], e[:, 1])}[
            what
        ]
    return out


# -------------------------------------------------------------------------------- figures
def fig_payload_simulation(runs, lit, save):
    """Fig. 2: the |sin| payload of the simulation study."""
    C, tC, tL = runs["circle"], runs["circle"]["ref"]["t"], runs["lawnmower"]["ref"]["t"]
    fig, ax = _figure((6, 3.2))
    tt = np.linspace(0.0, max(tC[-1], tL[-1]), 1000)
    ax.plot(tt, 35.0 + _payload_series(C["scenarios"][0], tt), color="k")
    ax.axhline(35.0, color="0.5", ls=":", label="nominal 35 kg")
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("robot mass m [kg]")
    ax.set_title("Fig. 2 analogue: |sin| payload variation (simulation)")
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    save(fig, "fig02_payload_simulation.png")


def fig_desired_paths(runs, lit, save):
    """Figs. 3 and 6: the desired paths, with desired heading arrows."""
    for path, name, title, every in (
        ("circle", "fig03_circle_desired.png", "Fig. 3 analogue: desired circle", 20),
        (
            "lawnmower",
            "fig06_lawnmower_desired.png",
            "Fig. 6 analogue: desired lawn mower path",
            25,
        ),
    ):
        q = runs[path]["ref"]["q"]
        fig, ax = _figure((5.2, 4.6))
        ax.plot(q[:, 0], q[:, 1], "k-", label="desired path of (x_c, y_c)")
        ax.plot(q[0, 0], q[0, 1], "go", label="start")
        _heading_arrows(ax, q, every)
        _finish_xy(fig, ax, title + lit)
        save(fig, name)


def fig_wheel_velocities(runs, lit, save):
    """Fig. 7: the desired wheel velocities of the lawn mower path."""
    tL, qd = runs["lawnmower"]["ref"]["t"], runs["lawnmower"]["ref"]["qd"]
    fig, ax = _figure((6, 3.2))
    ax.plot(tL, qd[:, 3], label="right wheel, d theta_R / dt")
    ax.plot(tL, qd[:, 4], "--", label="left wheel, d theta_L / dt")
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("wheel velocity [rad/s]")
    ax.set_title("Fig. 7 analogue: desired wheel velocities (Fourier square waves)", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    save(fig, "fig07_wheel_velocities.png")


# (study, path, error, file, title) of Figs. 4, 5, 8 (simulation) and 12, 13, 15 (experiment)
ERROR_FIGURES = (
    (
        "simulation",
        "circle",
        "x",
        "fig04_circle_x_error.png",
        "Fig. 4 analogue: |x_c error|, circle, simulation",
    ),
    (
        "simulation",
        "circle",
        "y",
        "fig05_circle_y_error.png",
        "Fig. 5 analogue: |y_c error|, circle, simulation",
    ),
    (
        "simulation",
        "lawnmower",
        "path",
        "fig08_lawnmower_path_error.png",
        "Fig. 8 analogue: path error, lawn mower, simulation",
    ),
    (
        "experiment",
        "circle",
        "x",
        "fig12_experiment_circle_x_error.png",
        "Fig. 12 analogue: |x_c error|, circle, experiment",
    ),
    (
        "experiment",
        "circle",
        "y",
        "fig13_experiment_circle_y_error.png",
        "Fig. 13 analogue: |y_c error|, circle, experiment",
    ),
    (
        "experiment",
        "lawnmower",
        "path",
        "fig15_experiment_lawnmower_path_error.png",
        "Fig. 15 analogue: path error, lawn mower, experiment",
    ),
)


def fig_errors(runs, lit, save):
    """Figs. 4, 5, 8, 12, 13, 15: tracking errors over time (grey: slip events)."""
    for study, path, what, name, title in ERROR_FIGURES:
        run = runs[path]
        fig, ax = _figure((6.4, 3.4))
        _error_plot(ax, run["ref"]["t"], _errors(run, study, what), ERROR_LABEL[what])
        if study == "experiment":
            for a, b in _slip_spans(run["scenarios"][1]):
                ax.axvspan(a, b, color="0.85", zorder=0)
        ax.set_title(title + lit, fontsize=10)
        fig.tight_layout()
        save(fig, name)


def fig_experiment_payload(runs, lit, save):
    """Fig. 10: the experiment's payload (seed 0) and slip events, both paths."""
    fig, axs = _figure((6.4, 4.6), 2, 1, sharex=False)
    for ax, path, pname in (
        (axs[0], "circle", "circle run"),
        (axs[1], "lawnmower", "lawn mower run"),
    ):
        run = runs[path]
        tt = np.linspace(0.0, run["ref"]["t"][-1], 2000)
        ax.plot(
            tt,
            _payload_series(run["scenarios"][1], tt),
            color="k",
            label="payload (6 kg LRF + 3 kg steps)",
        )
        for i, (a, b) in enumerate(_slip_spans(run["scenarios"][1])):
            ax.axvspan(
                a, b, color="tab:red", alpha=0.25, label="wheel slip event" if i == 0 else None
            )
        ax.set_xlabel("time t [s]")
        ax.set_ylabel("payload [kg]")
        ax.set_title(f"Fig. 10 analogue: payload variation, experiment ({pname})", fontsize=10)
        ax.legend(fontsize=7, loc="upper left")
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    save(fig, "fig10_experiment_payload.png")


def fig_tracking(runs, lit, save):
    """Figs. 11 and 14: x-y tracking in the experiment; the same for the simulation."""
    for study, path, name, title in (
        (
            "experiment",
            "circle",
            "fig11_experiment_circle_tracking.png",
            "Fig. 11 analogue: circle tracking, experiment",
        ),
        (
            "experiment",
            "lawnmower",
            "fig14_experiment_lawnmower_tracking.png",
            "Fig. 14 analogue: lawn mower tracking, experiment",
        ),
        ("simulation", "circle", "sim_circle_tracking.png", "Circle tracking, simulation"),
        (
            "simulation",
            "lawnmower",
            "sim_lawnmower_tracking.png",
            "Lawn mower tracking, simulation",
        ),
    ):
        run = runs[path]
        fig, ax = _figure((5.6, 4.8))
        qr = run["ref"]["q"]
        ax.plot(qr[:, 0], qr[:, 1], "k:", lw=2, label="desired")
        for k in KEYS:
            q = run["traj"][study][k]["q"]
            ax.plot(q[:, 0], q[:, 1], **STYLE[k])
        _finish_xy(fig, ax, title + lit)
        save(fig, name)


def _bars(ax, x, values, ctrl, hatch=False):
    """Grouped bars, one per controller in ``ctrl`` at each x (log scale)."""
    width = 0.8 / len(ctrl)
    for j, c in enumerate(ctrl):
        ax.bar(
            x + (j - (len(ctrl) - 1) / 2) * width,
            values(c),
            width,
            color=STYLE[c]["color"],
            label=STYLE[c]["label"],
            hatch="//" if hatch and "tuned" in c else None,
        )
    ax.set_yscale("log")
    ax.set_xticks(x)
    ax.grid(True, alpha=0.3, axis="y")


def fig_seed_spread(runs, lit, save):
    """The experiment analogue's average error per seed."""
    fig, axs = _figure((8, 3.4), 1, 2)
    for ax, pname, k in (
        (axs[0], "circle", "avg_x_err_mm"),
        (axs[1], "lawnmower", "avg_path_err_mm"),
    ):
        M = runs[pname]["metrics"]["experiment"]
        n = len(M["smctd"]["seeds"][k])
        _bars(ax, np.arange(n), lambda c, M=M, k=k: M[c]["seeds"][k], KEYS)
        ax.set_xlabel("experiment-analogue seed [-]")
        ax.set_ylabel(
            {"avg_x_err_mm": "avg |x_c error| [mm]", "avg_path_err_mm": "avg path error [mm]"}[k]
        )
        ax.set_title(pname + lit, fontsize=10)
        ax.legend(fontsize=7)
    fig.tight_layout()
    save(fig, "experiment_seeds.png")


def fig_tuned(runs, lit, save):
    """Average error, paper settings vs both controllers tuned, per path and study."""
    fig, axs = _figure((8.4, 3.6), 1, 2)
    ctrl = ("smc", "smc_bound", "smctd", "smc_tuned", "smctd_tuned")
    for ax, study in zip(axs, STUDIES, strict=False):

        def vals(c, study=study):
            return [runs[p]["metrics"][study][c]["avg_path_err_mm"] for p in PATHS]

        _bars(ax, np.arange(len(PATHS)), vals, ctrl, hatch=True)
        ax.set_xticklabels(PATHS)
        ax.set_xlabel("reference path [-]")
        ax.set_ylabel("avg path error [mm]")
        ax.set_title(f"{study}{lit}", fontsize=10)
        ax.legend(fontsize=7)
    fig.suptitle("Paper settings vs both controllers tuned with the same tuner", fontsize=10)
    fig.tight_layout()
    save(fig, "tuned_comparison.png")


PAPER_FIGURES = (
    fig_payload_simulation,
    fig_desired_paths,
    fig_wheel_velocities,
    fig_errors,
    fig_experiment_payload,
    fig_tracking,
    fig_seed_spread,
)


def figures(runs: dict, cfg: Config, out_dir: str) -> list[str]:
    """Every figure (PNG, labelled axes, SI units) into ``out_dir``; the file names."""
    written = []
    lit = " (paper-literal)" if cfg.literal else ""

    def save(fig, name):
        _save(fig, out_dir, name, cfg.dpi, written)

    for draw in PAPER_FIGURES:
        draw(runs, lit, save)
    if "smctd_tuned" in runs["circle"]["metrics"]["simulation"]:
        fig_tuned(runs, lit, save)
    return written
