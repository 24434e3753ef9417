"""wmr reproduce: every file written, numbers finite, figures labelled, the check's logic."""

import json
import math
import os

import numpy as np
import pytest

from tuning import cli
from tuning import reproduce as R
from tuning.reproduce import figures as F

FIGURES = [
    "fig02_payload_simulation.png",
    "fig03_circle_desired.png",
    "fig04_circle_x_error.png",
    "fig05_circle_y_error.png",
    "fig06_lawnmower_desired.png",
    "fig07_wheel_velocities.png",
    "fig08_lawnmower_path_error.png",
    "fig10_experiment_payload.png",
    "fig11_experiment_circle_tracking.png",
    "fig12_experiment_circle_x_error.png",
    "fig13_experiment_circle_y_error.png",
    "fig14_experiment_lawnmower_tracking.png",
    "fig15_experiment_lawnmower_path_error.png",
    "sim_circle_tracking.png",
    "sim_lawnmower_tracking.png",
    "experiment_seeds.png",
]


@pytest.fixture
def labelled(monkeypatch):
    """Record, for every figure saved, whether each axes has x and y labels with units."""
    seen = []
    save = F._save

    def spy(fig, out_dir, name, dpi, written):
        for ax in fig.axes:
            seen.append((name, ax.get_xlabel(), ax.get_ylabel()))
        assert type(fig).__module__.startswith("matplotlib")
        save(fig, out_dir, name, dpi, written)

    monkeypatch.setattr(F, "_save", spy)
    return seen


def _leaves(o, where="results"):
    if isinstance(o, dict):
        for k, v in o.items():
            yield from _leaves(v, f"{where}.{k}")
    elif isinstance(o, list):
        for i, v in enumerate(o):
            yield from _leaves(v, f"{where}[{i}]")
    else:
        yield where, o


def _check_outputs(out, seen):
    for f in FIGURES:
        p = os.path.join(out, "figures", f)
        assert os.path.getsize(p) > 1000, f
        with open(p, "rb") as fh:
            assert fh.read(8) == b"\x89PNG\r\n\x1a\n", f
    assert {n for n, _, _ in seen} >= set(FIGURES)
    for name, xl, yl in seen:
        assert "[" in xl and "]" in xl, (name, xl)
        assert "[" in yl and "]" in yl, (name, yl)
    res = json.load(open(os.path.join(out, "results.json")))
    strings = [w for w, v in _leaves(res) if isinstance(v, str) or v is None]
    assert not strings, strings[:5]  # numbers (and booleans), not prose
    nums = list(R.finite_numbers(res))
    assert len(nums) > 200
    bad = [(w, v) for w, v in nums if not math.isfinite(v)]
    assert not bad, bad[:5]
    for p in R.PATHS:
        for s in R.STUDIES:
            for c in R.CONTROLLERS:
                m = res["metrics"][p][s][c]
                assert all(k in m for k in R.METRIC_KEYS)
    for p in R.PATHS:
        assert set(res["ablation"][p]) == set(R.ABLATIONS)
        for a in R.ABLATIONS:
            assert set(res["ablation"][p][a]) >= set(R.CONTROLLERS)
        # the 'full' ablation row is experiment seed 0 itself
        for c in R.CONTROLLERS:
            assert res["ablation"][p]["full"][c]["avg_path_err_mm"] == pytest.approx(
                res["metrics"][p]["experiment"][c]["avg_path_err_mm"]
            )
    assert res["paper"]["table1"]["smc"]["avg_x_err_mm"] == 49.4
    assert res["paper"]["table2"]["smctd"]["max_path_err_mm"] == 55.66
    for k in R.SMC_VARIANTS:
        for s in R.STUDIES:
            assert isinstance(res["check"][k][s]["all"], bool)
    tables = open(os.path.join(out, "tables.md")).read()
    assert "Table I" in tables and "Table II" in tables
    for paper_number in ("49.40", "179.0", "42.62", "55.66"):
        assert paper_number in tables
    return res


@pytest.mark.slow
def test_quick_writes_every_file_and_finite_numbers(tmp_path, capsys, labelled):
    out = str(tmp_path / "rep")
    rc = cli.main(["reproduce", "--out", out, "--quick", "--dtype", "float32"])
    assert rc == 0
    res = _check_outputs(out, labelled)
    assert res["settings"]["quick"] is True
    assert res["settings"]["t_final_s"]["circle"] == pytest.approx(3.0)
    printed = capsys.readouterr().out
    assert "Does SMC-TD beat SMC" in printed
    assert printed.count("reproduced") >= 4


def test_out_is_a_file_is_a_one_line_error(tmp_path, capsys):
    f = tmp_path / "afile"
    f.write_text("x")
    assert cli.main(["reproduce", "--out", str(f), "--quick", "--dtype", "float32"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("wmr reproduce: error:")


def _metrics(smc, td):
    """metrics[path][study][controller] with every checked key set to smc / td."""
    keys = R.CHECK_KEYS["circle"] + R.CHECK_KEYS["lawnmower"]

    def row(v):
        return dict({k: v for k in keys}, seeds={k: [v, v] for k in keys})

    return {p: {s: {"smc": row(smc), "smctd": row(td)} for s in R.STUDIES} for p in R.PATHS}


def test_check_logic_detects_a_failure():
    ok = R.check(_metrics(10.0, 1.0), "smc", n_seeds=2)
    assert ok["simulation"]["all"] and ok["experiment"]["all"]
    assert ok["experiment"]["seeds_all_hold"] == 2
    m = _metrics(10.0, 1.0)
    m["lawnmower"]["experiment"]["smctd"]["max_path_err_mm"] = 11.0
    m["lawnmower"]["experiment"]["smctd"]["seeds"]["max_path_err_mm"] = [11.0, 1.0]
    bad = R.check(m, "smc", n_seeds=2)
    assert bad["simulation"]["all"]
    assert not bad["experiment"]["all"]
    failed = [k for k, v in bad["experiment"]["items"].items() if not v]
    assert failed == ["lawnmower_max_path_err_mm"]
    assert bad["experiment"]["seeds_all_hold"] == 1
    # a tie is not a win
    assert not R.check(_metrics(1.0, 1.0), "smc")["simulation"]["all"]


def test_finite_numbers_finds_nan_and_skips_bools():
    found = dict(R.finite_numbers({"a": [1.0, float("nan")], "b": {"c": True, "d": 2}}))
    assert set(found) == {"results.a[0]", "results.a[1]", "results.b.d"}
    assert math.isnan(found["results.a[1]"])


@pytest.mark.slow
def test_model_error_of_bound_23(x64):
    """Delta of (23) is zero for the ideal plant and grows with payload and friction."""
    import wmr_jax
    from wmr_jax.model import disturbances as D
    from wmr_jax.model import scenario as S

    p = wmr_jax.RobotParams.drishti()
    ref = wmr_jax.paths.circle().sample(p, 5.0, 0.1)
    fr = S.nominal()._replace(friction=D.Friction.typical())
    d = R.model_error(p, p, [S.nominal(), S.paper(), fr], ref)
    assert d.shape == (3, 5)
    assert np.max(d[0]) < 1e-12
    assert 1e-4 < np.max(d[1, :2]) < np.max(d[2, :2])
    # slip is removed from the bound (the paper's SMC does not model slip)
    slip = S.nominal()._replace(slip=D.random_slip(__import__("jax").random.PRNGKey(0), 5.0))
    assert np.max(R.model_error(p, p, [slip], ref)) < 1e-12


@pytest.mark.slow
def test_tuned_plumbing_with_a_stub_tuner(tmp_path, labelled):
    """--tuned: both controllers' tuned gains are run, tabled, checked and plotted."""
    import wmr_jax

    calls = []

    class Res:
        def __init__(self, g):
            self.gains = g

            def stat(v):
                return {"avg_path_err_mm": {"mean": v}, "diverged": 0}

            self.report = {"steps_done": 1, "test_default": stat(2.0), "test_tuned": stat(1.0)}

    def stub(problem, scenarios, **kw):
        """``tuning.autotune.tune``'s signature: a Problem, Scenarios, keyword-only configs."""
        assert isinstance(problem, wmr_jax.Problem)
        assert scenarios.distribution == "experiment" and scenarios.n_train == 4
        assert kw["stopping"].steps == 40 and not kw["run"].progress
        calls.append((problem.path_name, problem.spec.controller_name))
        return Res(wmr_jax.gains(lam=3.0, psi=0.7, eps=0.3))

    out = str(tmp_path / "tuned")
    res = R.reproduce(R.Config.quick_config(tuned=True), out, log=lambda *_: None, tuner=stub)
    assert sorted(calls) == sorted((p, c) for p in R.PATHS for c in ("smc", "smctd"))
    _check_outputs(out, labelled)
    assert os.path.getsize(os.path.join(out, "figures", "tuned_comparison.png")) > 1000
    assert "smc_tuned" in res["check"]
    assert res["tuned_gains"]["circle"]["smc"]["lam"] == [3.0] * 5
    assert "SMC-TD, tuned" in open(os.path.join(out, "tables.md")).read()
    gains, _ = R.load_tuned(os.path.join(out, "results.json"))
    assert np.allclose(np.asarray(gains["lawnmower"]["smctd"].eps), 0.3)
    plain = tmp_path / "plain.json"
    plain.write_text("{}")
    with pytest.raises(ValueError, match="no tuned gains"):
        R.load_tuned(str(plain))


@pytest.mark.slow
def test_full_run_reproduces_the_claim(tmp_path, x64):
    """The default study (float64, full horizons): SMC-TD beats SMC in every item, both
    studies, both SMC switching-gain rules, every experiment seed (about 1-2 min)."""
    res = R.reproduce(R.Config(n_seeds=4), str(tmp_path / "full"), log=lambda *_: None)
    for k in R.SMC_VARIANTS:
        for s in R.STUDIES:
            assert res["check"][k][s]["all"], (k, s, res["check"][k][s]["items"])
        assert res["check"][k]["experiment"]["seeds_all_hold"] == 4
    # section IV: errors of a few mm at most; the paper's settings keep SMC-TD under 2 mm
    assert res["metrics"]["circle"]["simulation"]["smctd"]["max_x_err_mm"] < 2.0
    # the experiment analogue: SMC with G = psi loses the circle (friction > G)
    assert res["metrics"]["circle"]["experiment"]["smc"]["lost_path"]
