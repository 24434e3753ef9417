"""wmr import urdf and --robot FILE.urdf: a TurtleBot3-Burger-like xacro description
(tests/data/tb3_like.urdf.xacro) against the values derived by hand from its numbers, the
mass also by a plain xml.etree walk; refusals naming the URDF element; a missing extra."""

import math
import os
import sys
import xml.etree.ElementTree as ET

import pytest

from tests.helpers import one_line_error, run_cli

pytest.importorskip("yourdfpy")
pytest.importorskip("xacro")

from wmr_jax.io import urdf, urdf_robot  # noqa: E402

HERE = os.path.dirname(__file__)
XACRO = os.path.join(HERE, "data", "tb3_like.urdf.xacro")
PKG = os.path.join(HERE, "data", "tb3_like_description")
PACKAGES = {"tb3_like_description": PKG}

# The file's numbers (tb3_like.urdf.xacro and its common.xacro):
R_WHEEL, WHEEL_Y, W_WHEEL, M_WHEEL = 0.033, 0.080, 0.018, 0.0285
M_BASE, BASE_COM, BASE_Z, BASE_IZZ = 0.8255, (-0.032, 0.070), 0.010, 0.0020
R_CASTER, M_CASTER, CASTER = 0.006, 0.005, (-0.081, 0.050)
# By hand: the wheel joints sit at z = BASE_Z + 0.023 = 0.033 = R_WHEEL above base_footprint,
# so the floor is base_footprint's z = 0 and the axle midpoint is its origin.
MASS = M_BASE + 2 * M_WHEEL + 2 * M_CASTER  # every link, wheels included: 0.8925 kg
COM_X = (M_BASE * BASE_COM[0] + 2 * M_CASTER * CASTER[0]) / MASS  # wheels at x = 0
COM_Z = (M_BASE * (BASE_Z + BASE_COM[1]) + 2 * M_WHEEL * R_WHEEL + 2 * M_CASTER * R_CASTER) / MASS
# yaw inertia about the COM: each link's own izz in the base frame (a wheel's yaw axis is
# a diameter: m (3 r^2 + w^2) / 12; a ball's 2/5 m r^2) plus m times its squared distance
INERTIA = (
    BASE_IZZ
    + M_BASE * (BASE_COM[0] - COM_X) ** 2
    + 2 * (M_WHEEL * (3 * R_WHEEL**2 + W_WHEEL**2) / 12 + M_WHEEL * (COM_X**2 + WHEEL_Y**2))
    + 2 * (0.4 * M_CASTER * R_CASTER**2 + M_CASTER * ((CASTER[0] - COM_X) ** 2 + CASTER[1] ** 2))
)
WHEEL_INERTIA = M_WHEEL * R_WHEEL**2 / 2  # a solid cylinder about its axis


@pytest.fixture(scope="module")
def imported():
    return urdf.import_urdf(XACRO, packages=PACKAGES)


def test_geometry_and_mass_match_the_hand_derivation(imported):
    v = imported.values
    assert v["wheel_radius"] == pytest.approx(R_WHEEL, rel=1e-9)
    assert v["track_width"] == pytest.approx(2 * WHEEL_Y, rel=1e-9)
    assert v["mass"] == pytest.approx(MASS, rel=1e-12)
    assert v["com_x"] == pytest.approx(COM_X, rel=1e-9)
    assert v["com_y"] == pytest.approx(0.0, abs=1e-12)
    assert v["com_z"] == pytest.approx(COM_Z, rel=1e-6)  # cos(pi/2) rounding in the wheels
    assert v["inertia_com"] == pytest.approx(INERTIA, rel=1e-9)
    assert v["wheel_inertia"] == pytest.approx(WHEEL_INERTIA, rel=1e-9)
    casters = sorted((round(x, 9), round(y, 9), n) for x, y, n in imported.casters)
    assert casters == [
        (CASTER[0], -CASTER[1], "caster_right_link"),
        (CASTER[0], CASTER[1], "caster_left_link"),
    ]
    assert imported.wheel_joints == {"left": "wheel_left_joint", "right": "wheel_right_joint"}
    # the left joint's axis is z rolled by -pi/2 (+y: forward), the right's by +pi/2 (-y)
    assert imported.wheel_signs == {"left": 1, "right": -1}


def _etree_masses(text: str) -> dict:
    root = ET.fromstring(text)
    return {
        link.get("name"): float(m.get("value"))
        for link in root.iter("link")
        for m in link.iter("mass")
    }


def test_mass_is_the_sum_of_the_links_read_by_etree(imported):
    masses = _etree_masses(urdf.expand(XACRO, packages=PACKAGES))
    assert len(masses) == 5
    assert imported.values["mass"] == pytest.approx(math.fsum(masses.values()), rel=1e-12)


def test_xacro_argument_reaches_the_mass():
    imp = urdf.import_urdf(XACRO, args={"base_mass": "1.5"}, packages=PACKAGES)
    assert imp.values["mass"] == pytest.approx(MASS - M_BASE + 1.5, rel=1e-12)


def test_cli_writes_a_robot_file_that_loads_to_the_same_robot(tmp_path, capsys, imported):
    from wmr_jax.model import robot as R

    out = tmp_path / "robot.toml"
    rc, _, err = run_cli(
        ["import", "urdf", XACRO, "--package", f"tb3_like_description={PKG}", "--out", str(out)],
        capsys,
    )
    assert rc == 0, err
    text = out.read_text()
    for what in ("rotor_inertia", "gear_ratio", "mu", "torque_max", "wheel_speed_max"):
        assert f"# {what} =" in text  # listed, to be filled in
    assert "collision/geometry/cylinder radius of links wheel_left_link" in text
    assert 'wheel_joints = {left = "wheel_left_joint"' in text
    from_toml = R.load(str(out))
    direct = urdf_robot.to_robot(imported)
    assert from_toml == direct  # params, casters, com_z, wheel_joints, name
    assert from_toml.wheel_joints == ("wheel_left_joint", "wheel_right_joint")
    assert from_toml.com_z == pytest.approx(COM_Z, rel=1e-6)
    assert direct.params.to_dict()["d"] == pytest.approx(0.25 * 2 * WHEEL_Y)  # the default


def test_robot_flag_takes_a_urdf_like_its_toml(tmp_path, capsys):
    from tuning.cli.resolve import load_robot

    plain = tmp_path / "robot.urdf"
    plain.write_text(urdf.expand(XACRO, packages=PACKAGES))
    r = load_robot(str(plain))
    assert "defaults used: point_offset" in capsys.readouterr().err
    assert r.params.to_dict()["m"] == pytest.approx(MASS, rel=1e-6)
    assert r.name == "tb3_like"


def _urdf(tmp_path, body: str, name="r.urdf") -> str:
    p = tmp_path / name
    p.write_text(f'<?xml version="1.0"?><robot name="r">{body}</robot>')
    return str(p)


def _link(name, mass=1.0, xyz="0 0 0", geom=""):
    return (
        f'<link name="{name}"><inertial><origin xyz="{xyz}"/><mass value="{mass}"/>'
        '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>'
        f"{geom}</link>"
    )


def _joint(name, child, xyz, kind="continuous", rpy="-1.5707963267948966 0 0"):
    return (
        f'<joint name="{name}" type="{kind}"><parent link="base"/><child link="{child}"/>'
        f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="0 0 1"/></joint>'
    )


WHEEL_GEOM = '<collision><geometry><cylinder radius="0.05" length="0.02"/></geometry></collision>'


def test_no_differential_drive_is_refused_with_its_joints(tmp_path, capsys):
    f = _urdf(
        tmp_path,
        _link("base")
        + _link("a", geom=WHEEL_GEOM)
        + _joint("j_a", "a", "0 0.1 0.05")
        + _link("b")
        + _joint("j_b", "b", "0 -0.1 0.05", kind="revolute"),
    )
    err = one_line_error(capsys, ["import", "urdf", f])
    assert "no recognisable differential drive" in err and "j_a (continuous)" in err
    assert "j_b (revolute)" in err


def test_com_behind_the_casters_is_refused_naming_the_urdf_element(tmp_path, capsys):
    ball = '<collision><geometry><sphere radius="0.01"/></geometry></collision>'
    f = _urdf(
        tmp_path,
        _link("base", mass=5.0, xyz="-0.5 0 0.1")  # far behind the caster at x = -0.2
        + _link("wl", 0.5, geom=WHEEL_GEOM)
        + _joint("left", "wl", "0 0.15 0.05")
        + _link("wr", 0.5, geom=WHEEL_GEOM)
        + _joint("right", "wr", "0 -0.15 0.05")
        + _link("c", 0.1, geom=ball)
        + _joint("cj", "c", "-0.2 0 0.01", kind="fixed", rpy="0 0 0"),
    )
    err = one_line_error(capsys, ["import", "urdf", f])
    assert "support polygon" in err and "com_x" in err and "inertial/origin" in err
    assert "casters from the lowest collision geometry of links c" in err


def test_wheel_radius_in_centimetres_is_refused_naming_the_cylinder(tmp_path, capsys):
    cm = WHEEL_GEOM.replace('radius="0.05"', 'radius="3.3"')  # 3.3 cm typed as 3.3
    f = _urdf(
        tmp_path,
        _link("base", mass=5.0, xyz="0 0 3.35")
        + _link("wl", 0.5, geom=cm)
        + _joint("left", "wl", "0 0.15 3.3")
        + _link("wr", 0.5, geom=cm)
        + _joint("right", "wr", "0 -0.15 3.3"),
    )
    err = one_line_error(capsys, ["import", "urdf", f])
    assert "wheel_radius" in err and "centimetres" in err
    assert "collision/geometry/cylinder radius of links wl, wr" in err


def test_missing_package_folder_is_named(capsys):
    err = one_line_error(capsys, ["import", "urdf", XACRO])
    assert "--package tb3_like_description=DIR" in err


def test_missing_extra_is_one_line_naming_it(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "yourdfpy", None)
    f = _urdf(tmp_path, _link("base"))
    err = one_line_error(capsys, ["import", "urdf", f])
    assert 'pip install "wmr-jax[urdf]"' in err


@pytest.mark.slow
def test_tune_runs_on_robot_urdf(tmp_path, capsys):
    plain = tmp_path / "robot.urdf"
    plain.write_text(urdf.expand(XACRO, packages=PACKAGES))
    argv = ["tune", "--robot", str(plain), "--t-final", "2", "--scenarios", "2"]
    argv += ["--heldout", "2", "--steps", "2", "--no-stress", "--no-plots", "--no-progress"]
    rc, out, err = run_cli(argv + ["--out", str(tmp_path / "run")], capsys)
    assert rc == 0, err
    assert (tmp_path / "run" / "gains.json").is_file()
    assert "defaults used: point_offset" in err


# ------------------------------------------------ casters from collision meshes
def _mesh_robot(tmp_path, mesh_xml: str, caster_xyz="-0.2 0.03 0.02") -> str:
    """Two wheels of radius 0.05 on an axle 0.05 above the floor and one caster link
    whose collision is ``mesh_xml``, at ``caster_xyz`` in the base frame."""
    return _urdf(
        tmp_path,
        _link("base", mass=5.0, xyz="-0.05 0 0.1")
        + _link("wl", 0.5, geom=WHEEL_GEOM)
        + _joint("left", "wl", "0 0.15 0.05")
        + _link("wr", 0.5, geom=WHEEL_GEOM)
        + _joint("right", "wr", "0 -0.15 0.05")
        + _link("c", 0.1, geom=f"<collision><geometry>{mesh_xml}</geometry></collision>")
        + _joint("cj", "c", caster_xyz, kind="fixed", rpy="0 0 0"),
    )


def _box_stl(path, extents, centre) -> None:
    trimesh = pytest.importorskip("trimesh")
    box = trimesh.creation.box(extents=extents)
    box.apply_translation(centre)
    box.export(str(path))


def test_caster_from_a_mesh_in_millimetres(tmp_path):
    # a 20 x 10 x 40 mm block, centred 5 mm ahead of its frame and 20 mm below it, in
    # millimetres (scale 0.001): its flat bottom is 40 mm below its frame; at z = 0.065
    # that is 25 mm above the floor, out of the 5 mm tolerance: no floor contact
    _box_stl(tmp_path / "caster.stl", (20.0, 10.0, 40.0), (5.0, 0.0, -20.0))
    mesh = '<mesh filename="caster.stl" scale="0.001 0.001 0.001"/>'
    above = urdf.import_urdf(_mesh_robot(tmp_path, mesh, caster_xyz="-0.2 0.03 0.065"))
    assert above.casters == ()
    # at z = 0.04 the bottom is on the floor: a caster at its centre, 5 mm ahead of x
    on = urdf.import_urdf(_mesh_robot(tmp_path, mesh, caster_xyz="-0.2 0.03 0.04"))
    ((x, y, link),) = on.casters
    assert link == "c"
    assert x == pytest.approx(-0.2 + 0.005, abs=1e-9) and y == pytest.approx(0.03, abs=1e-9)


def test_caster_mesh_through_package_uri_and_a_missing_file(tmp_path, capsys):
    pkg = tmp_path / "my_description"
    (pkg / "meshes").mkdir(parents=True)
    _box_stl(pkg / "meshes" / "ball.stl", (0.02, 0.02, 0.02), (0.0, 0.0, 0.0))
    mesh = '<mesh filename="package://my_description/meshes/ball.stl"/>'
    f = _mesh_robot(tmp_path, mesh, caster_xyz="-0.2 0 0.01")
    imp = urdf.import_urdf(f, packages={"my_description": str(pkg)})
    assert [(round(x, 9), round(y, 9), n) for x, y, n in imp.casters] == [(-0.2, 0.0, "c")]
    err = one_line_error(capsys, ["import", "urdf", f])  # no --package
    assert "link c" in err and "--package my_description=DIR" in err
    gone = _mesh_robot(tmp_path, '<mesh filename="meshes/gone.stl"/>')
    err = one_line_error(capsys, ["import", "urdf", gone])
    assert "link c" in err and "gone.stl" in err and "does not exist" in err


# ------------------------------------- --arg / --package on every command with --robot
ROBOT_COMMANDS = (
    ["simulate"],
    ["tune"],
    ["montecarlo", "--n", "4"],
    ["stress"],
    ["check-tdc"],
    ["export", "--format", "ros2_control"],
    ["import", "path", "log"],
)


@pytest.mark.parametrize("cmd", ROBOT_COMMANDS, ids=lambda c: c[0])
def test_package_and_arg_reach_the_robot_on_every_command(cmd, capsys):
    from tuning.cli import build_parser
    from tuning.cli.resolve import load_robot

    argv = cmd + ["--robot", XACRO, "--package", f"tb3_like_description={PKG}"]
    args = build_parser().parse_args(argv + ["--arg", "base_mass:=1.5"])
    r = load_robot(args.robot, cli=args)
    assert r.params.to_dict()["m"] == pytest.approx(MASS - M_BASE + 1.5, rel=1e-6)
    args = build_parser().parse_args(argv)
    assert load_robot(args.robot, cli=args).params.to_dict()["m"] == pytest.approx(MASS, rel=1e-6)


def test_robot_file_resolves_find_with_package_and_refuses_it_unused(tmp_path, capsys):
    from tuning.cli import build_parser
    from tuning.cli.resolve import robot_file

    args = build_parser().parse_args(
        ["check-tdc", "--robot", XACRO, "--package", f"tb3_like_description={PKG}"]
    )
    assert robot_file(args).wheel_joints == ("wheel_left_joint", "wheel_right_joint")
    err = one_line_error(capsys, ["check-tdc", "--robot", XACRO])
    assert "$(find tb3_like_description)" in err and "--package tb3_like_description=DIR" in err
    toml = tmp_path / "r.toml"
    toml.write_text(urdf_robot.to_toml(urdf.import_urdf(XACRO, packages=PACKAGES)))
    err = one_line_error(capsys, ["check-tdc", "--robot", str(toml), "--package", "a=b"])
    assert "--package applies to a --robot or --nominal .urdf/.xacro file" in err
    err = one_line_error(capsys, ["check-tdc", "--robot", XACRO, "--arg", "m=1"])
    assert "--arg must be NAME:=VALUE" in err


def test_every_parser_with_robot_has_package_and_arg():
    import argparse

    from tuning.cli import build_parser

    def walk(p, name):
        opts = {o for a in p._actions for o in a.option_strings}
        yield name, opts
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                for sub, sp in a.choices.items():
                    yield from walk(sp, f"{name} {sub}")

    with_robot = [(n, o) for n, o in walk(build_parser(), "wmr") if "--robot" in o]
    assert len(with_robot) >= len(ROBOT_COMMANDS)
    for name, opts in with_robot:
        assert {"--package", "--arg"} <= opts, name
