"""Every figure the tool writes, drawn on tiny made-up data (no simulation: Agg, a few
points), passes the figure rule of tests/figure_audit.py: x and y labels with a unit in
brackets, a legend where an axes has more than one labelled artist. The figures:
wmr_jax.io.plots (simulate --plot, tune's run and comparison figures), tune's losses and
before/after (tuning/report.py), stress.png, check_tdc.png, montecarlo's three, pareto.png
and wmr reproduce's (slow tier: their scenarios' payloads go through jax). The MuJoCo
check writes no figure of its own."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

import wmr_jax as W
from tests.figure_audit import problems

T = np.linspace(0.0, 2.0, 11)


def _traj(offset=0.0):
    q = np.zeros((T.size, 5))
    q[:, 0], q[:, 1], q[:, 2] = np.cos(T) + offset, np.sin(T), T
    q[:, 3], q[:, 4] = 3 * T, 3.2 * T
    return q


def _run(offset=0.0):
    q, qr = _traj(offset), _traj()
    tau = np.stack([np.sin(T[:-1]), 0.5 * np.cos(T[:-1])], 1)
    metrics = {"avg_path_err_mm": 1.0 + offset, "max_path_err_mm": 2.0, "torque_tv": 3.0}
    ref = SimpleNamespace(q=qr, qd=np.gradient(qr, T, axis=0))
    return SimpleNamespace(
        q=q, t=T, tau=tau, qdot=np.gradient(q, T, axis=0), ref=ref, metrics=metrics
    )


def _capture(monkeypatch, module) -> list:
    """Figures that ``module``'s save_figure would write, kept instead."""
    seen = []
    monkeypatch.setattr(module, "save_figure", lambda fig, path, **kw: seen.append((fig, path)))
    return seen


def _assert_passes(figs) -> None:
    bad = [p for fig, name in figs for p in problems(fig, str(name))]
    assert not bad, "\n".join(bad)


def test_the_audit_can_fail():
    from matplotlib.figure import Figure

    fig = Figure()
    ax = fig.add_subplot()
    ax.plot([0, 1], [0, 1], label="a")
    ax.plot([0, 1], [1, 0], label="b")
    ax.set(xlabel="time", ylabel="error [mm]")
    found = problems(fig)
    assert len(found) == 2 and "x label 'time'" in found[0] and "no legend" in found[1]


def test_run_and_compare_figures():
    from wmr_jax.io.plots import plot_compare, plot_run

    figs = [
        (plot_run(_run(0.01), "run", tau_max=2.0, gains=W.gains()), "plot_run"),
        (plot_compare({"a": _run(0.01), "b": _run(0.02)}, tau_max=2.0), "plot_compare"),
    ]
    _assert_passes(figs)


def test_tune_report_figures(monkeypatch, tmp_path):
    from tuning import report

    seen = _capture(monkeypatch, report)
    h = np.array([[0, 3.0, 2.5], [1, 2.0, np.nan], [2, 1.5, 1.2]])
    report.plot_losses(str(tmp_path / "loss.png"), h, "t")
    before = {"avg_path_err_mm": np.array([2.0, 3.0, 4.0]), "status": np.array([0, 0, 1])}
    before["max_path_err_mm"] = 2 * before["avg_path_err_mm"]
    after = {k: v / 2 if k != "status" else v for k, v in before.items()}
    report.plot_before_after(str(tmp_path / "ba.png"), before, after, "t")
    assert len(seen) == 2
    _assert_passes(seen)


def test_stress_figure():
    from tests.test_figures import _stress_report
    from tuning.studies import stress_plot

    rep = _stress_report({"delay 50 ms": 0.7}, {"lag 50 ms": 2})
    _assert_passes([(stress_plot.plot(rep), "stress")])


def test_check_tdc_figure():
    from tuning.studies import tdc_report

    n = T.size
    run = {
        "t": T,
        "c27": {"full_norm": np.full(n, 0.5), "reduced_norm": np.full(n, 0.4)},
        "mask": np.ones(n - 2, bool),
        "err": np.full((n - 2, 5), 0.1),
    }
    rep = {
        "_runs": [run, run],
        "condition_36": {"psi": [1.0] * 5},
        "gamma": 0.2,
        "delta": {"worst_scenario": [0, 1, 0, 1, None], "per_coordinate": [0.1] * 5},
        "coords": ["x", "y", "phi", "theta_r", "theta_l"],
        "controller": "smctd",
        "path": "circle",
        "payload": "paper",
        "nominal_mass_kg": 35.0,
        "holds": True,
    }
    _assert_passes([(tdc_report.plot(rep), "check_tdc")])


def test_montecarlo_figures(monkeypatch, tmp_path):
    from tuning.studies import mc_outputs as M

    seen = _capture(monkeypatch, M)
    rng = np.random.default_rng(0)
    n = 12
    res = {
        "avg_path_err_mm": rng.uniform(1, 3, n),
        "max_path_err_mm": rng.uniform(3, 6, n),
        "status": np.zeros(n, int),
        "index": np.arange(n),
        "param_payload_mass": rng.uniform(0, 10, n),
        "param_payload_px": rng.uniform(-0.1, 0.1, n),
        "param_payload_py": rng.uniform(-0.1, 0.1, n),
    }
    prob = SimpleNamespace(problem=None, gains=None, ref=SimpleNamespace(q=_traj()))
    fake = SimpleNamespace(q=np.stack([_traj(0.01), _traj(0.02)]))
    monkeypatch.setattr(M, "_programs", lambda: (None, lambda p, g, b: fake))
    monkeypatch.setattr(M, "redraw", lambda prob, res, pos: None)
    M.write_plots(str(tmp_path), res, prob, 2)
    assert {str(p).rsplit("/", 1)[1] for _, p in seen} == {
        "errors.png",
        "error_vs_payload.png",
        "worst_paths.png",
        "status.png",
    }
    _assert_passes(seen)


def test_pareto_figure(monkeypatch, tmp_path):
    from tuning.tuners import pareto

    seen = _capture(monkeypatch, pareto)
    point = {
        "weight": 0.1,
        "heldout_avg_path_err_mm": 2.0,
        "heldout_tv_ratio": 1.0,
        "test_avg_path_err_mm": 2.0,
        "test_torque_tv": 5.0,
        "test_diverged": 0,
    }
    rep = {
        "points": [point, dict(point, test_torque_tv=3.0, test_avg_path_err_mm=3.0)],
        "chosen": 0,
        "default_test_torque_tv": 4.0,
        "default_test_avg_path_err_mm": 4.0,
    }
    pareto.write(str(tmp_path), rep)
    _assert_passes(seen)


def _reproduce_runs():
    """The ``runs`` the reproduce figures draw: references, trajectories, scenarios and
    metrics of both paths (made up, the scenarios built as ``runs.scenarios`` builds them)."""
    from tuning.reproduce import runs as RR
    from tuning.reproduce.config import PATHS, STUDIES, Config

    cfg = Config(n_seeds=2)
    ctrl = ("smc", "smc_bound", "smctd", "smc_tuned", "smctd_tuned")
    seeds = {"avg_x_err_mm": [1.0, 2.0], "avg_path_err_mm": [1.5, 2.5]}
    metrics = {s: {c: {"avg_path_err_mm": 2.0, "seeds": seeds} for c in ctrl} for s in STUDIES}
    qr = _traj()
    traj = {s: {c: {"q": _traj(0.01 * (i + 1))} for i, c in enumerate(ctrl)} for s in STUDIES}
    run = {
        "ref": {"t": T, "q": qr, "qd": np.gradient(qr, T, axis=0)},
        "traj": traj,
        "scenarios": RR.scenarios(cfg, float(T[-1])),
        "metrics": metrics,
    }
    return {p: run for p in PATHS}


@pytest.mark.slow  # the scenarios' payload series go through jax (a few compiles)
def test_reproduce_figures():
    from tuning.reproduce import figures as F

    seen = []
    runs = _reproduce_runs()
    for draw in F.PAPER_FIGURES + (F.fig_tuned,):
        draw(runs, "", lambda fig, name: seen.append((fig, name)))
    assert len(seen) == 17
    _assert_passes(seen)
