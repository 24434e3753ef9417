"""Bad input, at the boundary: every case must raise a ValueError that names the offending
field or value (API), or exit with code 2 and one line on stderr, no traceback (CLI)."""

import importlib.util
import re
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import run_cli

import wmr_jax as W
import wmr_jax.io
from tuning import cli
from tuning.studies import tdc_check
from wmr_jax.model import distributions as TS
from wmr_jax.model import scenario as S

P = W.RobotParams.drishti()
GOOD = dict(m=35.0, K=5.25, I=2.57, Iw=0.12, d=0.1, b=0.414, r=0.096)


def rp(**kw):
    return W.RobotParams(**{**GOOD, **kw})


def sim(**kw):
    kw.setdefault("t_final", 0.3)
    return W.simulate(**kw)


def bad_scenario(**kw):
    return sim(scenario=S.nominal()._replace(**kw))


# (id, call, text the message must contain)
API_CASES = [
    ("params.m negative", lambda: rp(m=-1.0), "RobotParams.m"),
    ("params.r zero", lambda: rp(r=0.0), "RobotParams.r"),
    ("params.Iw NaN", lambda: rp(Iw=float("nan")), "RobotParams.Iw"),
    ("params.b inf", lambda: rp(b=float("inf")), "RobotParams.b"),
    ("params.d negative", lambda: rp(d=-0.1), "RobotParams.d"),
    ("params.K too big (M not PD)", lambda: rp(K=20.0), "m*I must exceed K**2"),
    ("params.m not a number", lambda: rp(m="heavy"), "RobotParams.m"),
    ("params.K None", lambda: rp(K=None), "RobotParams.K"),
    ("nominal params bad", lambda: sim(nominal=P._replace(I=-2.0)), "RobotParams.I"),
    ("gains.lam shape (4,)", lambda: W.gains(lam=[1.0, 2.0, 3.0, 4.0]), "gains.lam"),
    ("gains.psi shape (2, 3, 5)", lambda: W.gains(psi=np.ones((2, 3, 5), np.float32)), "gains.psi"),
    ("gains.eps zero", lambda: W.gains(eps=0.0), "gains.eps"),
    ("gains.lam negative", lambda: W.gains(lam=-2.0), "gains.lam"),
    ("gains.psi negative", lambda: W.gains(psi=[0.5, 0.5, -0.1, 0.5, 0.5]), "gains.psi"),
    ("gains.w NaN", lambda: W.gains(w=[1.0, float("nan"), 0.0, 0.0, 0.0]), "gains.w"),
    ("gains.w x and y both zero", lambda: W.gains(w=[0.0, 0.0, 1.0, 1.0, 1.0]), "gains.w"),
    ("gains.lam string", lambda: W.gains(lam="fast"), "gains.lam"),
    ("gains in simulate", lambda: sim(gains=W.Gains(*([jnp.ones(5)] * 3), jnp.ones(4))), "gains.w"),
    ("td zero", lambda: sim(td=0.0), "td"),
    ("td negative", lambda: sim(td=-0.1), "td"),
    ("td NaN", lambda: sim(td=float("nan")), "td"),
    ("td not a number", lambda: sim(td="fast"), "td"),
    ("substeps zero", lambda: sim(substeps=0), "substeps"),
    ("substeps float", lambda: sim(substeps=2.5), "substeps"),
    ("t_final below td", lambda: sim(t_final=0.05, td=0.1), "t_final"),
    ("t_final negative", lambda: sim(t_final=-1.0), "t_final"),
    ("div_bound zero", lambda: sim(div_bound=0.0), "div_bound"),
    ("path name", lambda: sim(path="square"), "square"),
    ("figure8 literal", lambda: sim(path="figure8", literal=True), "figure8"),
    ("controller name", lambda: sim(controller="lqr"), "lqr"),
    ("sat name", lambda: sim(sat="soft"), "soft"),
    ("alloc name", lambda: sim(alloc="pinv"), "pinv"),
    ("q0 shape", lambda: sim(q0=jnp.zeros(4)), "q0"),
    ("q0 NaN", lambda: sim(q0=jnp.full(5, jnp.nan)), "q0 must be finite"),
    ("eta0 inf", lambda: sim(eta0=jnp.asarray([jnp.inf, 0.0])), "eta0 must be finite"),
    ("path not a Path", lambda: sim(path=3), "path must be"),
    ("params not RobotParams", lambda: sim(params={"m": 35.0}), "params must be"),
    ("gains not Gains", lambda: sim(gains=(2.0, 0.5, 0.5)), "gains must be"),
    ("scenario not Scenario", lambda: sim(scenario="paper"), "scenario must be"),
    (
        "scenario tau_max in simulate",
        lambda: bad_scenario(tau_max=jnp.zeros(2)),
        "scenario.tau_max",
    ),
    (
        "scenario omega_c in simulate",
        lambda: bad_scenario(
            friction=W.model.disturbances.Friction(jnp.zeros(2), jnp.zeros(2), jnp.asarray(0.0))
        ),
        "scenario.friction.omega_c",
    ),
    ("eta0 shape", lambda: sim(eta0=jnp.zeros(3)), "eta0"),
    (
        "batched params vs scenarios",
        lambda: sim(
            params=jax.tree_util.tree_map(lambda x: jnp.stack([x, x, x]), P),
            nominal=P,
            scenario=S.stack([S.nominal(), S.nominal()]),
        ),
        "same batch size",
    ),
    (
        "batched params without nominal",
        lambda: sim(params=jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), P)),
        "batched params need nominal=",
    ),
    ("torques shape", lambda: W.simulate_open_loop(P, jnp.zeros((10, 3)), 0.01), "torques"),
    ("torques NaN", lambda: W.simulate_open_loop(P, jnp.full((10, 2), jnp.nan), 0.01), "torques"),
    ("torques 1-D", lambda: W.simulate_open_loop(P, jnp.zeros(10), 0.01), "torques"),
    ("open-loop dt zero", lambda: W.simulate_open_loop(P, jnp.zeros((10, 2)), 0.0), "dt"),
    (
        "qdot0 violates constraints",
        lambda: W.simulate_open_loop(
            P, jnp.zeros((3, 2)), 0.01, qdot0=jnp.asarray([1.0, 1.0, 0, 0, 0])
        ),
        "qdot0",
    ),
    ("payload preset name", lambda: S.preset("heavy"), "heavy"),
    (
        "scenario.tau_max negative",
        lambda: S.validate(S.nominal()._replace(tau_max=jnp.full(2, -1.0))),
        "scenario.tau_max",
    ),
    (
        "scenario friction negative",
        lambda: S.validate(
            S.nominal()._replace(
                friction=W.model.disturbances.Friction(
                    jnp.full(2, -0.5), jnp.zeros(2), jnp.asarray(0.05)
                )
            )
        ),
        "scenario.friction.viscous",
    ),
    (
        "scenario slip kappa >= 1",
        lambda: S.validate(
            S.nominal()._replace(
                slip=W.model.disturbances.Slip.off()._replace(kappa_r=jnp.full(4, 1.5))
            )
        ),
        "scenario.slip.kappa_r",
    ),
    (
        "scenario payload NaN mass",
        lambda: S.validate(
            S.nominal()._replace(payload=W.model.payload.none()._replace(mass=jnp.full(8, jnp.nan)))
        ),
        "scenario.payload.mass",
    ),
    ("distribution lo > hi", lambda: TS.Distribution(payload_mass=(5.0, 1.0)), "payload_mass"),
    ("distribution probability", lambda: TS.Distribution(step_prob=1.5), "step_prob"),
    ("distribution kappa >= 1", lambda: TS.Distribution(slip_kappa=(0.5, 1.5)), "slip_kappa"),
    (
        "distribution negative mass",
        lambda: TS.Distribution(payload_mass=(-1.0, 2.0)),
        "payload_mass",
    ),
    ("distribution base", lambda: TS.Distribution(base="moon"), "moon"),
    ("distribution unknown key", lambda: TS.from_dict({"payload_mas": [0, 1]}), "payload_mas"),
    ("distribution non-numeric pair", lambda: TS.from_dict({"viscous": ["a", 1]}), "viscous"),
    ("distribution t_final NaN", lambda: TS.Distribution(t_final=float("nan")), "t_final"),
    ("sample n zero", lambda: TS.sample(TS.Distribution(), jax.random.PRNGKey(0), 0), "scenarios"),
    (
        "sample n float",
        lambda: TS.sample(TS.Distribution(), jax.random.PRNGKey(0), 2.5),
        "scenarios",
    ),
    ("check-tdc gamma negative", lambda: tdc_check.check(gamma=-0.1), "gamma"),
    ("check-tdc gamma boolean", lambda: tdc_check.check(gamma=True), "gamma"),
    ("check-tdc nominal mass", lambda: tdc_check.nominal_params(-5.0), "nominal mass"),
    ("check-tdc controller", lambda: tdc_check.check(W.Problem.build(controller="smc")), "smc"),
    ("check-tdc scenarios", lambda: tdc_check.CheckBatch(n=0), "scenarios"),
    ("check-tdc payload", lambda: tdc_check.CheckBatch(payload="heavy"), "heavy"),
    ("distribution probability string", lambda: TS.Distribution(step_prob="abc"), "step_prob"),
    ("distribution t_final string", lambda: TS.Distribution(t_final="abc"), "t_final"),
    ("distribution not a table", lambda: TS.from_dict(5), "table"),
    ("distribution boolean pair", lambda: TS.from_dict({"viscous": [True, 1]}), "viscous"),
    ("sample index range", lambda: TS.check_index_range(0, 2**33), "range"),
    ("problem horizon", lambda: W.Problem.build(td=1e-9, t_final=1.0), "control steps"),
]


@pytest.mark.parametrize("call,text", [c[1:] for c in API_CASES], ids=[c[0] for c in API_CASES])
def test_api_bad_input_raises_named_value_error(call, text):
    with pytest.raises(ValueError, match=re.escape(text)):
        call()


def test_table_is_large_enough():
    assert len(API_CASES) >= 15
    assert len(CLI_CASES) >= 15


# ----------------------------------------------------------------------------------- files
def _write(path, text):
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize(
    "content,text",
    [
        ('{"lam": [2, 2, 2, 2, 2], "psi": [0.5, 0.5', "not valid JSON"),  # truncated
        ("\x00\x01garbage", "not valid JSON"),  # corrupt
        ("", "not valid JSON"),  # empty
        ("[1, 2, 3]", "expected a JSON object"),
        ('{"lam": 2, "psi": 0.5}', "missing key(s) eps"),
        ('{"lam": [2, 2, 2], "psi": 0.5, "eps": 0.5}', "5 values"),
        ('{"lam": "fast", "psi": 0.5, "eps": 0.5}', "lam must be numbers"),
        ('{"lam": 2, "psi": 0.5, "eps": -1}', "gains.eps"),
        ('{"lam": 2, "psi": 0.5, "eps": NaN}', "gains.eps"),
    ],
    ids=[
        "truncated",
        "binary",
        "empty",
        "not-object",
        "missing",
        "shape",
        "string",
        "eps<0",
        "NaN",
    ],
)
def test_bad_gains_file_clear_error(tmp_path, content, text):
    f = _write(tmp_path / "g.json", content)
    with pytest.raises(ValueError, match=re.escape(text)) as e:
        W.io.load_gains(f)
    assert f in str(e.value)


def test_gains_file_roundtrip_and_atomic_write(tmp_path):
    g = W.gains(lam=[1.0, 2.0, 3.0, 4.0, 5.0], psi=0.25)
    f = str(tmp_path / "sub" / "g.json")
    W.io.save_gains(f, g, note="x")
    back = W.io.load_gains(f)
    for a, b in zip(g, back, strict=False):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b))
    assert [p.name for p in (tmp_path / "sub").iterdir()] == ["g.json"]  # no temp files left


def test_missing_gains_file(tmp_path):
    with pytest.raises(ValueError, match="cannot read gains file"):
        W.io.load_gains(str(tmp_path / "nope.json"))


# ------------------------------------------------------------------------------------- CLI
def _have(cmd):
    mod = cli.COMMANDS.get(cmd)
    return mod is not None and importlib.util.find_spec(mod) is not None


def _files(tmp_path):
    d = {
        "trunc": _write(tmp_path / "trunc.json", '{"lam": [2, 2, 2'),
        "badeps": _write(tmp_path / "badeps.json", '{"lam": 2, "psi": 0.5, "eps": 0}'),
        "shape": _write(tmp_path / "shape.json", '{"lam": [1, 2], "psi": 0.5, "eps": 0.5}'),
        "badtoml": _write(tmp_path / "bad.toml", "payload_mass = [0, \n"),
        "badkey": _write(tmp_path / "key.toml", "[distribution]\nmass = [0, 1]\n"),
        "file": _write(tmp_path / "afile", "x"),
        "missing": str(tmp_path / "missing.json"),
        "dir": str(tmp_path / "outdir"),
        "deep": _write(tmp_path / "deep.json", "[" * 100000),
        "boolgain": _write(tmp_path / "bool.json", '{"lam": true, "psi": 0.5, "eps": 0.5}'),
        "probstr": _write(tmp_path / "p.toml", 'step_prob = "abc"\n'),
        "tfstr": _write(tmp_path / "t.toml", 't_final = "abc"\n'),
        "dist5": _write(tmp_path / "d5.toml", "distribution = 5\n"),
        "latin1": str(tmp_path / "latin1.toml"),
    }
    (tmp_path / "latin1.toml").write_bytes(b"# caf\xe9\npayload_mass = [0, 1]\n")
    return d


CLI_CASES = [
    ("simulate td zero", ["simulate", "--td", "0"], "--td"),
    ("simulate td text", ["simulate", "--td", "fast"], "--td"),
    ("simulate t-final < td", ["simulate", "--t-final", "0.05"], "t_final"),
    ("simulate substeps 0", ["simulate", "--substeps", "0"], "--substeps"),
    ("simulate path", ["simulate", "--path", "square"], "square"),
    ("simulate controller", ["simulate", "--controller", "lqr"], "lqr"),
    ("simulate payload", ["simulate", "--payload", "heavy"], "heavy"),
    ("simulate dtype", ["simulate", "--dtype", "float16"], "float16"),
    ("simulate gains missing", ["simulate", "--gains", "{missing}"], "cannot read gains file"),
    ("simulate gains truncated", ["simulate", "--gains", "{trunc}"], "not valid JSON"),
    ("simulate gains eps 0", ["simulate", "--gains", "{badeps}"], "gains.eps"),
    ("simulate gains shape", ["simulate", "--gains", "{shape}"], "5 values"),
    ("simulate figure8 literal", ["simulate", "--path", "figure8", "--literal"], "figure8"),
    ("unknown command", ["fly"], "fly"),
    ("check-tdc gamma", ["check-tdc", "--gamma", "-1"], "--gamma"),
    ("check-tdc nominal mass", ["check-tdc", "--nominal-mass", "0"], "--nominal-mass"),
    ("check-tdc scenarios", ["check-tdc", "--scenarios", "0"], "--scenarios"),
    ("check-tdc controller smc", ["check-tdc", "--controller", "smc"], "smc"),
    ("check-tdc gains truncated", ["check-tdc", "--gains", "{trunc}"], "not valid JSON"),
    ("check-tdc bad toml", ["check-tdc", "--distribution", "{badtoml}"], "not valid TOML"),
    ("check-tdc unknown dist key", ["check-tdc", "--distribution", "{badkey}"], "mass"),
    ("check-tdc out is a file", ["check-tdc", "--out", "{file}", "--t-final", "0.3"], "--out"),
    ("check-tdc t-final < td", ["check-tdc", "--t-final", "0.05"], "t_final"),
    ("check-tdc skip", ["check-tdc", "--skip", "-2"], "--skip"),
    ("simulate td tiny", ["simulate", "--t-final", "1", "--td", "1e-9"], "control steps"),
    ("simulate t-final huge", ["simulate", "--t-final", "1e9"], "control steps"),
    ("simulate seed huge", ["simulate", "--seed", "1180591620717411303424"], "--seed"),
    ("simulate gains deeply nested", ["simulate", "--gains", "{deep}"], "{deep}"),
    ("simulate gains boolean", ["simulate", "--gains", "{boolgain}"], "lam"),
    ("check-tdc prob string", ["check-tdc", "--distribution", "{probstr}"], "step_prob"),
    ("check-tdc t_final string", ["check-tdc", "--distribution", "{tfstr}"], "t_final"),
    ("check-tdc distribution 5", ["check-tdc", "--distribution", "{dist5}"], "table"),
    ("check-tdc non-UTF-8 TOML", ["check-tdc", "--distribution", "{latin1}"], "{latin1}"),
    ("check-tdc seed huge", ["check-tdc", "--seed", "-1"], "--seed"),
]
# the commands other sessions add: include them when they exist
OPTIONAL_CLI_CASES = [
    ("tune init truncated", ["tune", "--init", "{trunc}", "--out", "{dir}"], "not valid JSON"),
    ("tune td zero", ["tune", "--td", "0"], "--td"),
    ("tune bounds lo > hi", ["tune", "--bounds", "lam=5:1", "--out", "{dir}"], "bounds.lam"),
    ("tune bounds syntax", ["tune", "--bounds", "nonsense", "--out", "{dir}"], "--bounds"),
    ("tune cvar-alpha zero", ["tune", "--cvar-alpha", "0"], "--cvar-alpha"),
    ("tune method", ["tune", "--method", "sgd"], "sgd"),
    ("montecarlo n zero", ["montecarlo", "--n", "0"], "--n"),
    ("montecarlo no --n", ["montecarlo"], "--n"),
    (
        "montecarlo gains truncated",
        ["montecarlo", "--n", "2", "--gains", "{trunc}"],
        "not valid JSON",
    ),
    (
        "montecarlo dist bad toml",
        ["montecarlo", "--n", "2", "--dist", "{badtoml}"],
        "not valid TOML",
    ),
    ("montecarlo dist unknown key", ["montecarlo", "--n", "2", "--dist", "{badkey}"], "mass"),
    ("montecarlo td zero", ["montecarlo", "--n", "2", "--td", "0"], "--td"),
    ("montecarlo t-final < td", ["montecarlo", "--n", "2", "--t-final", "0.05"], "t_final"),
    (
        "montecarlo seed huge",
        ["montecarlo", "--n", "2", "--seed", "1180591620717411303424"],
        "--seed",
    ),
    ("montecarlo prob string", ["montecarlo", "--n", "2", "--dist", "{probstr}"], "step_prob"),
    ("montecarlo distribution 5", ["montecarlo", "--n", "2", "--dist", "{dist5}"], "table"),
    ("montecarlo n beyond 2^32", ["montecarlo", "--n", "1000000000000"], "range"),
    ("tune unwritable out", ["tune", "--out", "/proc/wmr-jax/run"], "cannot create"),
    ("tune dist unknown key", ["tune", "--dist", "{badkey}", "--out", "{dir}"], "mass"),
    ("tune lr with cma", ["tune", "--method", "cma", "--lr", "0.1", "--out", "{dir}"], "--lr"),
    ("reproduce seeds zero", ["reproduce", "--out", "{dir}", "--seeds", "0"], "--seeds"),
    ("reproduce dpi tiny", ["reproduce", "--out", "{dir}", "--dpi", "5"], "--dpi"),
    ("reproduce no --out", ["reproduce"], "--out"),
    ("reproduce unknown option", ["reproduce", "--out", "{dir}", "--frobnicate"], "--frobnicate"),
]


def _check_cli(case, tmp_path, capsys):
    argv, text = case
    files = _files(tmp_path)
    argv = [a.format(**files) for a in argv]
    text = text.format(**files)
    rc, out, err = run_cli(argv, capsys)
    assert rc == 2, (argv, rc, out, err)
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert text in lines[0], lines[0]


@pytest.mark.parametrize("case", [c[1:] for c in CLI_CASES], ids=[c[0] for c in CLI_CASES])
def test_cli_bad_input_exit_2_one_line(case, tmp_path, capsys):
    _check_cli(case, tmp_path, capsys)


@pytest.mark.parametrize(
    "case", [c[1:] for c in OPTIONAL_CLI_CASES], ids=[c[0] for c in OPTIONAL_CLI_CASES]
)
def test_cli_other_commands_bad_input(case, tmp_path, capsys):
    if not _have(case[0][0]):
        pytest.skip(f"command {case[0][0]!r} not present in this build")
    _check_cli(case, tmp_path, capsys)


def test_cli_subprocess_no_traceback(tmp_path):
    """End to end through the installed entry point: exit 2, one line, no traceback."""
    f = _write(tmp_path / "g.json", '{"lam": [2, 2')
    p = subprocess.run(
        [sys.executable, "-m", "tuning", "simulate", "--gains", f],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 2
    assert "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
    assert f in p.stderr
