"""Export to a ROS 2 YAML parameter file and a C header: the values read back exactly,
the header compiles, and a plain C implementation of (37) reproduces the golden torques."""

import os
import re
import shutil
import subprocess

import numpy as np
import pytest
from test_controllers import _np_G_and_drift, _np_wls  # NumPy from equations

import wmr_jax as W
from wmr_jax import io
from wmr_jax.io import export as E

HERE = os.path.dirname(__file__)
CHECK_C = os.path.join(HERE, "..", "examples", "smctd_check.c")
G = W.gains(lam=[0.01, 2.0, 1.5, 2.0, 2.0], psi=0.3, eps=0.2)


def _parse_yaml_subset(text):
    """The subset to_yaml writes: nested 'key:' maps by indentation, scalars, flat lists."""
    root, stack = {}, [(-1, None)]
    stack[0] = (-1, root)
    for line in text.splitlines():
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        ind = len(line) - len(line.lstrip())
        key, _, val = line.strip().partition(":")
        while stack[-1][0] >= ind:
            stack.pop()
        parent = stack[-1][1]
        val = val.strip()
        if not val:
            parent[key] = {}
            stack.append((ind, parent[key]))
        elif val.startswith("["):
            parent[key] = [_scalar(v) for v in val[1:-1].split(",") if v.strip()]
        else:
            parent[key] = _scalar(val)
    return root


def _scalar(s):
    s = s.strip()
    if s.startswith('"'):
        return s[1:-1]
    return int(s) if re.fullmatch(r"-?\d+", s) else float(s)


def test_golden_vectors_are_eq37_by_hand():
    nominal = W.RobotParams.drishti()
    gold = E.golden_vectors("smctd", nominal, G, 0.1, n=4, seed=1)
    p = nominal.to_dict()  # the values as written, in float64
    lam, psi, eps, w = (np.asarray(io.gains_to_dict(G)[k]) for k in ("lam", "psi", "eps", "w"))
    qd_prev = np.asarray(gold["init"]["qd"])
    for s in gold["steps"]:
        q, qd = np.asarray(s["q"]), np.asarray(s["qd"])
        e = q - np.asarray(s["ref_q"])
        e[2] = np.arctan2(np.sin(e[2]), np.cos(e[2]))
        ed = qd - np.asarray(s["ref_qd"])
        a = np.asarray(s["ref_qdd"]) - lam * ed - psi * np.clip((ed + lam * e) / eps, -1, 1)
        Gm, _ = _np_G_and_drift(p, q, qd[3:5])  # G = S (S^T M S)^-1 depends on phi only
        want = np.asarray(s["tau_prev"]) + _np_wls(Gm, a - (qd - qd_prev) / 0.1, w)
        np.testing.assert_allclose(s["tau"], want, rtol=1e-10, atol=1e-12)
        np.testing.assert_array_equal(s["state"], s["qd"])  # SMC-TD keeps the last velocity
        qd_prev = qd
    assert gold["steps"][1]["tau_prev"] == gold["steps"][0]["tau"]


def test_yaml_reads_back_exactly():
    nominal = W.RobotParams.drishti()
    gold = E.golden_vectors("smc", nominal, G, 0.05, n=3)
    doc = _parse_yaml_subset(E.to_yaml(G, 0.05, nominal, gold))
    par = doc["wmr_controller"]["ros__parameters"]
    assert par["controller"] == "smc" and par["td"] == 0.05 and par["sat"] == "hard"
    assert par["coordinates"] == ["x_c", "y_c", "phi", "theta_r", "theta_l"]
    assert par["gains"]["lam"] == [0.01, 2.0, 1.5, 2.0, 2.0] and par["gains"]["eps"] == [0.2] * 5
    assert par["nominal"] == nominal.to_dict()
    g = par["golden"]
    assert g["n"] == 3 and g["state_size"] == 0 and g["init_qd"] == gold["init"]["qd"]
    for i, s in enumerate(gold["steps"]):
        for k in ("q", "qd", "tau_prev", "ref_q", "ref_qd", "ref_qdd", "tau"):
            assert g[f"step_{i}"][k] == s[k]
    assert "state" not in g["step_0"]


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")
def test_c_header_compiles_and_a_c_implementation_matches(tmp_path):
    f = tmp_path / "g.json"
    io.save_gains(f, G, controller="smctd", td=0.1, path="circle")
    (tmp_path / "wmr_gains.h").write_text(E.export_gains_file(f, "c", n=5))
    exe = tmp_path / "check"
    subprocess.run(
        [
            "cc",
            "-std=c99",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-pedantic",
            "-I",
            str(tmp_path),
            CHECK_C,
            "-lm",
            "-o",
            str(exe),
        ],
        check=True,
    )
    out = subprocess.run([str(exe)], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
    assert float(re.search(r"lam\[0\] = (\S+),", out.stdout).group(1)) == 0.01  # as written
    gold = E.golden_vectors("smctd", W.RobotParams.drishti(), G, 0.1, n=5)
    printed = float(re.search(r"step 4 tau\[1\] = (\S+)", out.stdout).group(1))
    assert printed == pytest.approx(gold["steps"][4]["tau"][1], rel=1e-12)
    # the header is a header: include guard, twice in one unit compiles
    src = tmp_path / "twice.c"
    src.write_text(
        '#include "wmr_gains.h"\n#include "wmr_gains.h"\n'
        "int main(void) { return (int)WMR_N_GOLDEN - 5; }\n"
    )
    subprocess.run(["cc", "-std=c99", "-I", str(tmp_path), str(src), "-o", str(exe)], check=True)
    assert subprocess.run([str(exe)]).returncode == 0


def test_export_uses_the_stored_controller_and_td_and_refuses_contradictions(tmp_path):
    f = tmp_path / "g.json"
    io.save_gains(f, G, controller="smctd", td=0.1, path="circle")
    text = E.export_gains_file(f, "yaml")
    assert 'controller: "smctd"' in text and "td: 0.1\n" in text
    with pytest.raises(ValueError, match="td = 0.05 contradicts the gains file's td = 0.1"):
        E.export_gains_file(f, "yaml", td=0.05)
    with pytest.raises(ValueError, match="format"):
        E.export_gains_file(f, "json")
    old = tmp_path / "old.json"
    old.write_text('{"lam": 2, "psi": 0.5, "eps": 0.5}')
    with pytest.raises(ValueError, match="does not store controller"):
        E.export_gains_file(old, "c")
    assert "#define WMR_N_GOLDEN 4" in E.export_gains_file(old, "c", controller="tdc", td=0.1)
