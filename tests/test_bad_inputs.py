"""Bad inputs, systematically (docs/reliability.md, "Bad inputs").

Every value-taking option of every ``wmr`` subcommand, and every field of every input file
format (gains JSON, distribution TOML, robot TOML, path CSV, stress grid TOML, tuning
checkpoint, Monte-Carlo chunk), gets at least one bad value. The lists of options and
fields are computed from the code (the argparse parser, ``dataclasses.fields``,
``Gains._fields``, the robot file's key sets, the arrays a checkpoint or a chunk holds), and
a test fails when one of them has no case, so an option or a field added later without a
bad case fails here.

CLI: each bad value must give exit code 2 and exactly one line on stderr (no traceback)
that names the flag, the file or the key, before any simulation: the functions that start
simulations or tuning are replaced by a tripwire (``WORK``), so a value that is accepted
up to the work fails fast (and a good command line is checked to reach the tripwire).
Files: each bad file must raise a ValueError naming the field/key (or the file) through the
public loader; a bad Monte-Carlo chunk must be recomputed (``mc_chunks.load_chunk`` returns
None).

Counts: ``python -m pytest tests/test_bad_inputs.py -q -s -k counts``.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import importlib.util
import json
import math
import os

import jax
import numpy as np
import pytest
from helpers import run_cli

import wmr_jax
import wmr_jax.io
from tuning import cli
from tuning.store import checkpoint as ckpt
from tuning.store.files import load_npz, save_npz
from tuning.studies import mc_chunks, mc_outputs
from tuning.studies import stress as stress_study
from tuning.tuners import harness
from tuning.tuners.base import Context, StepInfo, Stopping
from wmr_jax.model import _robot_file as RF
from wmr_jax.model import distributions as D

NOT_UTF8 = b"# caf\xe9\n"


# =============================================================================== CLI
class ReachedWork(BaseException):
    """Raised by the tripwire: the command line was accepted up to the simulation."""


# (module, attribute): every simulation or tuning run starts in one of these
WORK = [
    ("wmr_jax.model.distributions", "sample"),  # scenario batches (tune, stress, check-tdc)
    ("wmr_jax.simulation.run", "_run"),  # wmr_jax.simulate and wmr_jax.evaluate (all commands)
    ("tuning.studies.tdc_check", "_runs"),  # check-tdc
    ("tuning.studies.montecarlo", "compile_chunk"),  # montecarlo
    ("tuning.autotune", "run_harness"),  # tune (the tuner's loop)
]


@pytest.fixture
def tripwire(monkeypatch):
    def reached(*a, **k):
        raise ReachedWork(f"reached the work with {len(a)} args")

    for mod, attr in WORK:
        m = importlib.import_module(mod)
        assert hasattr(m, attr), f"{mod}.{attr} is gone: update WORK"
        monkeypatch.setattr(m, attr, reached)
    x64 = bool(jax.config.jax_enable_x64)
    monkeypatch.setenv("XLA_FLAGS", os.environ.get("XLA_FLAGS", ""))  # --host-devices sets it
    monkeypatch.setenv("MPLBACKEND", "Agg")
    yield
    jax.config.update("jax_enable_x64", x64)  # reproduce/--dtype select the precision


def _write(path, content):
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    return str(path)


def _robot_toml(table="robot", **over):
    d = {**wmr_jax.RobotParams.drishti().to_dict(), **over}
    return f"[{table}]\n" + "".join(f"{k} = {_toml(v)}\n" for k, v in d.items() if v is not None)


def _circle_csv(n=24, T=12.0, R=1.5):
    t = np.linspace(0.0, T, n)
    w = 2 * math.pi / 40.0
    rows = "".join(f"{a:.6f},{R * math.sin(w * a):.6f},{R - R * math.cos(w * a):.6f}\n" for a in t)
    return "t,x,y\n" + rows


@pytest.fixture(scope="module")
def F(tmp_path_factory):
    """The files the CLI cases refer to as {name}."""
    d = tmp_path_factory.mktemp("bad")
    (d / "adir").mkdir()
    (d / "dir.csv").mkdir()
    g = wmr_jax.io.gains_to_dict(wmr_jax.gains(), controller="smctd", td=0.1, path="circle")
    f = {
        "missing": str(d / "missing.json"),
        "missing_toml": str(d / "missing.toml"),
        "missing_csv": str(d / "missing.csv"),
        "dir": str(d / "adir"),
        "dir_csv": str(d / "dir.csv"),
        "afile": _write(d / "afile", "x"),
        "unwritable": UNWRITABLE + "/out",
        "gains_good": _write(d / "good.json", json.dumps(g)),
        "gains_trunc": _write(d / "trunc.json", '{"lam": [2, 2, 2'),
        "gains_bool": _write(d / "bool.json", '{"lam": true, "psi": 0.5, "eps": 0.5}'),
        "gains_eps0": _write(d / "eps0.json", '{"lam": 2, "psi": 0.5, "eps": 0}'),
        "gains_deep": _write(d / "deep.json", "[" * 100000),
        "gains_nostore": _write(d / "nostore.json", '{"lam": 2, "psi": 0.5, "eps": 0.5}'),
        "gains_ctrl": _write(d / "ctrl.json", json.dumps(dict(g, controller="lqr"))),
        "gains_sat": _write(d / "sat.json", json.dumps(dict(g, sat="soft"))),
        "robot_good": _write(d / "robot.toml", _robot_toml()),
        "robot_neg": _write(d / "robot_neg.toml", _robot_toml(m=-35.0)),
        "robot_notable": _write(d / "robot_notable.toml", _robot_toml("nominal")),
        "dist_toml": _write(d / "dist_bad.toml", "payload_mass = [0, \n"),
        "dist_key": _write(d / "dist_key.toml", "[distribution]\nmass = [0, 1]\n"),
        "dist_prob": _write(d / "dist_prob.toml", 'step_prob = "abc"\n'),
        "dist_5": _write(d / "dist_5.toml", "distribution = 5\n"),
        "dist_latin1": _write(d / "dist_latin1.toml", NOT_UTF8 + b"step_prob = 0.5\n"),
        "grid_toml": _write(d / "grid_bad.toml", "[[stress]\n"),
        "grid_key": _write(d / "grid_key.toml", '[[stress]]\nname = "a"\ndelai = 0.01\n'),
        "grid_neg": _write(d / "grid_neg.toml", '[[stress]]\nname = "a"\ndelay = -0.01\n'),
        "grid_long": _write(d / "grid_long.toml", '[[stress]]\nname = "long"\ndelay = 0.5\n'),
        "csv_header": _write(d / "header.csv", "a,b,c\n0,0,0\n1,1,1\n2,2,2\n3,3,3\n"),
        "csv_nan": _write(d / "nan.csv", _circle_csv().replace("\n1.043478,", "\nnan,", 1)),
        "csv_text": _write(d / "text.csv", _circle_csv() + "13,abc,0\n"),
        "results_bad": _write(d / "results.json", '{"check": {}}'),
    }
    assert "nan," in open(f["csv_nan"]).read()
    wmr_jax.paths.from_csv(_write(d / "circle.csv", _circle_csv()))  # the base CSV is good
    f["csv_good"] = str(d / "circle.csv")
    return f


# Bad values by kind of option (each expects the flag in the message unless given).
POS_FLOAT = ["abc", "nan", "inf", "0", "-1"]
NONNEG_FLOAT = ["abc", "nan", "inf", "-1"]
POS_INT = ["abc", "2.5", "0"]
NONNEG_INT = ["abc", "2.5", "-1"]
SEED = ["abc", "-1", "4294967296", "1180591620717411303424"]
CHOICE = ["bogus"]
# --set NAME=VALUE (tuning/cli/sets.py): a name, its kind's syntax and its declaration
SET = [
    ("payload_mas=0:1", "did you mean payload_mass"),
    ("payload_mass=0", "LO:HI"),
    ("payload_mass=a:b", "not a number"),
    ("payload_mass=-1:2", "payload_mass must be non-negative"),
    ("step_prob=2", "step_prob must be in [0, 1]"),
    ("encoders=maybe", "true or false"),
    ("nothing", "NAME=VALUE"),
]


# --arg, --package (tuning/cli/urdf_flags.py) with no .urdf/.xacro --robot or --nominal:
# refused, not ignored (their syntax with a URDF: tests/test_import_urdf.py)
XACRO_FLAGS = {"--arg": ["x", "base_mass:=1"], "--package": ["x", "pkg=/tmp"]}


def MODEL(gains=True, controller=True, td=True):
    """The options of tuning.cli.common.add_model_args."""
    t = {
        "--robot": [
            ("{missing_toml}", "{missing_toml}"),
            ("{dir}", "{dir}"),
            ("{robot_neg}", ("{robot_neg}", "m must be positive")),
            ("{robot_notable}", ("{robot_notable}", "[robot]")),
            ("{csv_good}", "{csv_good}"),
        ],
        "--nominal": [
            ("{missing_toml}", "{missing_toml}"),
            ("{dir}", "{dir}"),
            ("{robot_neg}", ("{robot_neg}", "m must be positive")),
        ],
        "--path": [
            ("square", "square"),
            ("{missing_csv}", "{missing_csv}"),
            ("{dir_csv}", "{dir_csv}"),
            ("{csv_header}", ("{csv_header}", "header")),
            ("{csv_nan}", ("{csv_nan}", "t is not finite")),
            ("{csv_text}", ("{csv_text}", "column x")),
        ],
        "--smooth": POS_FLOAT + [("0.001", "--smooth")],  # the built-in circle: not a CSV
        **XACRO_FLAGS,
    }
    if controller:
        t["--controller"] = [("bogus", "bogus")]
    if gains:
        t["--gains"] = [
            ("{missing}", "{missing}"),
            ("{dir}", "{dir}"),
            ("{gains_trunc}", ("{gains_trunc}", "not valid JSON")),
            ("{gains_bool}", ("{gains_bool}", "lam")),
            ("{gains_eps0}", ("{gains_eps0}", "eps")),
            ("{gains_deep}", "{gains_deep}"),
            ("{gains_ctrl}", "lqr"),
            ("{gains_sat}", "soft"),
        ]
    if td:
        t["--td"] = POS_FLOAT + [("1e-9", "control steps")]
    return t


DIST_FILE = [
    ("{missing_toml}", "{missing_toml}"),
    ("{dir}", "{dir}"),
    ("{dist_toml}", ("{dist_toml}", "not valid TOML")),
    ("{dist_key}", "mass"),
    ("{dist_prob}", "step_prob"),
    ("{dist_5}", "table"),
    ("{dist_latin1}", "{dist_latin1}"),
]
UNWRITABLE = "/proc/wmr-jax-bad-inputs"  # cannot be created, even by root
OUT_DIR = [("{afile}", "{afile}"), ("{unwritable}", UNWRITABLE)]
T_FINAL = POS_FLOAT + [("0.05", "t_final"), ("1e9", "control steps")]

# the jax.distributed flags of tuning/cli/distributed.py (tune and montecarlo)
DISTRIBUTED = {
    "--coordinator": [
        (
            ["--coordinator", "nohostport", "--num-processes", "2", "--process-id", "0"],
            "--coordinator",
        )
    ],
    "--num-processes": ["abc", "0"],
    "--process-id": [
        "-1",
        (
            ["--process-id", "5", "--num-processes", "2", "--coordinator", "127.0.0.1:1"],
            "--process-id",
        ),
    ],
    "--dist-timeout": ["abc", "0", "inf"],
}

# subcommand -> option -> cases; a case is a value (the message must name the option), a
# (value, text or tuple of texts) pair, or (list of arguments, text) for combinations.
CLI_TABLE = {
    "simulate": {
        **MODEL(),
        "--payload": CHOICE,
        "--t-final": T_FINAL,
        "--substeps": POS_INT,
        "--sat": CHOICE,
        "--alloc": CHOICE,
        "--seed": SEED,
        "--dtype": CHOICE,
        "--plot": [
            ("{unwritable}.png", UNWRITABLE),
            ("{dir}", "{dir}"),
            ("{dir}/plot.bogus", "bogus"),
        ],
        "--dist": DIST_FILE,
        "--set": SET,
        "--scenario": NONNEG_INT,
    },
    "reproduce": {
        "--out": OUT_DIR,
        "--seeds": POS_INT,
        "--tune-steps": POS_INT,
        "--tuned-gains": [
            ("{missing}", "{missing}"),
            ("{dir}", "{dir}"),
            ("{results_bad}", ("{results_bad}", "tuned gains")),
            ("{gains_trunc}", "{gains_trunc}"),
            (["--quick", "--tuned-gains", "{missing}"], {"--tuned-gains", "{missing}"}),
        ],
        "--dpi": ["abc", "2.5", ("29", "--dpi"), ("601", "dpi")],
        "--dtype": CHOICE,
    },
    "tune": {
        **MODEL(gains=False, td=False),
        "--payload": CHOICE,
        "--scenarios": POS_INT,
        "--heldout": POS_INT,
        "--steps": POS_INT,
        "--resample": NONNEG_INT,
        "--schedule": POS_INT,
        "--ema": ["abc", "nan", "-0.1", "1", "1.5"],
        "--method": CHOICE,
        "--seed": SEED,
        "--out": OUT_DIR,
        "--dist": DIST_FILE,
        "--set": SET,
        "--t-final": T_FINAL,
        "--td": POS_FLOAT + [("1e-9", "control steps")],
        "--objective": CHOICE,
        "--metric": CHOICE,
        "--cvar-alpha": POS_FLOAT + ["1.5"],
        "--tv-weight": NONNEG_FLOAT,
        "--tv-budget": NONNEG_FLOAT,
        "--train-substeps": NONNEG_INT + ["1001"],
        "--energy-weight": NONNEG_FLOAT,
        "--bounds": [
            "nonsense",
            ("bogus=1:2", "bogus"),
            ("lam=5:1", "lam"),
            ("lam=nan:1", "lam"),
            ("lam=-1:1", "lam"),
            ("lam=a:b", "lam"),
        ],
        "--init": [
            ("{missing}", "{missing}"),
            ("{dir}", "{dir}"),
            ("{gains_trunc}", "{gains_trunc}"),
            ("{gains_bool}", "lam"),
            ("{gains_eps0}", "eps"),
        ],
        "--lr": POS_FLOAT + [(["--method", "cma", "--lr", "0.1"], "--lr")],
        "--popsize": POS_INT + [(["--method", "adam", "--popsize", "4"], "--popsize")],
        "--budget-s": POS_FLOAT,
        "--edge": CHOICE,
        "--eval-every": POS_INT,
        "--patience": POS_INT,
        "--checkpoint-every": POS_INT,
        "--dtype": CHOICE,
        "--plot-format": CHOICE,
        "--train-sat": CHOICE,
        "--host-devices": POS_INT + [("3", "--host-devices")],
        "--check": CHOICE + [(["--check", "mujoco", "--controller", "smc"], "smctd or tdc")],
        "--check-scenarios": POS_INT
        + [
            ("2", "applies to --check mujoco"),
            (["--check", "mujoco", "--check-scenarios", "2"], "exceeds the test batch"),
        ],
        **DISTRIBUTED,
    },
    "montecarlo": {
        **MODEL(),
        "--n": POS_INT + [("1000000000000", "scenario indices")],
        "--chunk": POS_INT,
        "--dist": DIST_FILE,
        "--set": SET,
        "--seed": SEED,
        "--sat": CHOICE,
        "--t-final": T_FINAL,
        "--substeps": POS_INT,
        "--dtype": CHOICE,
        "--out": OUT_DIR,
        "--block": POS_INT,
        "--sens-n": NONNEG_INT,
        "--baseline": [
            ("{missing}", "{missing}"),
            ("{gains_trunc}", "{gains_trunc}"),
        ],
        "--host-devices": POS_INT + [("3", "--host-devices")],
        **DISTRIBUTED,
    },
    "check-tdc": {
        **MODEL(controller=False, td=False),
        "--payload": CHOICE,
        "--scenarios": POS_INT,
        "--dist": DIST_FILE,
        "--distribution": DIST_FILE[:1],  # the old name of --dist, a hidden alias
        "--gamma": NONNEG_FLOAT,
        "--nominal-mass": POS_FLOAT
        + [(["--nominal", "{robot_good}", "--nominal-mass", "30"], "--nominal-mass")],
        "--controller": [("smc", "smc")],
        "--alloc": CHOICE,
        "--sat": CHOICE,
        "--td": POS_FLOAT + [("1e-9", "control steps")],
        "--t-final": T_FINAL,
        "--substeps": POS_INT,
        "--skip": NONNEG_FLOAT + [("100", "--skip")],
        "--seed": SEED,
        "--dtype": CHOICE,
        "--out": OUT_DIR,
    },
    "export": {
        "--gains": [
            ("{missing}", "{missing}"),
            ("{dir}", "{dir}"),
            ("{gains_trunc}", "{gains_trunc}"),
            ("{gains_eps0}", "eps"),
            ("{gains_nostore}", ("{gains_nostore}", "controller")),
        ],
        "--format": CHOICE,
        "--nominal": [
            ("{missing_toml}", "{missing_toml}"),
            ("{robot_neg}", ("{robot_neg}", "m must be positive")),
        ],
        # with the base's --format yaml: refused before the file is read
        "--robot": [
            ("{missing_toml}", "--robot applies to --format mjcf, ros2_control and path only")
        ],
        "--node": ["1bad", "a//b", "a b"],
        "--header": ['a".h', "x.c", "../x.h"],
        "--torque-max": POS_FLOAT,
        "--controller": [("bogus", "bogus"), ("smc", "contradicts")],
        "--td": [
            (["--gains", "{gains_nostore}", "--controller", "smctd", f"--td={v}"], "td")
            for v in POS_FLOAT
        ]
        + [("0.2", "contradicts")],
        "--vectors": POS_INT,
        "--out": [("{dir}", "{dir}"), ("{unwritable}", UNWRITABLE)],
        "--ros-distro": CHOICE,
        "--wheels": [
            (["--format", "ros2_control", f"--wheels={v}"], "--wheels") for v in ("a", "a,")
        ],
        "--path": [(["--format", "path", "--path=bogus"], "bogus")],
        "--smooth": POS_FLOAT,
        "--t-final": T_FINAL,
        **XACRO_FLAGS,
    },
    # its subcommands (import urdf, import path) are tested in tests/test_import_*.py
    "import": {},
    "stress": {
        **MODEL(),
        "--baseline": [
            ("{missing}", "{missing}"),
            ("{gains_trunc}", "{gains_trunc}"),
            ("{gains_eps0}", "eps"),
        ],
        "--payload": CHOICE,
        "--dist": DIST_FILE,
        "--set": SET,
        "--engine": CHOICE,
        "--scenarios": POS_INT,
        "--seed": SEED,
        "--t-final": T_FINAL,
        "--grid": [
            ("{missing_toml}", "{missing_toml}"),
            ("{dir}", "{dir}"),
            ("{grid_toml}", ("{grid_toml}", "not valid TOML")),
            ("{grid_key}", "delai"),
            ("{grid_neg}", "delay"),
            ("{grid_long}", "exceeds td"),
        ],
        "--out": OUT_DIR,
    },
}

# options that take no value (nothing bad to give them): asserted against the parser
NO_VALUE = {
    "wmr": {"--version"},
    "simulate": {"--force", "--literal", "--json", "--allow-tipping"},
    "reproduce": {"--quick", "--literal", "--tuned"},
    "tune": {
        "--resume",
        "--force",
        "--no-stress",
        "--no-actuator",
        "--tune-w",
        "--no-plots",
        "--no-progress",
        "--quiet",  # the old name of --no-progress, a hidden alias
        "--json",
        "--pareto",
        "--allow-tipping",
    },
    "montecarlo": {
        "--force",
        "--resume",
        "--no-plots",
        "--no-progress",
        "--quiet",
        "--json",
        "--allow-tipping",
    },  # fmt: skip
    "check-tdc": {"--force", "--json"},
    "export": set(),
    "stress": {"--force", "--json", "--no-progress", "--quiet", "--allow-tipping"},
    "import": set(),
}

# a cheap, valid command line per subcommand; each case appends its bad argument(s)
BASE = {
    "simulate": ["--t-final", "0.3"],
    "reproduce": ["--out", "{tmp}/repro", "--dtype", "float32"],
    "tune": [
        "--t-final",
        "0.3",
        "--scenarios",
        "1",
        "--heldout",
        "1",
        "--steps",
        "1",
        "--no-plots",
        "--quiet",
        "--no-stress",
        "--out",
        "{tmp}/tune",
    ],
    "montecarlo": [
        "--n",
        "2",
        "--chunk",
        "2",
        "--block",
        "2",
        "--sens-n",
        "0",
        "--t-final",
        "0.3",
        "--no-plots",
        "--no-progress",
        "--out",
        "{tmp}/mc",
    ],
    "check-tdc": ["--t-final", "0.3", "--scenarios", "2"],
    "export": ["--gains", "{gains_good}", "--out", "{tmp}/gains.yaml"],
    "stress": ["--t-final", "0.3", "--scenarios", "2"],
}


def _subparsers(parser):
    acts = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return acts[0].choices


def parser_options():
    """{command: (value-taking options, options without a value)} from the parser."""
    parser = cli.build_parser()
    out = {}
    for name, p in [("wmr", parser)] + list(_subparsers(parser).items()):
        val, flag = set(), set()
        for a in p._actions:
            if isinstance(a, (argparse._HelpAction, argparse._SubParsersAction)):
                continue
            opt = max(a.option_strings, key=len)
            (flag if a.nargs == 0 else val).add(opt)
        out[name] = (val, flag)
    return out


def _expand(sub, opt, case):
    """-> (id, subcommand, extra argv, expected texts)."""
    if isinstance(case, str):
        case = (case, opt)
    arg, text = case
    texts = (text,) if isinstance(text, (str, set)) else tuple(text)
    if isinstance(arg, list):
        return f"{sub} {' '.join(arg)}", sub, list(arg), texts
    return f"{sub} {opt}={arg}", sub, [f"{opt}={arg}"], texts


def _distinct_cases(table) -> list:
    """The CLI cases, each distinct one once: an option whose bad values are the same on
    several subcommands (one shared converter, e.g. ``--td`` or ``--seed``) has all of
    them on its first subcommand and one on each other, which proves that subcommand
    validates it before any work."""
    seen, out = set(), []
    for sub, opts in table.items():
        for opt, cases in opts.items():
            key = (opt, repr(cases))
            out += [_expand(sub, opt, c) for c in ([_telling(cases)] if key in seen else cases)]
            seen.add(key)
    return out


def _telling(cases):
    """The case that proves a subcommand uses the shared validator: the first whose value
    is a well-formed number (so a plain ``type=float`` or ``int`` would accept it), else
    the first."""

    def numeric(c):
        arg = c if isinstance(c, str) else c[0]
        try:
            float(arg)
            return True
        except (TypeError, ValueError):
            return False

    return next((c for c in cases if numeric(c)), cases[0])


CLI_CASES = _distinct_cases(CLI_TABLE)
EXTRA_CLI_CASES = [  # not about one option
    ("unknown command", ["fly"], ("fly",)),
    ("unknown option", ["simulate", "--frobnicate"], ("--frobnicate",)),
    ("montecarlo without --n", ["montecarlo"], ("--n",)),
    ("export without --gains", ["export"], ("--gains",)),
    ("reproduce without --out", ["reproduce"], ("--out",)),
    (  # a payload range ahead of Drishti's axle tips it at rest: refused, the corner named
        "tune tipping --set",
        ["tune", "--t-final", "0.3", "--set", "payload_px=0.1:0.3", "--out", "{tmp}/r"],
        ("--set", "--allow-tipping", "tip the robot over at rest", "outside the support polygon"),
    ),
    (
        "montecarlo tipping --set",
        ["montecarlo", "--n", "2", "--set", "payload_px=0.1:0.3", "--out", "{tmp}/m"],
        ("tip the robot over at rest",),
    ),
]


def _fmt(s, F, tmp):
    return s.format(tmp=tmp, **F)


def _check_rejected(argv, texts, F, tmp_path, capsys):
    argv = [_fmt(a, F, tmp_path) for a in argv]
    try:
        rc, out, err = run_cli(argv, capsys)
    except ReachedWork:
        pytest.fail(f"{argv}: accepted up to the simulation/tuning (not validated up front)")
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2, f"{argv}: exit {rc}, stderr {err[-800:]!r}"
    assert "Traceback" not in err, err
    assert len(lines) == 1, f"{argv}: {len(lines)} lines on stderr: {err[-800:]!r}"
    for t in texts:  # each must appear; a set: one of them
        alts = [_fmt(x, F, tmp_path) for x in (sorted(t) if isinstance(t, set) else [t])]
        assert any(x in lines[0] for x in alts), f"{argv}: {lines[0]!r} does not name {t!r}"


@pytest.mark.parametrize(
    "sub,argv_extra,texts", [c[1:] for c in CLI_CASES], ids=[c[0] for c in CLI_CASES]
)
def test_cli_bad_value_exits_2_with_one_named_line(
    sub, argv_extra, texts, F, tmp_path, capsys, tripwire
):
    _check_rejected([sub] + BASE[sub] + argv_extra, texts, F, tmp_path, capsys)


@pytest.mark.parametrize(
    "argv,texts", [c[1:] for c in EXTRA_CLI_CASES], ids=[c[0] for c in EXTRA_CLI_CASES]
)
def test_cli_bad_command_line(argv, texts, F, tmp_path, capsys, tripwire):
    _check_rejected(argv, texts, F, tmp_path, capsys)


@pytest.mark.parametrize("sub", sorted(BASE))
def test_cli_base_command_line_is_good(sub, F, tmp_path, capsys, tripwire):
    """The base command lines are valid: they reach the work (the tripwire), or for export
    finish, so a bad case's exit 2 comes from its bad value."""
    argv = [_fmt(a, F, tmp_path) for a in [sub] + BASE[sub]]
    if sub == "export":
        rc, out, err = run_cli(argv, capsys)
        assert rc == 0, err
        return
    with pytest.raises(ReachedWork):
        run_cli(argv, capsys)


def test_cli_table_covers_every_option():
    """Every value-taking option of every subcommand has a bad case; the options without a
    value are the ones listed in NO_VALUE."""
    opts = parser_options()
    assert set(opts) == set(CLI_TABLE) | {"wmr"}, "a subcommand without a CLI_TABLE entry"
    assert opts["wmr"][0] == set()
    for sub, (val, flag) in opts.items():
        if sub == "wmr":
            assert flag == NO_VALUE["wmr"]
            continue
        assert set(CLI_TABLE[sub]) == val, (
            f"wmr {sub}: options without a bad case {sorted(val - set(CLI_TABLE[sub]))}, "
            f"stale entries {sorted(set(CLI_TABLE[sub]) - val)}"
        )
        assert flag == NO_VALUE[sub], f"wmr {sub}: flags {sorted(flag)}"
        assert all(CLI_TABLE[sub][o] for o in val)


# ============================================================================= files
def _toml(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float) and math.isnan(v):
        return "nan"
    if isinstance(v, float) and math.isinf(v):
        return "inf" if v > 0 else "-inf"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    raise TypeError(v)


class _Missing:
    """The "delete this key" marker (a fixed repr: test ids must be the same in every
    pytest-xdist worker)."""

    def __repr__(self):
        return "MISSING"


MISSING = _Missing()
NAN, INF = float("nan"), float("inf")


def _cases(field, values, text=None):
    """(field, value, expected text) for each value; the text defaults to the field."""
    return [(field, v, text or field) for v in values]


# ------------------------------------------------------------------------- gains JSON
def gains_fields():
    """The keys of a schema-1 gains file: what the library writes, plus the run settings
    and the nominal model that readers take from it (simulate, montecarlo, export)."""
    doc = wmr_jax.io.gains_to_dict(wmr_jax.gains(), controller="smctd", td=0.1, path="circle")
    return set(doc) | {"sat", "alloc", "nominal", "tv_reference"}


def _gains_doc():
    doc = wmr_jax.io.gains_to_dict(wmr_jax.gains(), controller="smctd", td=0.1, path="circle")
    doc.update(sat="hard", alloc="weighted", nominal=wmr_jax.RobotParams.drishti().to_dict())
    return doc


GAINS_CASES = (
    _cases("lam", ["fast", True, NAN, -1.0, [1.0, 2.0, 3.0], MISSING, None, {"a": 1}])
    + _cases("psi", ["x", [True] * 5, NAN, -0.1, [1.0, 2.0], MISSING])
    + _cases("eps", ["x", False, NAN, 0.0, INF, MISSING])
    + _cases("w", ["x", True, [1.0, NAN, 0, 0, 0], -1.0, [0.0, 0.0, 1.0, 1.0, 1.0]])
    + _cases("schema", ["1", True, 2, -1, 1.5])
    + _cases("controller", [5, True, ["smctd"]])
    + _cases("td", ["0.1", True, 0.0, -0.1, NAN, INF])
    + _cases("coordinates", [["x", "y"], 5])
    + _cases("units", [5, {"lam": "furlong"}])
    + _cases("path", [5, True])
    + _cases("sat", ["soft", 5])
    + _cases("alloc", ["pinv", 5])
    + _cases(
        "nominal", [{"m": -35.0}, 5, {**wmr_jax.RobotParams.drishti().to_dict(), "mass": 35.0}]
    )
    + _cases(  # wmr tune --init: the chatter budget's reference gains of the run
        "tv_reference",
        [5, {"lam": 2.0}, {"lam": "x", "psi": 0.5, "eps": 0.5}, {"lam": -1, "psi": 1, "eps": 1}],
    )
)
# keys only readers beyond load_gains_file interpret: tried through wmr_jax.io.export
GAINS_VIA_EXPORT = {"sat", "alloc", "nominal"}
GAINS_FILE_CASES = [  # (id, bytes, text)
    ("truncated", b'{"lam": [2, 2, 2, 2, 2], "psi": [0.5', "not valid JSON"),
    ("empty", b"", "not valid JSON"),
    ("binary", b"\x00\x01garbage", "{file}"),
    ("not UTF-8", NOT_UTF8 + b'{"lam": 2}', "UTF-8"),
    ("not an object", b"[1, 2, 3]", "JSON object"),
    ("deeply nested", b"[" * 100000, "{file}"),
    ("NaN literal", b'{"lam": NaN, "psi": 0.5, "eps": 0.5}', "lam"),
]


def _load_gains_case(path, field):
    if field in GAINS_VIA_EXPORT:
        from wmr_jax.io.export import export_gains_file

        return export_gains_file(path, "yaml", n=1)
    if field == "tv_reference":  # read by wmr tune --init
        return wmr_jax.io.tv_reference(wmr_jax.io.load_gains_file(path)[1], path)
    return wmr_jax.io.load_gains_file(path)


@pytest.mark.parametrize(
    "field,value,text", GAINS_CASES, ids=[f"{c[0]}={c[1]!r}"[:60] for c in GAINS_CASES]
)
def test_gains_file_bad_field(field, value, text, tmp_path):
    doc = _gains_doc()
    if value is MISSING:
        del doc[field]
    else:
        doc[field] = value
    f = _write(tmp_path / "g.json", json.dumps(doc))
    with pytest.raises(ValueError) as e:
        _load_gains_case(f, field)
    assert text in str(e.value), str(e.value)


def test_gains_base_document_is_good(tmp_path):
    f = _write(tmp_path / "g.json", json.dumps(_gains_doc()))
    wmr_jax.io.load_gains_file(f)
    from wmr_jax.io.export import export_gains_file

    assert "lam" in export_gains_file(f, "yaml", n=1)


# ------------------------------------------------------------------ distribution TOML
def _toml_file_cases(broken: bytes, good: bytes) -> list:
    """The cases every TOML reader names the file in: not TOML (``broken``), and the
    bytes of a ``good`` file behind a byte that is not UTF-8."""
    return [("not TOML", broken, "not valid TOML"), ("not UTF-8", NOT_UTF8 + good, "{file}")]


def dist_fields():
    return {f.name for f in dataclasses.fields(D.Distribution)}


# every declared quantity's own bad values (Quantity.bad_values), then the cases a
# declaration cannot state (a wheel radius (1 + err) r <= 0, an infinite horizon)
DIST_CASES = (
    [c for q in D.QUANTITIES for c in _cases(q.name, q.bad_values())]
    + _cases("base", [5, "moon", True])
    + _cases("wheel_radius_err", [[-1.5, -1.2]])
    + _cases("t_final", [INF])
)
DIST_FILE_CASES = [  # (id, bytes, text)
    *_toml_file_cases(b"payload_mass = [0, \n", b"step_prob = 0.5\n"),
    ("unknown key", b"payload_mas = [0, 1]\n", "payload_mas"),
    ("unknown key in table", b"[distribution]\nstep_probability = 0.5\n", "step_probability"),
    ("distribution not a table", b"distribution = 5\n", "table"),
    (
        "keys outside the [distribution] table",
        b"step_prob = 2.0\n[distribution]\nslip_prob = 0.1\n",
        "step_prob",
    ),
]


@pytest.mark.parametrize(
    "field,value,text", DIST_CASES, ids=[f"{c[0]}={c[1]!r}" for c in DIST_CASES]
)
def test_distribution_file_bad_field(field, value, text, tmp_path):
    for body in (f"{field} = {_toml(value)}\n", f"[distribution]\n{field} = {_toml(value)}\n"):
        f = _write(tmp_path / "d.toml", body)
        with pytest.raises(ValueError) as e:
            D.from_toml(f)
        assert text in str(e.value), str(e.value)


# -------------------------------------------------------------------------- robot TOML
def robot_fields():
    return set(RF.FIELD_KEYS) | set(RF.PHYSICAL_KEYS) | set(RF.TEXT_KEYS)


PHYSICAL = dict(
    mass=35.0,
    com_x=-0.05,
    com_y=0.0,
    inertia_com=1.779,
    wheel_inertia=0.0069,
    rotor_inertia=1.42e-5,
    gear_ratio=91.0,
    wheel_radius=0.096,
    track_width=0.414,
    point_offset=0.1,
    caster_x=-0.374,
    name="drishti",
    notes="estimates",
)


def _robot_base(form):
    if form == "field":
        return {**wmr_jax.RobotParams.drishti().to_dict(), "name": "drishti", "notes": "x"}
    return dict(PHYSICAL)


_NUM_BAD = ["abc", True, NAN, INF]
ROBOT_CASES = (  # (form, key, value, text)
    [
        ("field", k, v, k)
        for k in RF.FIELD_KEYS
        for v in _NUM_BAD + [MISSING]
        if not (v is MISSING and k == "K_y")
    ]
    + [("field", k, -1.0, k) for k in ("m", "I", "Iw", "b", "r", "d")]
    + [("field", k, 0.0, k) for k in ("m", "I", "Iw", "b", "r")]
    + [
        ("field", "K", 50.0, "K"),
        ("field", "K_y", 50.0, "K_y"),
        ("field", "I", 0.5, "positive definite"),
    ]
    + [("physical", q.name, v, q.name) for q in RF.BODY for v in q.bad_values()]
    + [("physical", q.name, MISSING, q.name) for q in RF.BODY if q.required]
    + [
        ("physical", "com_x", 0.3, "com_x"),
        ("physical", "com_y", 0.3, "com_y"),
        ("physical", "caster_x", 0.0, "caster_x"),
        ("physical", "gear_ratio", MISSING, "rotor_inertia"),
    ]
    + [
        (form, k, v, k)
        for form in ("field", "physical")
        for k in RF.TEXT_KEYS
        for v in (5, True, ["a"])
    ]
    + [
        ("field", "mass", 35.0, "mixes"),
        ("field", "weight", 35.0, "weight"),
        ("physical", "Mass", 35.0, "Mass"),
    ]
)


def _robot_doc(form, key, value, table="robot"):
    t = _robot_base(form)
    if value is MISSING:
        del t[key]
    else:
        t[key] = value
    return f"[{table}]\n" + "".join(f"{k} = {_toml(v)}\n" for k, v in t.items())


@pytest.mark.parametrize(
    "form,key,value,text",
    ROBOT_CASES,
    ids=[f"{c[0]}:{c[1]}={c[2] if c[2] is not MISSING else 'MISSING'!r}" for c in ROBOT_CASES],
)
def test_robot_file_bad_key(form, key, value, text, tmp_path):
    for table in ("robot", "nominal"):
        f = _write(tmp_path / "r.toml", _robot_doc(form, key, value, table))
        with pytest.raises(ValueError) as e:
            wmr_jax.RobotParams.from_toml(f, table=table)
        msg = str(e.value)
        assert text in msg and f in msg and f"[{table}]" in msg, msg


ROBOT_FILE_CASES = [  # (id, bytes, table, text)
    ("no [robot] table", b"[nominal]\nm = 35.0\n", "robot", "[robot]"),
    ("no [nominal] table", _robot_toml().encode(), "nominal", "[nominal]"),
    ("robot not a table", b"robot = 5\n", "robot", "robot must be a table"),
    ("not TOML", b"[robot\nm = 1\n", "robot", "not valid TOML"),
    ("not UTF-8", NOT_UTF8 + _robot_toml().encode(), "robot", "UTF-8"),
    ("empty table", b"[robot]\n", "robot", "missing key"),
]


@pytest.mark.parametrize(
    "content,table,text", [c[1:] for c in ROBOT_FILE_CASES], ids=[c[0] for c in ROBOT_FILE_CASES]
)
def test_robot_file_bad_file(content, table, text, tmp_path):
    f = _write(tmp_path / "r.toml", content)
    with pytest.raises(ValueError) as e:
        wmr_jax.RobotParams.from_toml(f, table=table)
    assert text in str(e.value) and f in str(e.value), str(e.value)


def test_robot_base_tables_are_good(tmp_path):
    for form in ("field", "physical"):
        t = _robot_base(form)
        f = _write(
            tmp_path / "r.toml", "[robot]\n" + "".join(f"{k} = {_toml(v)}\n" for k, v in t.items())
        )
        wmr_jax.RobotParams.from_toml(f)


# ---------------------------------------------------------------------------- path CSV
PATH_COLUMNS = ("t", "x", "y")  # the header from_csv requires (test_path_csv_base_is_good)


def _csv_rows():
    return [[float(v) for v in ln.split(",")] for ln in _circle_csv().splitlines()[1:]]


def _csv(rows, header="t,x,y"):
    return header + "\n" + "".join(",".join(str(v) for v in r) + "\n" for r in rows)


def _set(col, row, value):
    rows = _csv_rows()
    rows[row][PATH_COLUMNS.index(col)] = value
    return _csv(rows)


PATH_CASES = (  # (column or "file", content, text)
    [(c, _set(c, 5, v), c) for c in PATH_COLUMNS for v in ("abc", "nan", "inf", "")]
    + [("t", _set("t", 5, 0.5), "t must increase"), ("t", _set("t", 5, 1.0), "t must increase")]
    # a spike: the first place the spline cannot be followed (a swing back or the speed)
    + [("x", _set("x", 5, 50.0), ("speed", "cusp")), ("y", _set("y", 5, -50.0), ("speed", "cusp"))]
    + [
        (c, _csv([r for i, r in enumerate(_csv_rows())], h), "header")
        for c, h in (("t", "x,y"), ("x", "t,y,z"), ("y", "t,x,x"), ("t", "t,time,x,y"))
    ]
    + [
        ("file", _csv(_csv_rows()[:3]), "at least 4"),
        ("file", _csv(_csv_rows()) + "99,1\n", "expected 3 values"),
        ("file", "", "empty"),
        ("file", "# only a comment\n\n", "empty"),
        ("file", _csv([[float(i), 0.0, 0.0] for i in range(6)]), "speed"),  # a stop
        ("file", _csv([[0, 0, 0], [1, 1, 0], [2, 2, 0], [3, 1, 0], [4, 0, 0]]), "path file"),
        (
            "file",
            _csv([[0.1 * i, 0.05 * math.cos(i), 0.05 * math.sin(i)] for i in range(60)]),
            "path file",
        ),  # tight turns
        ("file", NOT_UTF8 + b"t,x,y\n", "UTF-8"),
    ]
)


@pytest.mark.parametrize(
    "col,content,text", PATH_CASES, ids=[f"{c[0]}:{i}" for i, c in enumerate(PATH_CASES)]
)
def test_path_csv_bad_value(col, content, text, tmp_path):
    f = _write(tmp_path / "p.csv", content)
    with pytest.raises(ValueError) as e:
        wmr_jax.paths.from_csv(f)
    msg = str(e.value)
    assert any(x in msg for x in ((text,) if isinstance(text, str) else text)) and f in msg, msg


def test_path_csv_base_is_good(tmp_path):
    p = wmr_jax.paths.from_csv(_write(tmp_path / "p.csv", _csv(_csv_rows())))
    assert p.t_final == pytest.approx(12.0)
    # the columns may come in any order, the header names them
    rows = [[r[2], r[0], r[1]] for r in _csv_rows()]
    wmr_jax.paths.from_csv(_write(tmp_path / "q.csv", _csv(rows, "y,t,x")))


# ---------------------------------------------------------------------- stress grid TOML
def stress_fields():
    return {f.name for f in dataclasses.fields(stress_study.Stress)}


STRESS_CASES = (  # (field, value, text)
    _cases("name", [5, "", True, MISSING])
    + [c for k in ("delay", "tau_lag") for c in _cases(k, ["abc", True, NAN, INF, -0.01])]
    + [
        c
        for k in ("nominal_scale", "gains_scale")
        for c in _cases(k, ["abc", False, NAN, INF, 0.0, -1.0])
    ]
    + [("unknown", 1.0, "unknown")]
)
STRESS_FILE_CASES = [  # (id, bytes, text)
    *_toml_file_cases(b"[[stress]\n", b'[[stress]]\nname = "a"\n'),
    ("no stress tables", b"", "[[stress]]"),
    ("stress not tables", b"stress = 5\n", "[[stress]]"),
    ("stress empty", b"stress = []\n", "[[stress]]"),
    ("stress item not a table", b"stress = [5]\n", "not a table"),
    ("unknown top-level key", b'grid = 1\n[[stress]]\nname = "a"\n', "grid"),
]


@pytest.mark.parametrize(
    "field,value,text",
    STRESS_CASES,
    ids=[f"{c[0]}={c[1] if c[1] is not MISSING else 'MISSING'!r}" for c in STRESS_CASES],
)
def test_stress_grid_bad_field(field, value, text, tmp_path):
    t = {"name": "point", "delay": 0.01, "tau_lag": 0.01, "nominal_scale": 1.1, "gains_scale": 0.9}
    if value is MISSING:
        del t[field]
    else:
        t[field] = value
    body = '[[stress]]\nname = "ok"\n\n[[stress]]\n' + "".join(
        f"{k} = {_toml(v)}\n" for k, v in t.items()
    )
    f = _write(tmp_path / "g.toml", body)
    with pytest.raises(ValueError) as e:
        stress_study.load_grid(f)
    assert text in str(e.value), str(e.value)


def test_stress_grid_base_is_good(tmp_path):
    f = _write(
        tmp_path / "g.toml",
        '[[stress]]\nname = "a"\ndelay = 0.01\ntau_lag = 0.02\n'
        "nominal_scale = 1.2\ngains_scale = 0.8\n",
    )
    assert stress_study.load_grid(f)[0].tau_lag == 0.02


# ------------------------------------------------------------ every file reader, alike
# name -> (reader, file name ending, start of its message for an unreadable file, whether
# its messages about the content name the file)
READERS = {
    "gains": (wmr_jax.io.load_gains_file, ".json", "cannot read gains file", True),
    "distribution": (D.from_toml, ".toml", "cannot read distribution file", False),
    "robot": (wmr_jax.RobotParams.from_toml, ".toml", "cannot read robot file", True),
    "path": (wmr_jax.paths.from_csv, ".csv", "cannot read path file", True),
    "stress": (stress_study.load_grid, ".toml", "cannot read stress grid", True),
    "checkpoint": (ckpt.load, ".npz", "cannot read checkpoint", True),
}
BAD_FILE_CASES = [  # (reader, id, bytes, text)
    *(("gains", *c) for c in GAINS_FILE_CASES),
    *(("distribution", *c) for c in DIST_FILE_CASES),
    *(("stress", *c) for c in STRESS_FILE_CASES),
]


@pytest.mark.parametrize("reader", READERS)
def test_file_missing_or_directory(reader, tmp_path):
    load, ext, text, _ = READERS[reader]
    (tmp_path / ("d" + ext)).mkdir()
    for f in (str(tmp_path / ("nope" + ext)), str(tmp_path / ("d" + ext))):
        with pytest.raises(ValueError, match=text) as e:
            load(f)
        assert f in str(e.value)


@pytest.mark.parametrize(
    "reader,content,text",
    [(c[0], *c[2:]) for c in BAD_FILE_CASES],
    ids=[f"{c[0]}: {c[1]}" for c in BAD_FILE_CASES],
)
def test_file_bad_content(reader, content, text, tmp_path):
    load, ext, _, names_file = READERS[reader]
    f = _write(tmp_path / ("bad" + ext), content)
    with pytest.raises(ValueError) as e:
        load(f)
    msg = str(e.value)
    assert text.format(file=f) in msg and (f in msg or not names_file), msg


# -------------------------------------------------------------------------- checkpoint
class _Dummy:
    """A tuner without simulations, for the harness's own checkpoint arrays (meta, h_*)."""

    class cfg:
        gradient = True

    def init(self, z0):
        return {"z": np.asarray(z0, float)}

    def step(self, state, k):
        z = state["z"] + 0.1
        return {"z": z}, StepInfo(z, float(np.sum(z**2)), 1.0, 1, 1, 0)

    def to_arrays(self, state):
        return {"z": state["z"]}

    def from_arrays(self, d, z0):
        return {"z": np.asarray(d["z"], float).reshape(np.shape(z0))}


META = {"run": "bad-inputs"}
STEPS = 2


def _param():
    from tuning.tuners import Bounds, Parameterization

    return Parameterization("smctd", False, Bounds(), wmr_jax.gains())


def _z0():
    p = _param()
    return np.asarray(p.from_gains(p.base))


def _method(name):
    """A real tuner of ``name`` built on a context without a problem (no simulations)."""
    from types import SimpleNamespace

    from tuning import tuners

    hyper = {"popsize": 4} if name in ("cma", "random", "grid") else {}
    ctx = Context(None, None, _param(), SimpleNamespace(n=1), STEPS, 0)
    return tuners.get(name, **hyper).build(ctx), ctx


def _harness(out, resume=False, method=None, ctx=None):
    ctx = ctx or Context(None, None, None, None, STEPS, 0)
    return harness.run(
        method or _Dummy(),
        ctx,
        Stopping(steps=STEPS, eval_every=1, checkpoint_every=1),
        _z0(),
        lambda z: float(np.sum(np.asarray(z) ** 2)),
        out_dir=str(out),
        resume=resume,
        meta=META,
        progress=False,
    )


def _harness_arrays():
    """meta and the h_* arrays, as the harness writes them (a finished 2-step run)."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        _harness(d)
        good = load_npz(os.path.join(d, ckpt.FILENAME))
    return {k: v for k, v in good.items() if not k.startswith("m_")}


def _method_arrays(name):
    m, _ = _method(name)
    return {f"m_{k}": np.asarray(v) for k, v in m.to_arrays(m.init(_z0())).items()}


HARNESS_ARRAYS = _harness_arrays()


def _method_names():
    from tuning.tuners import METHODS

    return tuple(
        m
        for m in METHODS  # cma is an optional package
        if m != "cma" or importlib.util.find_spec("cma") is not None
    )


METHOD_NAMES = _method_names()


def checkpoint_fields():
    """(method, array) pairs of a checkpoint: the harness's arrays, for every method, and
    each method's own state arrays."""
    return {("*", k) for k in HARNESS_ARRAYS} | {
        (m, k) for m in METHOD_NAMES for k in _method_arrays(m)
    }


_STRING, _SHAPE = np.array("abc"), np.zeros((2, 7, 3))
_SEMANTIC = {  # bad values of the right type
    "h_k_next": [np.array(-1), np.array(STEPS + 5)],
    "h_since": [np.array(-1)],
    "h_elapsed": [np.array(-1.0), np.array(np.nan)],
    "h_best_val": [np.array(np.nan)],
    "h_best_z": [np.full(_z0().shape, np.nan), np.zeros(_z0().size + 1)],
    "h_stop": [np.array("bogus")],
    "h_history": [np.zeros((STEPS, 3))],
    "m_best_z": [np.full(_z0().shape, np.nan), np.zeros(_z0().size + 1)],
    "m_z": [np.full(_z0().shape, np.nan)],
}


def _checkpoint_cases():
    """(method, key, replacement or MISSING) for every checkpoint array."""
    cases = [("*", "meta", MISSING)]
    for method, key in sorted(checkpoint_fields()):
        if key == "meta":
            continue
        if key.startswith("h_c_"):
            extra = [np.array(-1)]
        else:
            extra = _SEMANTIC.get(key, [])
        cases += [(method, key, b) for b in [MISSING, _STRING, _SHAPE] + extra]
    return cases


CHECKPOINT_CASES = _checkpoint_cases()


def _resume_with(tmp_path, arrays, name="*"):
    out = tmp_path / "run"
    out.mkdir(exist_ok=True)
    save_npz(str(out / ckpt.FILENAME), arrays)
    if name == "*":
        return _harness(out, resume=True)
    m, ctx = _method(name)
    return _harness(out, resume=True, method=m, ctx=ctx)


def _good_arrays(name):
    if name == "*":
        return dict(HARNESS_ARRAYS, m_z=_z0())
    return dict(HARNESS_ARRAYS, **_method_arrays(name))


@pytest.mark.parametrize("name", ("*",) + METHOD_NAMES)
def test_checkpoint_good_resumes(name, tmp_path):
    r = _resume_with(tmp_path, _good_arrays(name), name)
    assert r.history.shape[0] == STEPS and r.stop_reason == "steps"


@pytest.mark.parametrize(
    "name,key,bad",
    CHECKPOINT_CASES,
    ids=[
        f"{n}:{k}:{'MISSING' if b is MISSING else f'{b.dtype}{b.shape}'}:{i}"
        for i, (n, k, b) in enumerate(CHECKPOINT_CASES)
    ],
)
def test_checkpoint_bad_array(name, key, bad, tmp_path):
    arrays = _good_arrays(name)
    if bad is MISSING:
        del arrays[key]
    else:
        arrays[key] = bad
    path = str(tmp_path / "run" / ckpt.FILENAME)
    try:
        _resume_with(tmp_path, arrays, name)
    except ValueError as e:
        msg = str(e)
    except Exception as e:  # noqa: BLE001 (the finding: not a ValueError)
        pytest.fail(f"{type(e).__name__} instead of ValueError: {e}")
    else:
        pytest.fail(f"checkpoint with bad {key} was accepted")
    assert "checkpoint" in msg and (path in msg or key[2:] in msg), msg


CHECKPOINT_FILE_CASES = [  # (id, bytes or callable(path), text)
    ("empty", b"", "unreadable"),
    ("text", b"not an npz archive\n", "unreadable"),
    ("truncated", "truncated", "unreadable"),
    ("no meta", "nometa", "no meta"),
    ("meta not JSON", "badmeta", "bad meta"),
    ("pickled object array", "pickle", "unreadable"),
]


def _checkpoint_bytes(kind, good_path):
    import io

    data = open(good_path, "rb").read()
    if kind == "truncated":
        return data[: len(data) // 2]
    buf = io.BytesIO()
    if kind == "nometa":
        np.savez(buf, h_k_next=np.array(1))
    elif kind == "badmeta":
        np.savez(buf, meta=np.array("{not json"))
    elif kind == "pickle":
        np.savez(buf, meta=np.array([{"a": 1}], dtype=object))
    return buf.getvalue()


@pytest.mark.parametrize(
    "content,text",
    [c[1:] for c in CHECKPOINT_FILE_CASES],
    ids=[c[0] for c in CHECKPOINT_FILE_CASES],
)
def test_checkpoint_bad_file(content, text, tmp_path):
    good = str(tmp_path / "good.npz")
    save_npz(good, _good_arrays("*"))
    if isinstance(content, str):
        content = _checkpoint_bytes(content, good)
    f = _write(tmp_path / ckpt.FILENAME, content)
    with pytest.raises(ValueError) as e:
        ckpt.load(f)
    assert text in str(e.value) and f in str(e.value), str(e.value)


def test_checkpoint_of_another_run_is_refused(tmp_path):
    arrays = dict(_good_arrays("*"), meta=np.array(json.dumps({"run": "other"})))
    with pytest.raises(ValueError, match="different run"):
        _resume_with(tmp_path, arrays)


# ------------------------------------------------------------------- Monte-Carlo chunks
def chunk_fields():
    """The arrays of a finished chunk (tuning/studies/mc_program.py compile_chunk): the
    metrics, status, t_fail, index, the drawn parameters, and the study's identity."""
    return (
        set(mc_outputs.METRIC_KEYS)
        | {"status", "t_fail", "index", "identity"}
        | {"param_" + k for k in D.TABLE_KEYS}
    )


IDENT = "0123456789abcdef"
CHUNK_START, CHUNK_COUNT = 8, 4


def _good_chunk():
    n = CHUNK_COUNT
    d = {k: np.linspace(1.0, 2.0, n) for k in chunk_fields()}
    d.update(
        status=np.zeros(n, np.int32),
        index=np.arange(CHUNK_START, CHUNK_START + n, dtype=np.uint32),
        t_fail=np.full(n, np.inf),
        identity=np.array(IDENT),
    )
    return d


def _chunk_cases():
    cases = []
    for k in sorted(chunk_fields()):
        cases.append((k, MISSING))
        if k == "identity":
            cases += [(k, np.array("fedcba9876543210")), (k, np.array(7))]
            continue
        cases.append((k, np.zeros(CHUNK_COUNT + 1)))  # wrong length
    cases += [
        ("index", np.arange(CHUNK_COUNT, dtype=np.uint32)),  # another chunk's
        ("index", np.arange(CHUNK_START, CHUNK_START + CHUNK_COUNT)[::-1].copy()),
        ("status", np.array(["abc"] * CHUNK_COUNT)),  # not numbers
        ("avg_path_err_mm", np.array(["abc"] * CHUNK_COUNT)),
        ("status", np.full(CHUNK_COUNT, 99, np.int32)),
    ]  # no such status
    return cases


CHUNK_CASES = _chunk_cases()


def _load_chunk(path):
    return mc_chunks.load_chunk(path, CHUNK_START, CHUNK_COUNT, IDENT)


def test_chunk_good_is_used(tmp_path):
    f = str(tmp_path / "chunk.npz")
    save_npz(f, _good_chunk())
    d = _load_chunk(f)
    assert d is not None and set(d) == chunk_fields() - {"identity"}


@pytest.mark.parametrize(
    "key,bad",
    CHUNK_CASES,
    ids=[
        f"{k}:{'MISSING' if b is MISSING else f'{b.dtype}{b.shape}'}:{i}"
        for i, (k, b) in enumerate(CHUNK_CASES)
    ],
)
def test_chunk_bad_array_is_recomputed(key, bad, tmp_path):
    d = _good_chunk()
    if bad is MISSING:
        del d[key]
    else:
        d[key] = bad
    f = str(tmp_path / "chunk.npz")
    save_npz(f, d)
    assert _load_chunk(f) is None, f"chunk with bad {key} was trusted"


@pytest.mark.parametrize("kind", ["empty", "text", "truncated", "directory", "pickle"])
def test_chunk_bad_file_is_recomputed(kind, tmp_path):
    f = tmp_path / "chunk.npz"
    save_npz(str(f), _good_chunk())
    data = f.read_bytes()
    f.unlink()
    if kind == "directory":
        f.mkdir()
    elif kind == "pickle":
        import io

        buf = io.BytesIO()
        np.savez(buf, **dict(_good_chunk(), status=np.array([{"a": 1}] * 4, dtype=object)))
        f.write_bytes(buf.getvalue())
    else:
        f.write_bytes({"empty": b"", "text": b"chunk\n", "truncated": data[: len(data) // 2]}[kind])
    assert _load_chunk(str(f)) is None


# ============================================================================== counts
def _count(fields, cases, field_of, file_cases, n_more):
    """(a format's fields, those with a bad case, its bad cases: the field cases, the file
    cases and ``n_more`` others)."""
    return fields, {field_of(c) for c in cases}, len(cases) + len(file_cases) + n_more


def _file_counts():
    def first(c):
        return c[0]

    return {
        "gains JSON": _count(gains_fields(), GAINS_CASES, first, GAINS_FILE_CASES, 2),
        "distribution TOML": _count(dist_fields(), DIST_CASES, first, DIST_FILE_CASES, 2),
        "robot TOML": _count(robot_fields(), ROBOT_CASES, lambda c: c[1], ROBOT_FILE_CASES, 2),
        "path CSV": (set(PATH_COLUMNS), {c[0] for c in PATH_CASES} - {"file"}, len(PATH_CASES) + 2),
        "stress grid TOML": _count(stress_fields(), STRESS_CASES, first, STRESS_FILE_CASES, 2),
        "checkpoint": _count(
            checkpoint_fields(), CHECKPOINT_CASES, lambda c: c[:2], CHECKPOINT_FILE_CASES, 3
        ),
        "Monte-Carlo chunk": _count(chunk_fields(), CHUNK_CASES, first, (), 5),
    }


def test_every_file_field_has_a_bad_case():
    for fmt, (fields, hit, _) in _file_counts().items():
        assert fields <= hit, f"{fmt}: fields without a bad case {sorted(fields - hit)}"


def test_counts():
    """Prints the coverage (docs/reliability.md quotes it); run with -s -k counts."""
    opts = parser_options()
    n_opts = sum(len(v) for s, (v, _) in opts.items())
    n_flags = sum(len(f) for s, (_, f) in opts.items())
    lines = [
        f"CLI: {len(CLI_TABLE)} subcommands, {n_opts} value-taking options x "
        f"{len(CLI_CASES)} bad cases (+ {len(EXTRA_CLI_CASES)} command-line cases); "
        f"{n_flags} options take no value"
    ]
    for sub, cases in CLI_TABLE.items():
        lines.append(f"  wmr {sub}: {len(cases)} options, {sum(map(len, cases.values()))} cases")
    total = 0
    for fmt, (fields, _, n) in _file_counts().items():
        lines.append(f"{fmt}: {len(fields)} fields, {n} bad cases")
        total += n
    lines.append(f"files: {total} bad cases")
    print("\n" + "\n".join(lines))
    assert n_opts == len({(s, o) for s, t in CLI_TABLE.items() for o in t})


def test_bad_compile_cache_directory_exits_2_with_one_line(tmp_path, capsys, monkeypatch):
    """WMR_COMPILE_CACHE that cannot be a directory: one line."""
    blocker = tmp_path / "file"
    blocker.write_text("x")
    monkeypatch.setenv("WMR_COMPILE_CACHE", str(blocker / "cache"))
    rc, _, err = run_cli(["simulate", "--t-final", "0.3"], capsys)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and len(lines) == 1 and "compile cache" in lines[0], err
