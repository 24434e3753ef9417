"""Gains files (schema 1, float32 values written as they read, metadata, old files) and
the inputs that used to crash or pass silently (issue 11 item 4)."""

import json
import re

import jax.numpy as jnp
import numpy as np
import pytest

import wmr_jax as W
from wmr_jax import io


def test_schema1_round_trip_with_metadata_and_exact_decimals(tmp_path):
    g = W.gains(lam=[0.01, 2.0, 3.5, 0.1, 1e-7], psi=0.3, eps=0.05)  # float32 arrays
    assert g.lam.dtype == jnp.float32
    f = tmp_path / "g.json"
    io.save_gains(
        f,
        g,
        controller="smctd",
        td=0.1,
        path="circle",
        seed=3,
        test_avg_path_err_mm=np.float32(1.23),
    )
    text = f.read_text()
    d = json.loads(text)
    assert d["schema"] == 1 and d["controller"] == "smctd" and d["td"] == 0.1
    assert d["path"] == "circle" and d["coordinates"] == ["x_c", "y_c", "phi", "theta_r", "theta_l"]
    assert d["units"]["psi"][0] == "m/s^2" and d["units"]["eps"][2] == "rad/s"
    assert d["lam"] == [0.01, 2.0, 3.5, 0.1, 1e-7] and d["psi"] == [0.3] * 5
    assert d["test_avg_path_err_mm"] == 1.23
    assert "0.009999999776482582" not in text and '"lam": [\n    0.01,' in text
    g2, meta = io.load_gains_file(f)
    for a, b in zip(g, g2, strict=False):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))  # float32 bit-identical
    assert meta["schema"] == 1 and meta["controller"] == "smctd" and meta["td"] == 0.1
    assert meta["seed"] == 3 and "lam" not in meta


def test_old_files_without_schema_still_read(tmp_path):
    f = tmp_path / "old.json"
    f.write_text('{"lam": [2, 2, 2, 2, 2], "psi": 0.5, "eps": 0.5, "controller": "smc"}')
    g, meta = io.load_gains_file(f)
    assert meta == {"schema": 0, "controller": "smc"}
    np.testing.assert_allclose(np.asarray(g.w), W.controllers.DEFAULT_W, rtol=1e-7)
    assert io.load_gains(f).lam.shape == (5,)


def _write(tmp_path, name, data):
    f = tmp_path / name
    f.write_bytes(data if isinstance(data, bytes) else data.encode())
    return str(f)


BAD_GAINS = [
    ('{"lam": true, "psi": 0.5, "eps": 0.5}', "lam must be numbers, got a boolean"),
    ('{"lam": [2, 2, true, 2, 2], "psi": 0.5, "eps": 0.5}', "lam must be numbers, got a boolean"),
    ('{"lam": 2, "psi": false, "eps": 0.5}', "psi must be numbers, got a boolean"),
    ("[" * 100000, "nested too deeply"),
    ('{"lam": ' + "[" * 500 + "]" * 500 + ', "psi": 0.5, "eps": 0.5}', "lam must be numbers"),
    ('{"lam": 1' + "0" * 400 + ', "psi": 0.5, "eps": 0.5}', "lam must be numbers"),
    (b'{"lam": 2, "psi": 0.5, "eps": 0.5, "note": "\xff"}', "not UTF-8"),
    ('{"lam": 2, "psi": 0.5, "eps": 0.5, "schema": 2}', "schema 2 is newer"),
    ('{"lam": 2, "psi": 0.5, "eps": 0.5, "schema": true}', "schema must be an integer"),
    ('{"lam": 2, "psi": 0.5, "eps": 0.5, "td": "0.1"}', "td must be a positive number"),
    ('{"lam": 2, "psi": 0.5, "eps": 0.5, "td": true}', "td must be a positive number"),
    ('{"lam": 2, "psi": 0.5, "eps": 0.5, "td": -1}', "td must be a positive number"),
    ('{"lam": 2, "psi": 0.5, "eps": 0.5, "controller": 5}', "controller must be a name"),
    (
        '{"lam": 2, "psi": 0.5, "eps": 0.5, "coordinates": ["x", "y", "phi", "tr", "tl"]}',
        "coordinates must be",
    ),
]


@pytest.mark.parametrize("content,msg", BAD_GAINS)
def test_bad_gains_files_are_value_errors_naming_the_file(tmp_path, content, msg):
    f = _write(tmp_path, "bad.json", content)
    with pytest.raises(ValueError, match=re.escape(msg)) as e:
        io.load_gains_file(f)
    assert "bad.json" in str(e.value) and len(str(e.value)) < 400


def test_toml_reader_names_the_file(tmp_path):
    f = _write(tmp_path, "d.toml", b'[a]\nx = "\xe9"\n')
    with pytest.raises(ValueError, match=r"distribution file .*d\.toml.* is not UTF-8"):
        io.read_toml(f, "distribution file")
    f = _write(tmp_path, "s.toml", "[a\n")
    with pytest.raises(ValueError, match=r"s\.toml.* is not valid TOML"):
        io.read_toml(f, "distribution file")
    assert io.read_toml(_write(tmp_path, "ok.toml", "[a]\nx = 1\n"))["a"]["x"] == 1


@pytest.mark.parametrize("bad", ["0.1", True, np.bool_(True), [0.1], float("inf")])
def test_python_api_refuses_non_numbers_for_time_steps(bad):
    with pytest.raises(ValueError, match="td"):
        W.simulate(td=bad, t_final=0.3)


def test_api_refuses_booleans_as_numbers():
    with pytest.raises(ValueError, match="gains.lam.*boolean"):
        W.gains(lam=True)
    with pytest.raises(ValueError, match="gains.psi.*boolean"):
        W.gains(psi=[0.5, 0.5, True, 0.5, 0.5])
    with pytest.raises(ValueError, match="RobotParams.m.*boolean"):
        W.RobotParams.drishti()._replace(m=True)


def test_impossible_horizons_are_refused_before_any_work():
    with pytest.raises(ValueError, match="control steps"):
        W.simulate(t_final=1.0, td=1e-9)
    with pytest.raises(ValueError, match="control steps"):
        W.simulate(t_final=1e9)


def test_metadata_may_not_overwrite_library_fields(tmp_path):
    with pytest.raises(ValueError, match="schema"):
        io.save_gains(tmp_path / "g.json", W.gains(), schema=7)
    with pytest.raises(ValueError, match="td"):
        io.save_gains(tmp_path / "g.json", W.gains(), td="0.1")


def test_stored_settings_default_to_the_file_and_refuse_contradictions():
    meta = {"schema": 1, "controller": "smctd", "td": 0.1}
    assert io.stored_settings(meta, {"controller": None, "td": None, "sat": None}) == {
        "controller": "smctd",
        "td": 0.1,
        "sat": None,
    }
    assert io.stored_settings(meta, {"td": 0.1})["td"] == 0.1
    with pytest.raises(ValueError, match=r"controller = 'smc' contradicts .*g\.json.*'smctd'"):
        io.stored_settings(meta, {"controller": "smc"}, file="g.json")
    assert io.stored_settings(meta, {"td": 0.05}, force=True)["td"] == 0.05
    assert io.stored_settings({"schema": 0}, {"td": 0.05})["td"] == 0.05
