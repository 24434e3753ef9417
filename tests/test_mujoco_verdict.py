"""The MuJoCo check as the verdict (issue 36 part 4, docs/mujoco.md): the worst scenario,
report.json's record and flags of a tune's check, the figures of both engines, MuJoCo's
log kept out of the current folder, and ``wmr tune --check mujoco`` end to end (slow).

The reports here are synthetic where a status the engines rarely give is needed (a fall,
a divergence, a run outside the band): the record, flags and figures are functions of the
report. Skipped without mujoco (the optional extra)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers import hide_mujoco, one_line_error, run_cli

mujoco = pytest.importorskip("mujoco")

from tuning.studies import mujoco_band as B  # noqa: E402
from tuning.studies import mujoco_report as R  # noqa: E402
from wmr_jax.simulation.status import ERROR_BOUND, OK, TIPPED  # noqa: E402
from wmr_jax.simulation.summary import status_fractions, summarize  # noqa: E402


def _point(name, mj, red, st_mj, floor=0.5):
    """A report point of sets default and tuned: the tuned set's MuJoCo and reduced-model
    errors [mm] and MuJoCo statuses per scenario (the default set 10x worse, finished)."""
    runs = {
        "default": {"avg_path_err_mm": 10 * np.asarray(mj, float), "status": np.zeros(len(mj))},
        "tuned": {"avg_path_err_mm": np.asarray(mj, float), "status": np.asarray(st_mj)},
    }
    reds = {
        "default": {"avg_path_err_mm": 10 * np.asarray(red, float), "status": np.zeros(len(mj))},
        "tuned": {"avg_path_err_mm": np.asarray(red, float), "status": np.zeros(len(mj))},
    }
    summ = {n: summarize(r, r["status"], ("avg_path_err_mm",)) for n, r in runs.items()}
    return {
        "stress": {
            "name": name,
            "delay": 0.0,
            "tau_lag": 0.0,
            "nominal_scale": 1.0,
            "gains_scale": 1.0,
        },  # fmt: skip
        "summary": summ,
        "improvement": {"tuned": {"factor": 10.0}},
        "status_counts": {n: {} for n in runs},
        "status_fractions": {n: status_fractions(r["status"]) for n, r in runs.items()},
        "band": {"tuned": B.band(runs["tuned"], reds["tuned"], floor)},
        "scenarios": R.per_scenario(runs, reds),
    }


def _report(points):
    rep = {
        "points": points,
        "reference": "default",
        "n_scenarios": len(points[0]["scenarios"]["tuned"]["mujoco_mm"]),
        "mujoco_version": mujoco.__version__,
        "seconds": 1.0,
        "floor_mm": {"tuned": 0.5},
        "band_rule": B.BAND_RULE,
        "flag_rule": R.FLAG_RULE,
        "reduced": {"points": [{"improvement": {"tuned": {"factor": 12.0}}} for _ in points]},
    }
    rep["flags"] = R.flags(rep)
    rep["worst"] = R.worst(rep, "tuned")
    return rep


def test_the_worst_scenario_record_and_flags_of_a_fall():
    """A fall in MuJoCo ranks first, then a divergence, then the error over the band's
    bound; a fall or divergence of the tuned gains, and runs outside the band, are flags
    of the tune's report, and the verdict is "flagged"."""
    # bounds 1.5 x 1 + 0.5 = 2 mm: scenario 1 of "none" is outside (3 mm)
    clean = _point("none", [1.0, 3.0, 1.5], [1.0, 1.0, 1.0], [OK, OK, OK])
    rep = _report([clean])
    assert rep["worst"]["point"] == "none" and rep["worst"]["scenario"] == 1
    assert rep["worst"]["bound_mm"] == pytest.approx(2.0)
    rec = R.record(rep, "tuned")
    assert rec["outside_band"] == [["none", 1]] and rec["falls"] == {"default": 0, "tuned": 0}
    assert rec["verdict"] == "flagged" and "outside the agreement band" in rec["flags"][0][2]
    (line,) = R.report_flags(rec)
    assert "1 of 3 runs of the tuned gains outside the agreement band" in line
    fell = _point("delay 50 ms", [1.0, 1.0, 0.2], [1.0, 1.0, 1.0], [OK, ERROR_BOUND, TIPPED])
    rep = _report([clean, fell])
    assert (rep["worst"]["point"], rep["worst"]["scenario"]) == ("delay 50 ms", 2)
    assert rep["worst"]["mujoco_status"] == TIPPED
    rec = R.record(rep, "tuned")
    assert rec["falls"]["tuned"] == 1 and rec["diverged"]["tuned"] == 1
    lines = R.report_flags(rec)
    assert lines[0] == ("MuJoCo: the tuned gains fell in 1 and diverged in 1 of 6 runs "
                        "(scenarios x stress points)")  # fmt: skip
    text = "\n".join(R.verdict_lines(rec))
    assert "falls (TIPPED): default 0, tuned 1" in text and "verdict: flagged" in text
    assert "FLAG delay 50 ms: 2 scenario(s) fell or diverged in MuJoCo" in text
    assert "MuJoCo 10.0-10.0x, reduced model 12.0-12.0x better" in text
    json.dumps(rec)  # plain JSON


def test_the_figures_of_both_engines_and_the_worst_scenario(tmp_path):
    rep = _report([_point("none", [1.0, 3.0], [1.0, 1.0], [OK, TIPPED])])
    t = np.linspace(0.0, 1.0, 11)
    ref = np.column_stack([t, 0 * t])
    traj = {"t": t, "reference": ref, "reduced": ref + 1e-3, "mujoco": ref[:6] - 1e-3,
            "reduced_status": "ok", "mujoco_status": "tipped over"}  # fmt: skip
    names = R.write_figures(str(tmp_path), rep, traj, "png")
    assert names == ["mujoco_engines.png", "mujoco_worst.png"]
    assert all((tmp_path / n).stat().st_size > 0 for n in names)
    ax = R.engines_figure(rep).axes[1]
    assert "MuJoCo" in ax.get_ylabel() and "[mm]" in ax.get_xlabel()
    labels = ax.get_legend_handles_labels()[1]
    assert "fell in MuJoCo (TIPPED) (1)" in labels and any(s.startswith("band") for s in labels)
    w = R.worst_figure(rep, traj).axes[0]
    assert w.get_xlabel() == "x [m]" and len(w.get_legend_handles_labels()[1]) == 3
    no_reduced = dict(rep, points=[{k: v for k, v in rep["points"][0].items() if k != "scenarios"}])
    assert R.write_figures(str(tmp_path / "none"), no_reduced, None) == []


def _warn():
    """A MuJoCo warning through MuJoCo's own log (a non-finite state stepped)."""
    m = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><body><freejoint/><geom size="0.1"/></body></worldbody></mujoco>'
    )
    d = mujoco.MjData(m)
    d.qpos[:] = np.nan
    mujoco.mj_step(m, d)


def test_mujocos_log_goes_to_the_run_folder_or_nowhere(tmp_path, monkeypatch):
    from wmr_jax.io.export_mjcf import log_to

    monkeypatch.chdir(tmp_path)
    run = tmp_path / "run"
    run.mkdir()
    with log_to(run):
        _warn()
    assert (run / "MUJOCO_LOG.TXT").read_text().count("QPOS") == 1
    with log_to(None):
        _warn()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_tune_check_refusals_name_the_flag_or_the_extra(monkeypatch, capsys):
    """Refused before the tune starts, one line each (the bad-value cases of the two
    flags are in tests/test_bad_inputs.py)."""
    err = one_line_error(capsys, ["tune", "--check", "mujoco", "--schedule", "3"])
    assert "--schedule" in err
    hide_mujoco(monkeypatch)
    err = one_line_error(capsys, ["tune", "--check", "mujoco"])
    assert err.endswith('wmr tune --check mujoco needs MuJoCo: pip install "wmr-jax[mujoco]"')


@pytest.mark.slow  # 161 s on 2 shared cores: a tiny tune, then 1 scenario x 12 points in MuJoCo
def test_tune_check_mujoco_writes_its_verdict_and_no_log_in_the_cwd(tmp_path, monkeypatch, capsys):
    """``wmr tune --check mujoco``: mujoco_check.json, the figures, report.json's mujoco key
    (statuses per set and point, falls, the band, flags, the worst scenario) and the
    printed verdict; then ``wmr stress --engine mujoco --out`` of the run's gains writes
    the same figures. MuJoCo logs a warning in every scenario (a patched reset), and the
    log lands in the output folder, never in the current one."""
    from tuning.studies import mujoco_plant

    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    reset = mujoco_plant.Plant.reset

    def warn_then_reset(self, *a, **k):
        _warn()
        return reset(self, *a, **k)

    monkeypatch.setattr(mujoco_plant.Plant, "reset", warn_then_reset)
    out = tmp_path / "run"
    argv = ["tune", "--t-final", "1.5", "--scenarios", "1", "--heldout", "2", "--steps", "1",
            "--no-stress", "--no-progress", "--out", str(out), "--check", "mujoco",
            "--check-scenarios", "1"]  # fmt: skip
    rc, text, err = run_cli(argv, capsys)
    assert rc == 0, err
    assert "MuJoCo check (1 scenarios x 12 stress points" in text and "verdict: " in text
    rep = json.loads((out / "report.json").read_text())
    m = rep["mujoco"]
    assert m["n_scenarios"] == 1 and len(m["points"]) == 12 and m["set"] == "tuned"
    assert set(m["falls"]) == {"default", "tuned"} and m["floor_mm"] > 0
    assert sum(m["points"][0]["status_counts"]["tuned"].values()) == 1
    assert m["verdict"] == ("flagged" if m["flags"] else "pass")
    assert m["worst"]["set"] == "tuned" and "flags" in rep
    assert rep["files"]["mujoco_check"] == "mujoco_check.json"
    for f in ("mujoco_check.json", "mujoco_engines.png", "mujoco_worst.png", "MUJOCO_LOG.TXT"):
        assert (out / f).stat().st_size > 0, f
    grid = tmp_path / "grid.toml"
    grid.write_text('[[stress]]\nname = "delay 20 ms"\ndelay = 0.02\n')
    st = tmp_path / "stress"
    argv = ["stress", "--engine", "mujoco", "--gains", str(out / "gains.json"), "--scenarios",
            "1", "--grid", str(grid), "--out", str(st), "--no-progress"]  # fmt: skip
    rc, text, err = run_cli(argv, capsys)
    assert rc == 0, err
    assert "mujoco_engines.png, mujoco_worst.png" in text
    assert (st / "MUJOCO_LOG.TXT").stat().st_size > 0
    assert list(cwd.iterdir()) == []
