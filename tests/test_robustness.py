"""Issue 10's tuning side: the actuator ranges of the tuning distribution, the chatter
budget, the stress report and its CLI, the Pareto front; and the tune report with
diverged scenarios (excluded from means and counted)."""

import json

import jax
import numpy as np
import pytest
from helpers import one_line_error

import wmr_jax
from tuning.autotune import Scenarios
from tuning.cli import main
from tuning.studies import stress
from tuning.tuners import Objective
from wmr_jax.model import distributions as D


@pytest.mark.slow
def test_tuning_presets_draw_actuator_effects_without_moving_other_draws():
    d0, d1 = D.preset("paper", 5.0), D.preset("paper", 5.0, actuator=True)
    (b0, t0), (b1, t1) = (D.sample(d, jax.random.PRNGKey(2), 64) for d in (d0, d1))
    assert np.all(np.asarray(b0.scenario.actuator.delay) == 0)
    lo, hi = D.ACTUATOR_RANGES["delay"]
    dl = np.asarray(b1.scenario.actuator.delay)
    assert np.all((dl >= lo) & (dl <= hi)) and dl.std() > 0.2 * (hi - lo) / np.sqrt(12)
    for k in ("payload_mass", "viscous", "slip_kappa", "noise_pos"):
        np.testing.assert_array_equal(np.asarray(t0[k]), np.asarray(t1[k]), err_msg=k)
    assert D.model_flags(d1) == {"noise": True, "actuator": True}
    assert D.model_flags(D.Distribution(noise_pos=(0.0, 0.0)))["noise"] is False


def test_chatter_budget_penalises_only_the_excess_of_the_mean():
    obj = Objective(tv_budget=2.0, budget_weight=100.0)
    m = {k: np.array([1.0, 1.0]) for k in ("avg_path_err_mm", "rms_path_err_mm", "max_path_err_mm")}
    st = np.zeros(2, int)
    ref = np.array([1.0, 3.0])  # mean reference TV 2 -> budget 4
    within = dict(m, torque_tv=np.array([1.0, 7.0]))  # mean 4: on the budget
    over = dict(m, torque_tv=np.array([5.0, 7.0]))  # mean 6: 50 % over
    assert float(obj(within, st, ref)) == pytest.approx(1.0)
    assert float(obj(over, st, ref)) == pytest.approx(1.0 + 100.0 * 0.5**2)
    with pytest.raises(ValueError, match="reference torque TV"):
        obj(within, st)
    assert float(Objective(tv_budget=None)(over, st)) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="tv_budget"):
        Objective(tv_budget=0.0)


def test_stress_apply_sets_every_scenario_and_refuses_a_delay_above_td():
    problem = wmr_jax.Problem.build(t_final=1.0, sat="hard")
    batch, _ = D.sample(D.preset("paper", 1.0, actuator=True), jax.random.PRNGKey(0), 3)
    g = wmr_jax.gains()
    p, g2, b = stress.apply(
        stress.Stress("x", delay=0.02, tau_lag=0.01, nominal_scale=1.2, gains_scale=0.5),
        problem,
        g,
        batch,
    )
    np.testing.assert_allclose(np.asarray(b.scenario.actuator.delay), 0.02, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(b.scenario.actuator.tau_lag), 0.01, rtol=1e-6)
    np.testing.assert_allclose(float(p.nominal.m), 1.2 * float(problem.nominal.m), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(g2.lam), 0.5 * np.asarray(g.lam), rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(g2.w), np.asarray(g.w))
    with pytest.raises(ValueError, match="exceeds td"):
        stress.apply(stress.Stress("late", delay=0.2), problem, g, batch)
    for bad in (
        dict(delay=-1.0),
        dict(tau_lag=float("nan")),
        dict(gains_scale=0.0),
        dict(nominal_scale=True),
    ):
        with pytest.raises(ValueError, match="stress 's'"):
            stress.Stress("s", **bad)


def test_stress_grid_file(tmp_path):
    f = tmp_path / "g.toml"
    f.write_text('[[stress]]\nname = "slow drive"\ntau_lag = 0.04\n')
    assert stress.load_grid(str(f)) == (stress.Stress("slow drive", tau_lag=0.04),)
    f.write_text('[[stress]]\nname = "x"\nlatency = 0.04\n')
    with pytest.raises(ValueError, match="unknown key.*latency"):
        stress.load_grid(str(f))
    f.write_text("delay = 0.1\n")
    with pytest.raises(ValueError, match="delay"):
        stress.load_grid(str(f))


@pytest.mark.slow
def test_stress_report_against_direct_evaluation_and_cli(tmp_path, capsys):
    """The 'none' point equals a direct evaluation on the actuator path at zero delay
    and lag (the grid runs that path at every point, one program; it equals the plain
    path to round-off, tests/test_actuator.py); a 50 ms delay with aggressive gains is
    worse than none; the CLI writes stress.json and stress.png."""
    problem = wmr_jax.Problem.build(t_final=2.0, sat="hard")
    batch, _ = D.sample(D.preset("paper", 2.0), jax.random.PRNGKey(1), 2)
    hot = wmr_jax.gains(lam=5.0, psi=2.0, eps=0.05)
    grid = (stress.Stress("none"), stress.Stress("delay 50 ms", delay=0.05))
    rep = stress.run(
        problem, {"default": wmr_jax.gains(), "tuned": hot}, batch, grid, margin_for=None
    )
    m, st = wmr_jax.evaluate(problem, hot, batch, actuator=True)
    none = rep["points"][0]["summary"]["tuned"]["avg_path_err_mm"]["mean"]
    assert none == pytest.approx(float(np.mean(m["avg_path_err_mm"])), rel=1e-6)
    late = rep["points"][1]["summary"]["tuned"]
    assert late["diverged"] > 0 or late["avg_path_err_mm"]["mean"] > none
    counts = rep["points"][1]["status_counts"]["tuned"]
    assert sum(counts.values()) == 2 and 2 - counts["ok"] == late["diverged"]
    g = tmp_path / "grid.toml"
    g.write_text('[[stress]]\nname = "none"\n[[stress]]\nname = "lag 20 ms"\ntau_lag = 0.02\n')
    out = tmp_path / "st"
    rc = main(
        [
            "stress",
            "--t-final",
            "1",
            "--scenarios",
            "2",
            "--grid",
            str(g),
            "--out",
            str(out),
            "--json",
        ]
    )
    assert rc == 0
    saved = json.loads((out / "stress.json").read_text())
    assert [p["stress"]["name"] for p in saved["points"]] == ["none", "lag 20 ms"]
    assert "delay_margin" in saved and (out / "stress.png").stat().st_size > 5000
    capsys.readouterr()
    bad = tmp_path / "bad.toml"
    bad.write_text('[[stress]]\nname = "late"\ndelay = 0.5\n')
    assert "delay exceeds td" in one_line_error(capsys, ["stress", "--grid", str(bad)])


@pytest.mark.slow
def test_tune_report_excludes_diverged_scenarios(tmp_path, capsys):
    """Gains of 1e30 diverge on every test scenario: the default column is 'n/a' with
    4 diverged, and the improvement factor is undefined (no scenario finished in both)."""
    huge = tmp_path / "huge.json"
    huge.write_text(json.dumps({"lam": [1e30] * 5, "psi": 1e30, "eps": 0.1}))
    rc = main(
        [
            "tune",
            "--init",
            str(huge),
            "--scenarios",
            "2",
            "--heldout",
            "4",
            "--steps",
            "1",
            "--t-final",
            "2",
            "--no-plots",
            "--no-stress",
            "--quiet",
            "--out",
            str(tmp_path / "T1"),
            "--json",
        ]
    )
    assert rc == 0
    rep = json.loads(capsys.readouterr().out)
    d = rep["test_default"]
    assert d["n"] == 4 and d["diverged"] == 4 and d["avg_path_err_mm"]["mean"] is None
    assert rep["improvement"]["factor"] is None and rep["improvement"]["n_both"] == 0
    from tuning.report import table

    assert "n/a" in table(rep).splitlines()[2]


@pytest.mark.slow
def test_pareto_front_runs_in_one_compiled_step(tmp_path):
    from tuning.autotune import pareto
    from tuning.tuners.pareto import Front

    rep = pareto(
        wmr_jax.Problem.build(t_final=2.0),
        Scenarios(n_train=2, n_heldout=2),
        front=Front(weights=(0.0, 30.0), steps=3, eval_every=1),
        out=str(tmp_path),
    )
    assert len(rep["points"]) == 2 and 0 <= rep["chosen"] < 2
    assert (tmp_path / "pareto.csv").read_text().count("\n") == 3
    # more chatter weight never gives more chatter on the training objective's scale
    a, b = rep["points"]
    assert b["heldout_tv_ratio"] <= a["heldout_tv_ratio"] * 1.05
