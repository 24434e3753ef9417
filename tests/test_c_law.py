"""The law the firmware includes: the C header of ``wmr export --format c`` run by its test
main (``--format c-test``) against golden vectors the JAX controller computes in float64,
in double and in float; the NumPy law (wmr_jax/controllers/law_numpy.py) against the same
vectors and
against the closed loop's own torques; and the vectors reaching every branch (first step,
heading wrap, both sides of the saturation, the torque limit), each of which a law that
gets it wrong misses."""

import ast
import math
import re
import shutil
import subprocess
import sys

import jax.numpy as jnp
import numpy as np
import pytest
from test_controllers import _np_G_and_drift, _np_wls  # NumPy from the equations

import wmr_jax as W
from wmr_jax import io
from wmr_jax.controllers import law_numpy as LN
from wmr_jax.io import export as E
from wmr_jax.io import export_c as EC

G = W.gains(lam=[0.01, 2.0, 1.5, 2.0, 2.0], psi=0.3, eps=0.2)
CC = shutil.which("gcc") or shutil.which("cc")
# the flags, and stricter ones a firmware build may use (-Wconversion for float)
C_FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wconversion", "-Wshadow"]
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler")


def _gains_file(tmp_path, controller="smctd", sat="hard", alloc="weighted", **meta):
    f = tmp_path / "g.json"
    io.save_gains(f, G, controller=controller, td=0.1, path="circle", sat=sat, alloc=alloc, **meta)
    return f


def _law(gold, nominal=None, **kw):
    nominal = W.RobotParams.drishti() if nominal is None else nominal
    args = dict(sat=gold["sat"], alloc=gold["alloc"], controller=gold["controller"])
    args = {"torque_max": gold["torque_max"], **args, **kw}
    return LN.Law(io.gains_to_dict(G), nominal.to_dict(), gold["td"], **args)


def _replay(law, gold) -> float:
    """The largest torque difference of ``law`` over the golden steps, from init."""
    law.init()
    worst = 0.0
    for s in gold["steps"]:
        tau = law.step(s["q"], s["qd"], s["ref_q"], s["ref_qd"], s["ref_qdd"])
        worst = max(worst, float(np.max(np.abs(tau - np.asarray(s["tau"])))))
    return worst


@pytest.mark.parametrize(
    "controller,sat,alloc,tmax",
    [
        ("smctd", "hard", "weighted", 25.0),
        ("smctd", "smooth", "weighted", 5.0),
        ("smctd", "hard", "literal", None),
        ("tdc", "smooth", "weighted", 25.0),
    ],
)
def test_numpy_law_reproduces_the_jax_golden_vectors(controller, sat, alloc, tmax):
    gold = E.golden_vectors(
        controller, W.RobotParams.drishti(), G, 0.1, sat=sat, alloc=alloc, torque_max=tmax
    )
    assert _replay(_law(gold), gold) <= 1e-12


def test_golden_vectors_reach_every_branch_and_a_wrong_law_misses_them(monkeypatch):
    nom = W.RobotParams.drishti()
    gold = E.golden_vectors("smctd", nom, G, 0.1, sat="hard", torque_max=25.0)
    steps, p = gold["steps"], nom.to_dict()
    lam, psi, eps, w = (np.asarray(io.gains_to_dict(G)[k]) for k in ("lam", "psi", "eps", "w"))
    # the first step is (37) with a zero estimate and no previous torque, from the equations
    s0 = steps[0]
    e = np.asarray(s0["q"]) - s0["ref_q"]
    ed = np.asarray(s0["qd"]) - s0["ref_qd"]
    a0 = np.asarray(s0["ref_qdd"]) - lam * ed - psi * np.clip((ed + lam * e) / eps, -1, 1)
    Gm, _ = _np_G_and_drift(p, np.asarray(s0["q"]), np.zeros(2))
    np.testing.assert_allclose(s0["tau"], _np_wls(Gm, a0, w), rtol=1e-10, atol=1e-12)
    # the heading wrap, both sides of the hard saturation, the limit
    assert EC.golden_cases(gold) == {"first step": 1, "heading wraps": 2, "limited steps": 1}
    x = []
    for s in steps:
        e = np.asarray(s["q"]) - s["ref_q"]
        e[2] = LN.wrap(e[2])
        x.extend(np.abs((np.asarray(s["qd"]) - s["ref_qd"] + lam * e) / eps))
    assert min(x) < 1.0 < max(x)
    lim = [s for s in steps if s["tau"] != s["tau_cmd"]][0]
    assert sorted(lim["tau"]) == [-25.0, 25.0]  # both sides of the limit
    assert min(lim["tau_cmd"]) < -25.0 and max(lim["tau_cmd"]) > 25.0
    # each branch is visible: a law that gets one of them wrong misses by more than 1e-3 N m
    # (30x the float build's tolerance, 1e6x the double's)
    assert _replay(_law(gold), gold) <= 1e-12
    assert _replay(_law(gold, torque_max=None), gold) > 1.0
    assert _replay(_law(gold, sat="smooth"), gold) > 1e-3
    with monkeypatch.context() as m:
        m.setattr(LN, "wrap", lambda v: v)
        assert _replay(_law(gold), gold) > 1e-3  # small: w_phi = 0.01, the heading saturates
    literal_no_history = _law(gold)
    literal_no_history.init = lambda: setattr(literal_no_history, "started", True)
    literal_no_history.qd_prev, literal_no_history.tau_prev = np.zeros(5), np.zeros(2)
    assert _replay(literal_no_history, gold) > 1e-3  # qd_prev = 0 at the first step


def test_numpy_law_is_what_the_closed_loop_runs(x64):
    """Replaying the law on a simulated run's states gives the run's torques: the first
    step, the torque limit (binding here) and the previous torque after the limit."""
    from wmr_jax.model import scenario as S

    p = W.RobotParams.drishti()
    ref = W.circle().sample(p, 1.0, 0.1)
    sc = S.nominal(0)._replace(tau_max=jnp.full(2, 0.25))
    q0 = ref.q[0] + jnp.array([0.15, -0.1, 0.3, 0.0, 0.0])
    g = W.gains(lam=[0.01, 2.0, 1.5, 2.0, 2.0], psi=0.3, eps=0.2)  # float64, as the law's
    spec = W.Spec("smctd", "hard", "weighted", 0.1, 2)
    res = W.closed_loop(W.Problem.from_reference(ref, p, spec, q0=q0), p, g, sc)
    tau = np.asarray(res.tau)
    assert np.any(np.abs(tau) == 0.25) and np.any(np.abs(tau) < 0.25)
    law = LN.Law(io.gains_to_dict(g), p.to_dict(), 0.1, sat="hard", torque_max=0.25)
    for k in range(tau.shape[0]):
        want = law.step(res.q[k], res.qdot[k], ref.q[k], ref.qd[k], ref.qdd[k])
        np.testing.assert_allclose(tau[k], want, rtol=1e-9, atol=1e-9)


def test_numpy_law_imports_numpy_only():
    tree = ast.parse(open(LN.__file__).read())
    names = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    names |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert names <= {"math", "numpy", "__future__"}, names


def _build(tmp_path, header: str, test: str, real: str = "double", name: str = "t") -> tuple:
    (tmp_path / "wmr_gains.h").write_text(header)
    (tmp_path / f"{name}.c").write_text(test)
    exe = tmp_path / f"{name}_{real}"
    flags = C_FLAGS + (["-DWMR_REAL=float", "-Wdouble-promotion"] if real == "float" else [])
    cmd = [CC, *flags, "-I", str(tmp_path), str(tmp_path / f"{name}.c"), "-lm", "-o", str(exe)]
    subprocess.run(cmd, check=True)
    out = subprocess.run([str(exe)], capture_output=True, text=True, timeout=30)
    worst = float(re.search(r"worst error (\S+) N m", out.stdout).group(1))
    return out.returncode, worst, out.stdout


@needs_cc
@pytest.mark.parametrize(
    "controller,sat,alloc,tmax",
    [
        ("smctd", "hard", "weighted", 25.0),
        ("smctd", "smooth", "weighted", 5.0),
        ("smctd", "smooth", "literal", None),
        ("tdc", "hard", "weighted", 25.0),
    ],
)
def test_c_law_matches_the_golden_vectors_in_double_and_float(
    tmp_path, controller, sat, alloc, tmax
):
    f = _gains_file(tmp_path, controller, sat, alloc)
    header = E.export_gains_file(f, "c", torque_max=tmax)
    test = E.export_gains_file(f, "c-test", torque_max=tmax)
    assert f"#define WMR_HAS_TORQUE_MAX {int(tmax is not None)}" in header
    rc, worst, out = _build(tmp_path, header, test, "double")
    assert rc == 0 and worst <= 1e-9, out
    assert "double build (8-byte real)" in out
    rc, worst_f, out = _build(tmp_path, header, test, "float")
    assert "float build (4-byte real)" in out
    assert rc == 0 and worst_f <= EC.float_tolerance(
        E.golden_vectors(
            controller, W.RobotParams.drishti(), G, 0.1, sat=sat, alloc=alloc, torque_max=tmax
        )
    ), out
    assert worst_f > 10 * worst  # it really ran in float


@needs_cc
@pytest.mark.parametrize(
    "old,new",
    [
        ("- WMR_SWITCH * WMR_PSI[i]", "+ WMR_SWITCH * WMR_PSI[i]"),  # the switching sign
        ("if (i == 2) e = wmr_smctd_wrap(e);", ""),  # no heading wrap
        ("s->qd_prev[i] = (wmr_real)qd[i];", "s->qd_prev[i] = WMR_R(0.0);"),  # first step
        ("if (t > WMR_TORQUE_MAX) t = WMR_TORQUE_MAX;", ""),  # no upper limit
        ("if (t < -WMR_TORQUE_MAX) t = -WMR_TORQUE_MAX;", ""),  # no lower limit
        ("return x > WMR_R(1.0) ? WMR_R(1.0)", "return x > WMR_R(1.0) ? WMR_R(0.9)"),  # sat
        ("b1 += WMR_W[i] * g1 * a[i];", "b1 += WMR_W[i] * g2 * a[i];"),  # allocation
    ],
)
def test_c_test_main_fails_on_a_broken_law(tmp_path, old, new):
    f = _gains_file(tmp_path)
    header = E.export_gains_file(f, "c", torque_max=25.0)
    assert old in header
    rc, worst, out = _build(
        tmp_path, header.replace(old, new), E.export_gains_file(f, "c-test", torque_max=25.0)
    )
    assert rc == 1 and worst > 1e-6, out


@needs_cc
def test_header_is_one_header_in_several_units(tmp_path):
    f = _gains_file(tmp_path, sat="smooth")
    (tmp_path / "wmr_gains.h").write_text(E.export_gains_file(f, "c"))
    a, b = tmp_path / "a.c", tmp_path / "b.c"
    a.write_text(
        '#include "wmr_gains.h"\n#include "wmr_gains.h"\n'
        "void other(double tau[2]);\nint main(void) { double tau[2]; other(tau);\n"
        "  return tau[0] == tau[0] ? 0 : 1; }\n"
    )
    b.write_text(
        '#include "wmr_gains.h"\nvoid other(double tau[2]) {\n  wmr_smctd_state s;\n'
        "  const double z[5] = {0, 0, 0, 0, 0};\n  wmr_smctd_init(&s);\n"
        "  wmr_smctd_step(&s, z, z, z, z, z, tau);\n}\n"
    )
    exe = tmp_path / "two"
    subprocess.run(
        [CC, *C_FLAGS, "-I", str(tmp_path), str(a), str(b), "-lm", "-o", str(exe)], check=True
    )
    assert subprocess.run([str(exe)]).returncode == 0


def test_c_export_refuses_a_controller_without_a_c_law(tmp_path):
    f = _gains_file(tmp_path, controller="smc")
    for fmt in ("c", "c-test", "py"):
        with pytest.raises(ValueError, match="SMC-TD / TDC law"):
            E.export_gains_file(f, fmt)
    assert "gains:" in E.export_gains_file(f, "yaml")


def test_python_export_checks_itself_and_fails_on_a_broken_law(tmp_path):
    """--format py: the NumPy law with its golden vectors, run as a script in a fresh
    interpreter (NumPy only: -I ignores PYTHONPATH and the working directory)."""
    f = _gains_file(tmp_path, sat="smooth")
    text = E.export_gains_file(f, "py", torque_max=25.0)
    script = tmp_path / "law.py"
    for src, rc in (
        (text, 0),
        (text.replace('- self.switch * g["psi"]', '+ self.switch * g["psi"]'), 1),
    ):
        assert src.count("self.switch * g") == 1
        script.write_text(src)
        out = subprocess.run([sys.executable, "-I", str(script)], capture_output=True, text=True)
        assert out.returncode == rc, out.stdout + out.stderr
        assert "over 6 golden steps" in out.stdout


def test_torque_limit_comes_from_the_gains_file(tmp_path):
    f = _gains_file(tmp_path, limits={"torque_max": 12.5})
    assert "WMR_TORQUE_MAX = WMR_R(12.5);" in E.export_gains_file(f, "c")
    assert "WMR_TORQUE_MAX = WMR_R(7.0);" in E.export_gains_file(f, "c", torque_max=7.0)
    assert "WMR_HAS_TORQUE_MAX 0" in E.export_gains_file(_gains_file(tmp_path), "c")
    assert math.isclose(EC.DOUBLE_TOL, 1e-9)
