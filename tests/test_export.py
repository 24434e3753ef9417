"""Export: golden vectors are (37) stepped as the closed loop steps it, computed by hand from
the equations; the ROS 2 parameter file is what a YAML parser and ros2 read (one node,
ros__parameters, ros2_control names, every number a double) and its golden vectors, in a
file of their own, read back exactly. The C law: tests/test_c_law.py."""

import math

import numpy as np
import pytest
import yaml
from test_controllers import _np_G_and_drift, _np_wls  # NumPy from equations

import wmr_jax as W
from tuning.cli import main
from wmr_jax import io
from wmr_jax.io import export as E

G = W.gains(lam=[0.01, 2.0, 1.5, 2.0, 2.0], psi=0.3, eps=0.2)


def test_golden_vectors_are_eq37_by_hand():
    nominal = W.RobotParams.drishti()
    gold = E.golden_vectors("smctd", nominal, G, 0.1, n=6, seed=1, torque_max=10.0)
    p = nominal.to_dict()  # the values as written, in float64
    lam, psi, eps, w = (np.asarray(io.gains_to_dict(G)[k]) for k in ("lam", "psi", "eps", "w"))
    qd_prev, tau_prev = np.asarray(gold["steps"][0]["qd"]), np.zeros(2)  # the first step
    assert gold["init"]["qd"] == gold["steps"][0]["qd"]
    for s in gold["steps"]:
        q, qd = np.asarray(s["q"]), np.asarray(s["qd"])
        e = q - np.asarray(s["ref_q"])
        e[2] = np.arctan2(np.sin(e[2]), np.cos(e[2]))
        ed = qd - np.asarray(s["ref_qd"])
        a = np.asarray(s["ref_qdd"]) - lam * ed - psi * np.clip((ed + lam * e) / eps, -1, 1)
        Gm, _ = _np_G_and_drift(p, q, qd[3:5])  # G = S (S^T M S)^-1 depends on phi only
        cmd = tau_prev + _np_wls(Gm, a - (qd - qd_prev) / 0.1, w)
        np.testing.assert_allclose(s["tau_cmd"], cmd, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(s["tau"], np.clip(cmd, -10.0, 10.0), rtol=1e-10, atol=1e-12)
        np.testing.assert_array_equal(s["tau_prev"], tau_prev)
        np.testing.assert_array_equal(s["state"], s["qd"])  # SMC-TD keeps the last velocity
        qd_prev, tau_prev = qd, np.asarray(s["tau"])
    assert any(s["tau"] != s["tau_cmd"] for s in gold["steps"])  # the limit bound


def _numbers(x, path=""):
    """(path, value) of every number in a parsed YAML document."""
    if isinstance(x, dict):
        return [n for k, v in x.items() for n in _numbers(v, f"{path}.{k}")]
    if isinstance(x, list):
        return [n for v in x for n in _numbers(v, path)]
    return [(path, x)] if isinstance(x, (int, float)) else []


def test_yaml_is_a_ros2_parameter_file_with_ros2_control_names():
    nominal = W.RobotParams.from_toml("examples/robot_20kg.toml")
    gold = E.golden_vectors("smctd", nominal, G, 0.05, n=3, torque_max=20)
    doc = yaml.safe_load(E.to_yaml(G, 0.05, nominal, gold, node="base_ctrl"))
    assert list(doc) == ["base_ctrl"] and list(doc["base_ctrl"]) == ["ros__parameters"]
    par = doc["base_ctrl"]["ros__parameters"]
    # every number a double: no int (and no bool, an int in Python) among them
    nums = _numbers(par)
    assert nums and all(type(v) is float for _, v in nums), [
        n for n in nums if type(n[1]) is not float
    ]
    nom = nominal.to_dict()
    assert par["wheel_separation"] == nom["b"] and par["wheel_radius"] == nom["r"]
    assert par["update_rate"] == 20.0 and par["torque_max"] == 20.0
    names = {name: sym for sym, name, _ in E.ROS_NOMINAL}
    assert {names[k]: v for k, v in par["nominal"].items()} == {
        k: v for k, v in nom.items() if k not in ("b", "r")
    }
    assert not {"b", "r", "d", "m", "K", "I", "Iw"} & (set(par) | set(par["nominal"]))
    assert (par["controller"], par["sat"], par["alloc"]) == ("smctd", "hard", "weighted")
    assert par["coordinates"] == ["x_c", "y_c", "phi", "theta_r", "theta_l"]
    assert par["gains"]["lam"] == [0.01, 2.0, 1.5, 2.0, 2.0] and par["gains"]["eps"] == [0.2] * 5
    assert "golden" not in par and "step" not in E.to_yaml(G, 0.05, nominal, gold)
    # no limit: no torque_max parameter
    free = E.golden_vectors("smctd", nominal, G, 0.05, n=1)
    assert (
        "torque_max"
        not in yaml.safe_load(E.to_yaml(G, 0.05, nominal, free))["wmr_controller"][
            "ros__parameters"
        ]
    )


@pytest.mark.parametrize("node", ["wmr", "/robot1/wmr_controller", "/**"])
def test_yaml_node_names(node):
    nominal = W.RobotParams.drishti()
    gold = E.golden_vectors("smc", nominal, G, 0.1, n=1)
    assert list(yaml.safe_load(E.to_yaml(G, 0.1, nominal, gold, node=node))) == [node]


@pytest.mark.parametrize("node", ["", "1abc", "my node", "a:b", "a\nb: 1"])
def test_yaml_refuses_a_bad_node_name(node):
    with pytest.raises(ValueError, match="ROS 2 node name"):
        E.check_node(node)


def test_golden_yaml_reads_back_exactly():
    nominal = W.RobotParams.drishti()
    gold = E.golden_vectors("smctd", nominal, G, 0.1, torque_max=25.0)
    doc = yaml.safe_load(E.to_golden_yaml(gold))
    assert (doc["controller"], doc["td"], doc["torque_max"]) == ("smctd", 0.1, 25.0)
    assert len(doc["steps"]) == 6
    for got, want in zip(doc["steps"], gold["steps"], strict=True):
        assert got == want  # float64 values read back bit for bit
    free = yaml.safe_load(E.to_golden_yaml(E.golden_vectors("smc", nominal, G, 0.1, n=2)))
    assert free["torque_max"] is None and "state" not in free["steps"][0]


def test_export_uses_the_stored_controller_and_td_and_refuses_contradictions(tmp_path):
    f = tmp_path / "g.json"
    io.save_gains(f, G, controller="smctd", td=0.1, path="circle")
    text = E.export_gains_file(f, "yaml")
    assert 'controller: "smctd"' in text and "update_rate: 10.0 " in text
    with pytest.raises(ValueError, match="td = 0.05 contradicts the gains file's td = 0.1"):
        E.export_gains_file(f, "yaml", td=0.05)
    with pytest.raises(ValueError, match="format"):
        E.export_gains_file(f, "json")
    old = tmp_path / "old.json"
    old.write_text('{"lam": 2, "psi": 0.5, "eps": 0.5}')
    with pytest.raises(ValueError, match="does not store controller"):
        E.export_gains_file(old, "c")
    test = E.export_gains_file(old, "c-test", controller="tdc", td=0.1, n=4)
    assert "#define WMR_TEST_N 4" in test
    assert "#define WMR_SWITCH WMR_R(0.0)" in E.export_gains_file(
        old, "c", controller="tdc", td=0.1
    )


def test_cli_writes_each_format_with_node_and_torque_limit(tmp_path, capsys):
    f = tmp_path / "g.json"
    io.save_gains(f, G, controller="smctd", td=0.1, path="circle")
    out = {}
    for fmt in ("yaml", "yaml-golden", "c", "c-test"):
        path = tmp_path / f"out.{fmt}"
        argv = ["export", "--gains", str(f), "--format", fmt, "--out", str(path)]
        assert main(argv + ["--node", "base", "--torque-max", "15", "--vectors", "5"]) == 0
        out[fmt] = path.read_text()
    assert yaml.safe_load(out["yaml"])["base"]["ros__parameters"]["torque_max"] == 15.0
    golden = yaml.safe_load(out["yaml-golden"])
    assert len(golden["steps"]) == 5 and golden["torque_max"] == 15.0
    assert "WMR_TORQUE_MAX = WMR_R(15.0);" in out["c"] and "#define WMR_TEST_N 5" in out["c-test"]
    assert math.isclose(max(abs(v) for s in golden["steps"] for v in s["tau"]), 15.0)
    capsys.readouterr()
    assert main(["export", "--gains", str(f), "--format", "c", "--node", "x y"]) != 0
    assert "ROS 2 node name" in capsys.readouterr().err
