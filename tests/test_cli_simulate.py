"""`wmr simulate`: JSON keys, one-line errors with exit code 2, the installed entry point."""

import json
import subprocess
import sys

import pytest
from helpers import run_cli

from tuning.cli import main
from wmr_jax.simulation.metrics import ERROR_KEYS

KEYS = set(ERROR_KEYS) | {"diverged"}


def test_simulate_json(capsys):
    rc = main(
        [
            "simulate",
            "--path",
            "lawnmower",
            "--controller",
            "smc",
            "--payload",
            "paper",
            "--t-final",
            "3",
            "--json",
        ]
    )
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert KEYS <= set(out)
    assert out["diverged"] is False and out["path"] == "lawnmower"
    assert 0 < out["avg_path_err_mm"] <= out["max_path_err_mm"]


def test_simulate_table_and_plot(capsys, tmp_path):
    png = tmp_path / "run.png"
    assert main(["simulate", "--t-final", "2", "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert "path error" in out and "avg [mm]" in out
    assert png.stat().st_size > 1000


@pytest.mark.parametrize(
    "argv,needle",
    [
        (["simulate", "--path", "square"], "unknown path 'square'"),
        (["simulate", "--controller", "lqr"], "controller 'lqr'"),
        (["simulate", "--td", "0"], "--td must be positive"),
        (["simulate", "--td", "abc"], "--td must be a number"),
        (["simulate", "--t-final", "0.05"], "t_final (0.05) must be at least td"),
        (["simulate", "--substeps", "0"], "--substeps must be >= 1"),
        (["simulate", "--payload", "heavy"], "invalid choice: 'heavy'"),
        (["simulate", "--gains", "/does/not/exist.json"], "cannot read gains file"),
    ],
)
def test_bad_arguments_exit_2_one_line(argv, needle, capsys):
    rc, _, err = run_cli(argv, capsys)
    assert rc == 2
    err = err.strip()
    assert needle in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_bad_gains_file_values(tmp_path, capsys):
    bad = tmp_path / "g.json"
    bad.write_text(json.dumps({"lam": [2, 2, 2, 2], "psi": 0.5, "eps": 0.5}))
    assert main(["simulate", "--gains", str(bad)]) == 2
    assert "lam must have 5 values" in capsys.readouterr().err
    bad.write_text(json.dumps({"lam": 2, "psi": -0.5, "eps": 0.5}))
    assert main(["simulate", "--gains", str(bad)]) == 2
    assert "gains.psi must be non-negative" in capsys.readouterr().err
    bad.write_text('{"lam": 2, "psi"')
    assert main(["simulate", "--gains", str(bad)]) == 2
    assert "not valid JSON" in capsys.readouterr().err


def test_entry_point_subprocess():
    p = subprocess.run(
        [sys.executable, "-m", "tuning", "simulate", "--td", "-1"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 2
    assert p.stderr.count("\n") == 1 and "Traceback" not in p.stderr
