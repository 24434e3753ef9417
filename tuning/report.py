"""Outputs of a tuning run: gains.json, report.json, history.csv, test_metrics.npz, PNGs,
the printed table, and ``load_run`` to read a run directory back.

Figures are built with matplotlib's object API (``matplotlib.figure.Figure``): library
code never switches the caller's backend.
"""

from __future__ import annotations

import contextlib
import math
import os
import time
from typing import NamedTuple

import numpy as np

from wmr_jax import Gains
from wmr_jax._files import read_checked_json
from wmr_jax._util import clean_float, clean_floats
from wmr_jax.simulation.summary import improvement, summarize

from .store.files import (
    load_npz,
    save_figure,
    save_npz,
    write_json,
)
from .store.runfiles import (
    check_run_gains,
    environment,
    gains_record,
    read_history,
    write_history,
)
from .store.timing import line as timing_line
from .studies.stress import plot as _stress_plot
from .tuners.edge import budget_line
from .tuners.harness import HISTORY_COLUMNS
from .tuners.precompile import background

TABLE_ROWS = (
    ("avg path error [mm]", "avg_path_err_mm"),
    ("max path error [mm]", "max_path_err_mm"),
    ("rms path error [mm]", "rms_path_err_mm"),
    ("torque TV [N m]", "torque_tv"),
    ("control energy", "control_energy"),
)


class TuneResult(NamedTuple):
    """What ``tune`` returns (and ``load_run`` reads back).

    Attributes:
        gains: the tuned gains (the best held-out iterate).
        history: one row per step, columns ``tuners.harness.HISTORY_COLUMNS``.
        report: what report.json holds.
        default_gains: the starting gains.
        test_default: the starting gains' per-scenario test metrics (numpy (S,)) and
            "status".
        test_tuned: the same for the tuned gains.
        out: the run directory (None when nothing was written).
    """

    gains: Gains
    history: np.ndarray
    report: dict
    default_gains: Gains
    test_default: dict
    test_tuned: dict
    out: str | None = None

    @property
    def table(self) -> str:
        """The before/after table of the report, as ``wmr tune`` prints it."""
        return table(self.report)


def robot_dict(p) -> dict:
    """A RobotParams as {field: float} (float32 fields as the decimals they were given)."""
    return p.to_dict()


def describe_problem(problem) -> dict:
    """The configuration a problem was built from (JSON-able)."""
    return {
        "path": problem.path_name,
        "spec": dict(problem.spec._asdict(), controller=problem.spec.controller_name),
        "t_final": problem.t_final,
        "size_m": problem.size_m,
        "div_bound_m": clean_float(problem.div_bound),  # float32: the decimal given
        "metrics_from_s": clean_float(problem.metrics_from),
        "nominal": robot_dict(problem.nominal),
        "dtype": str(problem.q0.dtype),
    }


def gains_dict(g: Gains) -> dict:
    return {k: clean_floats(np.asarray(getattr(g, k))) for k in g._fields}


def stress_line(rep: dict) -> str:
    """The stress report in one line: the tuned gains' worst point and delay margin."""
    w, m = rep["worst"], rep.get("delay_margin", {}).get("tuned")
    fac = "undefined" if w["factor"] is None else f"{w['factor']:.1f}x"
    return (
        f"worst stress for the tuned gains: {w['name']} ({fac} better than default, "
        f"{w['diverged']} diverged, torque TV {ratio_text(w['tv_ratio'])} "
        f"the default's); delay margin "
        f"{'>= ' if m and m['at_least'] else ''}{1000 * m['delay_margin_s']:.0f} ms"
    )


def tune_report(
    config,
    problem,
    scenarios,
    *,
    method,
    steps,
    rr,
    default,
    tuned,
    heldout_loss_default,
    stress,
    t_start,
) -> dict:
    """What report.json holds. ``rr``: the harness's RunResult; ``default``, ``tuned``:
    (gains, test metrics with 'status'); ``stress``: the stress report or None."""
    (g0, tb), (g1, ta) = default, tuned
    c = rr.counters
    return {
        "schema": 1,
        "config": config,
        "controller": problem.spec.controller_name,
        "path": problem.path_name,
        "td": problem.spec.td,
        "t_final": problem.t_final,
        "method": method,
        "seed": scenarios.seed,
        "dtype": str(problem.q0.dtype),
        "n_train": scenarios.n_train,
        "n_heldout": scenarios.n_heldout,
        "n_test": scenarios.test_size,
        "steps": steps,
        "steps_done": int(rr.history.shape[0]),
        "stop_reason": rr.stop_reason,
        "test_default": summarize(tb, tb["status"]),
        "test_tuned": summarize(ta, ta["status"]),
        "improvement": improvement((tb, tb["status"]), (ta, ta["status"])),
        "heldout_loss_default": heldout_loss_default,
        "heldout_loss_tuned": rr.best_heldout,
        "wall_clock_s": rr.elapsed_s,
        "total_s": time.perf_counter() - t_start,
        "simulations": int(c["sims"]),
        "gradient_evaluations": int(c["grads"]),
        "heldout_evaluations": int(c["heldout_evals"]),
        "heldout_simulations": int(c["heldout_evals"]) * scenarios.n_heldout,
        "nonfinite_steps": int(c["nonfinite"]),
        "gains_default": gains_dict(g0),
        "gains_tuned": gains_dict(g1),
        "stress": stress,
        "environment": environment(),
        "note": "test_* summarise the test scenarios (never used in tuning), hard saturation; "
        "diverged scenarios are excluded from the statistics and counted",
    }


def ratio_text(r) -> str:
    return "n/a x" if r is None else f"{r:.1f}x"


def _num(v) -> str:
    return "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.3f}"


def table(report: dict) -> str:
    """The before/after table on the test scenarios (hard saturation)."""
    b, a = report["test_default"], report["test_tuned"]
    w = (report.get("stress") or {}).get("worst")
    lines = [
        f"{report['controller']} on {report['path']}, {report['n_test']} test scenarios "
        f"(unseen in tuning), hard sat, method {report['method']}",
        f"{'mean over finished':24s}{'default':>12s}{'tuned':>12s}{'ratio':>9s}"
        + (f"{'tuned, worst stress':>21s}" if w else ""),
    ]
    for lab, k in TABLE_ROWS:
        u, v = b[k]["mean"], a[k]["mean"]
        r = "n/a" if u is None or v is None or v <= 0 else f"{u / v:.2f}"
        ws = f"{_num(w['summary'][k]['mean']):>21s}" if w and k in w["summary"] else ""
        lines.append(f"{lab:24s}{_num(u):>12s}{_num(v):>12s}{r:>9s}{ws}")
    lines.append(
        f"{'diverged scenarios':24s}{b['diverged']:12d}{a['diverged']:12d}{'':9s}"
        + (f"{w['diverged']:21d}" if w else "")
    )
    for lab, k in (("  of which tipped over", "tipped"), ("  of which lost traction", "traction")):
        if b.get(k) or a.get(k) or (w and w.get(k)):
            ws = f"{w.get(k, 0):21d}" if w else ""
            lines.append(f"{lab:24s}{b.get(k, 0):12d}{a.get(k, 0):12d}{'':9s}{ws}")
    imp = report["improvement"]
    fac = "undefined" if imp["factor"] is None else f"{imp['factor']:.2f}x"
    ci = imp.get("factor_ci95")
    fac += "" if ci is None else f" (95 % paired bootstrap interval {ci[0]:.2f}-{ci[1]:.2f})"
    lines.append(
        f"improvement (avg path error, on the {imp['n_both']} of {imp['n']} scenarios "
        f"where both finished): {fac}"
    )
    if report.get("stress"):
        lines.append(report["stress"]["line"])
    lines.append(
        f"wall-clock {report['wall_clock_s']:.1f} s, {report['simulations']} training "
        f"rollouts, {report['steps_done']} steps, stop: {report['stop_reason']}"
    )
    lines.append(budget_line(report.get("budget"), report.get("edge")))
    if report.get("time_budget"):
        lines.append(timing_line(report["time_budget"]))
    return "\n".join(ln for ln in lines if ln)


def _figure(**kw):
    from matplotlib.figure import Figure

    return Figure(**kw)


def plot_losses(path: str, history: np.ndarray, title: str = "", train_sat: str = "hard") -> None:
    h = np.asarray(history)
    fig = _figure(figsize=(6.4, 4.0), layout="tight")
    ax = fig.add_subplot()
    ax.plot(h[:, 0], h[:, 1], label=f"train ({train_sat} sat)")
    m = np.isfinite(h[:, 2])
    ax.plot(h[m, 0], h[m, 2], "o-", ms=3, label="held-out (hard sat)")
    ax.set_yscale("log")
    ax.set(xlabel="tuning step [-]", ylabel="objective [mm]", title=title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    save_figure(fig, path, dpi=110)


def plot_before_after(path: str, before: dict, after: dict, title: str = "") -> None:
    fig = _figure(figsize=(10, 4.0), layout="tight")
    axs = fig.subplots(1, 2)
    order = np.argsort(np.asarray(before["avg_path_err_mm"]))
    x = np.arange(order.size)
    for ax, key in zip(axs, ("avg_path_err_mm", "max_path_err_mm"), strict=False):
        for d, dx, name in ((before, -0.2, "default gains"), (after, 0.2, "tuned gains")):
            v = np.asarray(d[key], float)[order]
            div = np.asarray(d["status"])[order] != 0
            ok = v[~div]
            lab = name + (f": mean {ok.mean():.3g} mm, max {ok.max():.3g} mm" if ok.size else "")
            ax.bar(x[~div] + dx, ok, 0.4, label=lab)
            if div.any():
                ax.plot(
                    x[div] + dx,
                    np.full(div.sum(), np.nanmax(v[~div]) if (~div).any() else 1.0),
                    "rx",
                    label=f"{name}: diverged",
                )
        ax.set_yscale("log")
        ax.set(
            xlabel="test scenario, sorted by default error [-]",
            ylabel=f"{key[:3]} path error [mm]",
        )
        ax.grid(True, which="both", axis="y", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    save_figure(fig, path, dpi=110)


def _basic_plots(out, history, before, after, title, train_sat, fmt) -> dict:
    files = {
        "loss_plot": os.path.join(out, f"loss.{fmt}"),
        "path_error_plot": os.path.join(out, f"path_error.{fmt}"),
    }
    h = np.asarray(history)[:, : len(HISTORY_COLUMNS)]
    plot_losses(files["loss_plot"], h, title, train_sat)
    plot_before_after(files["path_error_plot"], before, after, title)
    return files


def _tracking_plots(out, tracks, fmt) -> dict:
    """The tracking figures of ``tracks`` (see ``write_all``): one per set of gains, and
    every set on one axis."""
    from wmr_jax.io.plots import plot_compare, plot_run

    runs, tau_max = tracks
    files = {}
    for name, (res, g) in runs.items():
        files[f"tracking_{name}"] = os.path.join(out, f"tracking_{name}.{fmt}")
        fig = plot_run(res, title=f"{name} gains, test scenario 0", tau_max=tau_max, gains=g)
        save_figure(fig, files[f"tracking_{name}"], dpi=90)
    files["tracking_compare"] = os.path.join(out, f"tracking_compare.{fmt}")
    title = f"{' and '.join(runs)} gains on one axis, test scenario 0"
    fig = plot_compare({n: r for n, (r, _) in runs.items()}, title, tau_max=tau_max)
    save_figure(fig, files["tracking_compare"], dpi=90)
    return files


def early_plots(out, history, before, after, title, train_sat, fmt="png", tracks=None):
    """Draw the loss and path-error figures, and the tracking figures of ``tracks`` (as
    ``write_all``'s), in a background thread (while the caller computes the stress
    report: JAX releases the GIL as it runs); returns a function that waits for them and
    returns their paths, or raises what the thread raised. Figures are
    ``matplotlib.figure.Figure`` objects of their own (no pyplot state is shared)."""

    def work():
        files = _basic_plots(out, history, before, after, title, train_sat, fmt)
        return files if tracks is None else dict(files, **_tracking_plots(out, tracks, fmt))

    return background(work, "wmr-plots")


def write_all(
    out: str,
    result,
    plots: bool = True,
    tracks=None,
    fmt: str = "png",
    early=None,
    record: dict | None = None,
    timer=None,
    budget=None,
) -> list:
    """Every file of a tuning run; returns the paths written. ``tracks``: ({name: (one
    unbatched SimResult with its trajectory, gains)}, tau_max) for the tracking figures;
    ``early``: the joiner of ``early_plots`` when the loss and path-error figures (and
    the tracking figures of its ``tracks``: pass None here then) are being drawn
    already; ``record``: further fields of gains.json; ``timer``: a ``store.timing.Budget``
    (phases "writing" and "figures"); ``budget()``: called before report.json is written
    (the report's time budget)."""
    rep = result.report
    phase = timer.phase if timer is not None else lambda _name: contextlib.nullcontext()
    names = tuple(rep["config"]["search"]["names"])
    files = {
        "gains": "gains.json",
        "history": "history.csv",
        "report": "report.json",
        "test_metrics": "test_metrics.npz",
    }
    files = {k: os.path.join(out, v) for k, v in files.items()}
    with phase("writing"):
        write_json(files["gains"], gains_record(rep, result.gains, record))
        write_history(files["history"], result.history, HISTORY_COLUMNS, names)
        save_npz(
            files["test_metrics"],
            {
                **{f"default_{k}": v for k, v in result.test_default.items()},
                **{f"tuned_{k}": v for k, v in result.test_tuned.items()},
            },
        )
        if rep.get("stress"):
            files["stress"] = os.path.join(out, "stress.json")
            write_json(files["stress"], rep["stress"])
    with phase("figures"):
        _figures(out, result, files, plots, tracks, fmt, early)
    if budget is not None:
        budget()
    write_json(files["report"], dict(rep, files={k: os.path.basename(v) for k, v in files.items()}))
    return list(files.values())


def _figures(out, result, files, plots, tracks, fmt, early) -> None:
    """The run's figures (added to ``files``): stress, loss and path error, tracking."""
    rep = result.report
    if plots and rep.get("stress"):
        files["stress_plot"] = os.path.join(out, f"stress.{fmt}")
        save_figure(_stress_plot(rep["stress"]), files["stress_plot"], dpi=100)
    if plots and early is not None:
        files.update(early())
    elif plots:
        t = f"{rep['controller']} on {rep['path']}, {rep['method']}"
        sat = rep["config"]["problem"]["spec"]["sat"]
        before, after = result.test_default, result.test_tuned
        files.update(_basic_plots(out, result.history, before, after, t, sat, fmt))
    if plots and tracks is not None:  # not drawn already (early_plots)
        files.update(_tracking_plots(out, tracks, fmt))


def load_run(out: str):
    """The ``TuneResult`` of a finished run directory; a missing, partial or foreign file
    is a ValueError naming it."""
    import wmr_jax

    path = os.path.join(out, "report.json")
    rep = read_checked_json(path, "report file")
    if not isinstance(rep, dict) or rep.get("schema") != 1:
        raise ValueError(f"{out!r}: report.json is not a wmr-jax tuning report (schema 1)")
    try:
        gains, meta = wmr_jax.io.load_gains_file(os.path.join(out, "gains.json"), checked=True)
        check_run_gains(out, rep, gains, meta)
        default = wmr_jax.gains(**rep["gains_default"])
    except KeyError as e:
        raise ValueError(f"report file {path!r} has no {e.args[0]!r} (a partial report)") from None
    hist = read_history(os.path.join(out, "history.csv"), HISTORY_COLUMNS)
    tm = load_npz(os.path.join(out, "test_metrics.npz"), "test metrics file")
    tb = {k[len("default_") :]: v for k, v in tm.items() if k.startswith("default_")}
    ta = {k[len("tuned_") :]: v for k, v in tm.items() if k.startswith("tuned_")}
    return TuneResult(gains, hist, rep, default, tb, ta, out)
