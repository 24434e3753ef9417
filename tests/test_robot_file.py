"""Robot files: the [robot] table in both forms, the physical conversion against an
independent rigid-body mass matrix, and every bad value named by its key."""

import os

import numpy as np
import pytest

import wmr_jax as W
from wmr_jax.model import dynamics as D

pytestmark = pytest.mark.usefixtures("x64")

HERE = os.path.dirname(__file__)
EXAMPLE = os.path.join(HERE, "..", "examples", "robot_20kg.toml")

PHYS = {
    "mass": 20.0,
    "com_x": -0.03,
    "com_y": 0.01,
    "inertia_com": 0.604,
    "wheel_inertia": 0.00256,
    "rotor_inertia": 1e-5,
    "gear_ratio": 50.0,
    "wheel_radius": 0.08,
    "track_width": 0.35,
    "point_offset": 0.10,
    "caster_x": -0.30,
}


def _rigid_body_M(v, phi):
    """5x5 inertia from T = 1/2 m |v_G|^2 + 1/2 I_G phid^2 + 1/2 Iw (thd_r^2 + thd_l^2),
    with G = P + R(phi) (g_x, g_y): M_ij = T(e_i + e_j) - T(e_i) - T(e_j) (T quadratic)."""
    m, gx, gy = v["mass"], v["com_x"] - v["point_offset"], v.get("com_y", 0.0)
    iw = v["wheel_inertia"] + v.get("rotor_inertia", 0.0) * v.get("gear_ratio", 0.0) ** 2
    s, c = np.sin(phi), np.cos(phi)

    def T(qd):
        xd, yd, w, tr, tl = qd
        vgx = xd - w * (gx * s + gy * c)
        vgy = yd + w * (gx * c - gy * s)
        return (
            0.5 * m * (vgx**2 + vgy**2) + 0.5 * v["inertia_com"] * w**2 + 0.5 * iw * (tr**2 + tl**2)
        )

    E = np.eye(5)
    return np.array(
        [
            [T(E[i] + E[j]) - T(E[i]) - T(E[j]) if i != j else 2 * T(E[i]) for j in range(5)]
            for i in range(5)
        ]
    )


def test_physical_form_matches_rigid_body_inertia():
    p = W.RobotParams.from_dict(PHYS)
    for phi in (0.0, 0.7, -2.1):
        np.testing.assert_allclose(
            D.mass_matrix(p, np.array([0.3, -1.0, phi, 0, 0])),
            _rigid_body_M(PHYS, phi),
            rtol=1e-13,
            atol=1e-13,
        )
    assert float(p.d) == 0.10 and float(p.b) == 0.35 and float(p.r) == 0.08
    # and the same as the from_com constructor (x_com = com_x, Iw with the rotor)
    q = W.RobotParams.from_com(
        m=20.0,
        x_com=-0.03,
        y_com=0.01,
        I_com=0.604,
        Iw=0.00256 + 1e-5 * 50.0**2,
        d=0.10,
        b=0.35,
        r=0.08,
    )
    for f in ("m", "K", "I", "Iw", "d", "b", "r", "K_y"):
        assert float(getattr(p, f)) == pytest.approx(float(getattr(q, f)), rel=1e-15, abs=1e-15)


def test_field_form_and_to_dict_round_trip():
    p0 = W.RobotParams.drishti()
    d = p0.to_dict()
    p1 = W.RobotParams.from_dict(d)
    assert p1.to_dict() == d
    d.pop("K_y")
    assert float(W.RobotParams.from_dict(d).K_y) == 0.0


def test_example_file_reads(tmp_path):
    p = W.RobotParams.from_toml(EXAMPLE)
    assert p.to_dict()["m"] == 20.0 and p.to_dict()["r"] == 0.08 and p.to_dict()["b"] == 0.35
    # a second table of the same file can hold the controller's nominal model
    f = tmp_path / "two.toml"
    f.write_text(
        open(EXAMPLE).read() + "\n[nominal]\nm = 18.0\nK = 2.0\nI = 0.9\nIw = 0.03\n"
        "d = 0.1\nb = 0.35\nr = 0.08\n"
    )
    assert float(W.RobotParams.from_toml(f, table="nominal").m) == 18.0


BAD = [
    ({"mass_kg": 20}, "mass_kg"),
    ({**PHYS, "mass": "20"}, "mass must be a number"),
    ({**PHYS, "mass": True}, "mass must be a number"),
    ({**PHYS, "wheel_radius": 0.0}, "wheel_radius must be positive"),
    ({**PHYS, "track_width": -0.35}, "track_width must be positive"),
    ({**PHYS, "inertia_com": -1.0}, "inertia_com must be positive"),
    ({**PHYS, "point_offset": -0.1}, "point_offset must be non-negative"),
    ({**PHYS, "gear_ratio": float("nan")}, "gear_ratio must be finite"),
    ({k: v for k, v in PHYS.items() if k != "gear_ratio"}, "rotor_inertia and gear_ratio"),
    ({k: v for k, v in PHYS.items() if k != "mass"}, "missing key.*mass"),
    ({**PHYS, "com_y": 0.2}, "com_y .*outside the wheel track"),
    ({**PHYS, "com_x": 0.05}, "support polygon"),
    ({**PHYS, "com_x": -0.35}, "support polygon"),
    ({**PHYS, "m": 20.0}, "mixes RobotParams fields"),
    (
        {"m": 35, "K": 5.0, "I": 0.5, "Iw": 0.1, "d": 0.1, "b": 0.4, "r": 0.1},
        "not positive definite",
    ),
    ({"m": 35, "K": 5.0, "I": 2.0, "Iw": 0.1, "d": 0.1, "b": 0.4}, "missing key.*r"),
    (
        {"m": 35, "K": 5.0, "I": 2.0, "Iw": [0.1], "d": 0.1, "b": 0.4, "r": 0.1},
        "Iw must be a number",
    ),
    (
        {"m": 35, "K": 5.0, "I": 2.0, "Iw": 0.1, "d": 0.1, "b": 0.4, "r": 0.1, "name": 3},
        "name must be a string",
    ),
]


@pytest.mark.parametrize("table,msg", BAD)
def test_bad_tables_name_the_key(table, msg):
    with pytest.raises(ValueError, match=msg):
        W.RobotParams.from_dict(table)


def test_bad_files_name_the_file(tmp_path):
    cases = {
        "syntax.toml": (b"[robot\nm = 1\n", "not valid TOML"),
        "latin1.toml": ('[robot]\nname = "caf\xe9"\n'.encode("latin-1"), "not UTF-8"),
        "none.toml": (b"[other]\nm = 1\n", "no \\[robot\\] table"),
        "scalar.toml": (b"robot = 3\n", "robot must be a table"),
    }
    for name, (data, msg) in cases.items():
        f = tmp_path / name
        f.write_bytes(data)
        with pytest.raises(ValueError, match=msg) as e:
            W.RobotParams.from_toml(f)
        assert name in str(e.value)
    with pytest.raises(ValueError, match="cannot read robot file"):
        W.RobotParams.from_toml(tmp_path / "missing.toml")
    f = tmp_path / "typo.toml"
    f.write_text("[robot]\nmas = 20\n")
    with pytest.raises(ValueError, match="typo.toml.*unknown key 'mas'"):
        W.RobotParams.from_toml(f)
