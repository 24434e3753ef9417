"""Figures compare default and tuned gains on one set of axes with the metrics in the
legend; records print values as the user wrote them (issue 27 item 8)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import wmr_jax as W
from tuning import report
from wmr_jax.io.plots import metrics_label, plot_compare


def _runs():
    g = W.gains()
    tuned = g._replace(lam=2.0 * np.asarray(g.lam))
    kw = dict(t_final=2.0, td=0.1, sat="hard")
    return {
        "default": W.simulate("circle", "smctd", g, **kw),
        "tuned": W.simulate("circle", "smctd", tuned, **kw),
    }


@pytest.mark.slow  # two closed-loop compiles (7-18 s on the shared 2-core machine)
def test_compare_draws_both_runs_on_one_axis_with_their_metrics(tmp_path):
    runs = _runs()
    fig = plot_compare(runs, "t", tau_max=5.0)
    path_ax, err_ax, tau_ax = fig.axes
    assert len(path_ax.get_lines()) == 3  # the reference and both runs
    assert len(err_ax.get_lines()) == 2 and len(tau_ax.get_lines()) >= 4
    for ax in (path_ax, err_ax):
        texts = [t.get_text() for t in ax.get_legend().get_texts()]
        for name, res in runs.items():
            m = float(res.metrics["avg_path_err_mm"])
            assert any(t.startswith(name) and f"avg {m:.3g} mm" in t for t in texts), texts
    # the two runs differ, so the legend entries do
    assert metrics_label("a", runs["default"])[2:] != metrics_label("a", runs["tuned"])[2:]
    # the error curve is the path error of the run
    res = runs["tuned"]
    err = np.hypot(*(np.asarray(res.q) - np.asarray(res.ref.q))[:, :2].T) * 1e3
    np.testing.assert_allclose(err_ax.get_lines()[1].get_ydata(), err, rtol=1e-6)
    ys = {ln.get_ydata()[0] for ln in tau_ax.get_lines() if len(set(ln.get_ydata())) == 1}
    assert {-5.0, 5.0} <= ys
    fig.savefig(tmp_path / "c.png")
    assert (tmp_path / "c.png").stat().st_size > 1000


def test_before_after_legend_states_the_means(tmp_path, monkeypatch):
    rng = np.random.default_rng(1)
    before = {
        "avg_path_err_mm": rng.uniform(2, 4, 8),
        "max_path_err_mm": rng.uniform(5, 9, 8),
        "status": np.zeros(8, int),
    }
    after = {k: v / 3 if k != "status" else v for k, v in before.items()}
    seen = {}

    def keep(fig, path, dpi):
        seen["fig"] = fig

    monkeypatch.setattr(report, "save_figure", keep)
    report.plot_before_after(str(tmp_path / "p.png"), before, after)
    texts = [t.get_text() for t in seen["fig"].axes[0].get_legend().get_texts()]
    assert f"default gains: mean {before['avg_path_err_mm'].mean():.3g} mm" in texts[0]
    assert f"tuned gains: mean {after['avg_path_err_mm'].mean():.3g} mm" in texts[1]


def test_records_hold_the_robot_as_written_not_float32_digits():
    text = json.dumps(report.robot_dict(W.RobotParams.drishti()))
    d = json.loads(text)
    assert d["d"] == 0.1 and d["b"] == 0.414 and d["r"] == 0.096, d
    assert "0.10000000149" not in text and "0.41400000" not in text
    g = report.gains_dict(W.gains()._replace(w=np.asarray([1.0, 1.0, 0.01, 0.01, 0.01])))
    assert g["w"][2] == 0.01, g


def test_torque_panel_is_scaled_to_the_data_with_the_limit_in_the_legend():
    """A 25 N m limit over torques of about 1 N m: the axis spans the torques (10 % margin),
    not the limit; the limit lines are still drawn and named with their value."""
    from types import SimpleNamespace

    t = np.linspace(0.0, 2.0, 21)
    tau = np.stack([np.sin(t[:-1]), 0.5 * np.cos(t[:-1])], 1)
    q = np.zeros((21, 5))
    q[:, 0] = t
    metrics = {"avg_path_err_mm": 1.0, "max_path_err_mm": 2.0, "torque_tv": 3.0}
    res = SimpleNamespace(q=q, t=t, tau=tau, ref=SimpleNamespace(q=q), metrics=metrics)
    fig = plot_compare({"run": res}, tau_max=25.0)
    tau_ax = fig.axes[2]
    lo, hi = tau_ax.get_ylim()
    span = tau.max() - tau.min()
    assert lo == pytest.approx(tau.min() - 0.1 * span) and hi == pytest.approx(
        tau.max() + 0.1 * span
    )
    ys = {ln.get_ydata()[0] for ln in tau_ax.get_lines() if len(set(ln.get_ydata())) == 1}
    assert {-25.0, 25.0} <= ys
    texts = [x.get_text() for x in tau_ax.get_legend().get_texts()]
    assert "torque limit +-25 N m" in texts


def _stress_report(factors: dict, diverged: dict):
    import dataclasses

    from tuning.studies.stress import DEFAULT_GRID

    def summary(div):
        m = {"mean": 1.0}
        return {"avg_path_err_mm": m, "torque_tv": m, "diverged": div}

    points = [
        {
            "stress": dataclasses.asdict(s),
            "summary": {"default": summary(0), "tuned": summary(diverged.get(s.name, 0))},
            "improvement": {"tuned": {"factor": factors.get(s.name, 3.0)}},
            "tv_ratio": {"tuned": 1.0},
        }
        for s in DEFAULT_GRID
    ]
    return {"points": points, "reference": "default", "n_scenarios": 4}


def test_stress_figure_maps_the_factor_over_delay_and_lag_with_flags(tmp_path):
    """The heat map's cells are the grid's actuator points (delay x lag); a point where the
    tuned gains are no better (factor < 1) or diverge is flagged in the map and the bars."""
    from tuning.studies import stress_plot

    rep = _stress_report({"delay 50 ms": 0.7, "lag 20 ms": 2.0}, {"lag 50 ms": 2})
    delays, lags, fac, flags = stress_plot.actuator_grid(rep, "tuned")
    assert delays == [0.0, 0.01, 0.02, 0.05] and lags == [0.0, 0.01, 0.02, 0.05]
    assert fac[0, 3] == 0.7 and flags[0, 3] == "worse"  # delay 50 ms, no lag
    assert fac[2, 0] == 2.0 and flags[2, 0] == ""  # lag 20 ms
    assert flags[3, 0] == "2 div" and fac[2, 2] == 3.0  # lag 50 ms; delay 20 + lag 20
    assert np.isnan(fac[1, 1])  # delay 10 ms with lag 10 ms is not in the grid
    fig = stress_plot.plot(rep)
    heat = fig.subfigs[0].axes[0]
    cells = {t.get_text() for t in heat.texts}
    assert {"0.7x\nworse", "2x", "3x\n2 div", "not in grid"} <= cells
    assert heat.get_xlabel() == "input delay [ms]" and heat.get_ylabel() == "torque lag [ms]"
    bars = fig.subfigs[0].axes[1]
    assert {t.get_text() for t in bars.texts} == {"worse", "2 div"}
    assert bars.get_legend() is not None
    fig.savefig(tmp_path / "stress.png")
    assert (tmp_path / "stress.png").stat().st_size > 5000
