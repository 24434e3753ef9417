"""wmr export --format ros2_control | path: the parameter file against a schema of what
ros2_control loads, per distro; update_rate an integer; the acceleration limits against
the constrained dynamics; the reference trajectory as CSV and as bags."""

import math
import os

import numpy as np
import pytest

import wmr_jax as W
from tests.helpers import one_line_error, run_cli
from wmr_jax import io
from wmr_jax.io import export_ros2 as X

yaml = pytest.importorskip("yaml")

HERE = os.path.dirname(__file__)
ROBOT_70 = os.path.join(HERE, "..", "examples", "robot_70kg.toml")
G = W.gains(lam=[0.01, 2.0, 1.5, 2.0, 2.0], psi=0.3, eps=0.2)

# The schema. Sources, read from the repositories' branches:
# - ros-controls/ros2_controllers, diff_drive_controller/src/diff_drive_controller_parameter.yaml
#   (generate_parameter_library definitions): branch humble at ad559d9c8, jazzy at ed360c97d.
# - ros-controls/ros2_control, controller_manager: jazzy at 9ffbf97fd,
#   controller_manager/src/controller_manager_parameters.yaml declares `update_rate: {type: int}`;
#   humble at 0941f73c3 reads it with get_parameter("update_rate", update_rate_) into an
#   `unsigned int` (controller_manager.hpp), so an integer there too. Each controller is
#   named under the manager's parameters with its `type` (a string) in both.
_COMMON = {
    "left_wheel_names": "string_array",
    "right_wheel_names": "string_array",
    "wheel_separation": "double",
    "wheel_radius": "double",
    "wheel_separation_multiplier": "double",
    "left_wheel_radius_multiplier": "double",
    "right_wheel_radius_multiplier": "double",
    "tf_frame_prefix_enable": "bool",
    "tf_frame_prefix": "string",
    "odom_frame_id": "string",
    "base_frame_id": "string",
    "pose_covariance_diagonal": "double_array",
    "twist_covariance_diagonal": "double_array",
    "open_loop": "bool",
    "position_feedback": "bool",
    "enable_odom_tf": "bool",
    "cmd_vel_timeout": "double",
    "publish_limited_velocity": "bool",
    "velocity_rolling_window_size": "int",
    "publish_rate": "double",
}
_HUMBLE_AXIS = {
    "has_velocity_limits": "bool",
    "has_acceleration_limits": "bool",
    "has_jerk_limits": "bool",
    "max_velocity": "double",
    "min_velocity": "double",
    "max_acceleration": "double",
    "min_acceleration": "double",
    "max_jerk": "double",
    "min_jerk": "double",
}
# Jazzy: has_*_limits and min_acceleration still declared but deprecated ("set the
# respective limits to .NAN for deactivation", "use max_deceleration"): not written.
_JAZZY_AXIS = {
    "max_velocity": "double",
    "min_velocity": "double",
    "max_acceleration": "double",
    "max_deceleration": "double",
    "max_acceleration_reverse": "double",
    "max_deceleration_reverse": "double",
    "max_jerk": "double",
    "min_jerk": "double",
}
DIFF_DRIVE = {
    "humble": {
        **_COMMON,
        "wheels_per_side": "int",
        "use_stamped_vel": "bool",
        **{f"{a}.{k}": t for a in ("linear.x", "angular.z") for k, t in _HUMBLE_AXIS.items()},
    },
    "jazzy": {
        **_COMMON,
        **{f"{a}.{k}": t for a in ("linear.x", "angular.z") for k, t in _JAZZY_AXIS.items()},
    },
}
REQUIRED = ("left_wheel_names", "right_wheel_names", "wheel_separation", "wheel_radius")


def _is(value, kind: str) -> bool:
    if kind == "int":
        return isinstance(value, int) and not isinstance(value, bool)
    if kind == "double":
        return isinstance(value, float)
    if kind == "bool":
        return isinstance(value, bool)
    if kind == "string":
        return isinstance(value, str)
    if kind == "string_array":
        return isinstance(value, list) and value and all(isinstance(v, str) for v in value)
    if kind == "double_array":
        return isinstance(value, list) and all(isinstance(v, float) for v in value)
    raise AssertionError(kind)


def _flat(d: dict, pre: str = "") -> dict:
    out = {}
    for k, v in d.items():
        out.update(_flat(v, f"{pre}{k}.") if isinstance(v, dict) else {pre + k: v})
    return out


def check_schema(doc: dict, distro: str, controller="diff_drive_controller") -> dict:
    """Every key of the file's manager and controller nodes has the schema's type."""
    cm = doc["controller_manager"]["ros__parameters"]
    assert set(cm) == {"update_rate", controller}
    assert _is(cm["update_rate"], "int") and cm["update_rate"] > 0
    assert cm[controller] == {"type": "diff_drive_controller/DiffDriveController"}
    params = _flat(doc[controller]["ros__parameters"])
    schema = DIFF_DRIVE[distro]
    for key, value in params.items():
        assert key in schema, f"{distro}: {key} is not a diff_drive_controller parameter"
        assert _is(value, schema[key]), f"{distro}: {key} = {value!r} is not {schema[key]}"
    for key in REQUIRED:
        assert key in params
    assert params["wheel_separation"] > 0 and params["wheel_radius"] > 0
    for a in ("linear.x", "angular.z"):
        assert params[f"{a}.max_velocity"] >= 0 and params[f"{a}.min_velocity"] <= 0
        if distro == "jazzy" and f"{a}.max_deceleration" in params:
            assert params[f"{a}.max_deceleration"] <= 0  # lt_eq_or_nan<> [0.0]
    return params


@pytest.fixture
def gains_file(tmp_path):
    f = tmp_path / "g.json"
    io.save_gains(f, G, controller="smctd", td=0.1, path="circle")
    return str(f)


@pytest.mark.parametrize("distro", ["humble", "jazzy"])
def test_ros2_control_file_passes_the_schema(tmp_path, capsys, gains_file, distro):
    out = tmp_path / "r2c.yaml"
    argv = ["export", "--gains", gains_file, "--format", "ros2_control", "--wheels", "wl,wr"]
    argv += ["--robot", ROBOT_70, "--ros-distro", distro, "--out", str(out)]
    rc, _, err = run_cli(argv, capsys)
    assert rc == 0, err
    text = out.read_text()
    doc = yaml.safe_load(text)
    params = check_schema(doc, distro)
    assert doc["controller_manager"]["ros__parameters"]["update_rate"] == 10  # 1 / 0.1 s
    assert params["left_wheel_names"] == ["wl"] and params["right_wheel_names"] == ["wr"]
    # the gains file stores no nominal model: the --robot's (robot_70kg.toml) is it
    assert params["wheel_separation"] == 0.5 and params["wheel_radius"] == 0.1
    # its limits: wheel_speed_max 15 rad/s x r = 1.5 m/s is above its v_max 1.2 m/s;
    # angular 2 x 15 rad/s x 0.1 m / 0.5 m = 6 rad/s
    assert params["linear.x.max_velocity"] == 1.2
    assert params["angular.z.max_velocity"] == pytest.approx(6.0, rel=1e-6)
    law = doc["wmr_controller"]["ros__parameters"]
    assert law["controller"] == "smctd" and law["gains"]["psi"][0] == pytest.approx(0.3)
    assert "is not run by any stock" in text and "--format c" in text


def test_the_key_sets_of_the_two_distros_differ_where_the_definitions_do(gains_file, capsys):
    texts = {}
    for distro in ("humble", "jazzy"):
        argv = ["export", "--gains", gains_file, "--format", "ros2_control"]
        rc, out, err = run_cli(argv + ["--wheels", "l,r", "--ros-distro", distro], capsys)
        assert rc == 0, err
        texts[distro] = _flat(yaml.safe_load(out)["diff_drive_controller"]["ros__parameters"])
    assert "linear.x.has_velocity_limits" in texts["humble"]
    assert "linear.x.has_velocity_limits" not in texts["jazzy"]
    # no torque limit and the circle's constant speed: no acceleration limit at all
    assert texts["humble"]["linear.x.has_acceleration_limits"] is False
    assert "linear.x.max_acceleration" not in texts["jazzy"]


def test_update_rate_is_an_integer_and_a_fractional_rate_is_refused(tmp_path, capsys):
    assert X.update_rate(0.1) == 10 and X.update_rate(0.002) == 500
    assert isinstance(X.update_rate(0.01), int)
    with pytest.raises(ValueError, match=r"0\.030303 s \(33 Hz\) and 0\.0294118 s \(34 Hz\)"):
        X.update_rate(0.0299)  # 33.44 Hz
    f = tmp_path / "g.json"
    io.save_gains(f, G, controller="smctd", td=0.03, path="circle")  # 33.3 Hz
    argv = ["export", "--gains", str(f), "--format", "ros2_control", "--wheels", "l,r"]
    err = one_line_error(capsys, argv)
    assert "update_rate is an integer" in err and "0.030303 s (33 Hz)" in err


def test_wheel_names_are_required(gains_file, capsys):
    err = one_line_error(capsys, ["export", "--gains", gains_file, "--format", "ros2_control"])
    assert "wheel_joints" in err and "--wheels" in err


def test_torque_implied_accelerations_match_the_constrained_dynamics(x64):
    """From standstill, torque_max on both wheels (then opposite): the KKT solution of eq.
    (9) (dynamics.constrained_accel) gives the axle's and the heading's acceleration."""
    from wmr_jax.model import dynamics as D

    p = W.RobotParams.from_toml(ROBOT_70)
    lin, ang = X._torque_implied(p, 6.0)
    import jax.numpy as jnp

    q = qd = jnp.zeros(5)
    r = p.to_dict()["r"]
    fwd = np.asarray(D.constrained_accel(p, q, qd, jnp.array([6.0, 6.0]))[0])
    turn = np.asarray(D.constrained_accel(p, q, qd, jnp.array([6.0, -6.0]))[0])
    assert lin == pytest.approx(r * (fwd[3] + fwd[4]) / 2, rel=1e-9)
    assert ang == pytest.approx(abs(turn[2]), rel=1e-9)


def test_reference_as_csv_and_as_bags(tmp_path, capsys, gains_file):
    argv = ["export", "--gains", gains_file, "--format", "path", "--t-final", "2"]
    rc, out, err = run_cli(argv, capsys)
    assert rc == 0, err
    rows = [ln for ln in out.splitlines() if not ln.startswith("#")]
    assert rows[0].split(",") == list(X.REF_COLUMNS)
    a = np.array([[float(v) for v in ln.split(",")] for ln in rows[1:]])
    assert a.shape == (21, 9) and a[1, 0] == pytest.approx(0.1)
    pytest.importorskip("rosbags")
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    for name in ("ref.bag", "ref2"):
        bag = tmp_path / name
        rc, _, err = run_cli(argv + ["--out", str(bag)], capsys)
        assert rc == 0, err
        store = Stores.ROS1_NOETIC if name.endswith(".bag") else Stores.ROS2_HUMBLE
        with AnyReader([bag], default_typestore=get_typestore(store)) as reader:
            [(conn, _, raw)] = list(reader.messages())
            msg = reader.deserialize(raw, conn.msgtype)
        assert conn.msgtype == "nav_msgs/msg/Path" and len(msg.poses) == 21
        last = msg.poses[-1].pose
        assert (last.position.x, last.position.y) == pytest.approx((a[-1, 1], a[-1, 2]), abs=1e-8)
        yaw = 2 * math.atan2(last.orientation.z, last.orientation.w)
        assert yaw == pytest.approx(a[-1, 3], abs=1e-7)


def test_wheel_names_come_from_a_urdf_robot(tmp_path, capsys, gains_file):
    pytest.importorskip("yourdfpy")
    from wmr_jax.io import urdf

    data = os.path.join(HERE, "data")
    robot = tmp_path / "robot.urdf"
    packages = {"tb3_like_description": os.path.join(data, "tb3_like_description")}
    robot.write_text(urdf.expand(os.path.join(data, "tb3_like.urdf.xacro"), packages=packages))
    argv = ["export", "--gains", gains_file, "--format", "ros2_control", "--robot", str(robot)]
    rc, out, err = run_cli(argv, capsys)
    assert rc == 0, err
    params = check_schema(yaml.safe_load(out), "humble")
    assert params["left_wheel_names"] == ["wheel_left_joint"]
    assert params["right_wheel_names"] == ["wheel_right_joint"]
    assert params["wheel_separation"] == 0.16 and params["wheel_radius"] == 0.033


def _two_wheel_urdf(path, right_axis: str) -> str:
    """Wheels of radius 0.05 on joints 0.15 m left and right of the base, axes as given
    (no joint rotation: the axis is in the base frame), one ball caster behind."""
    link = (
        '<link name="{n}"><inertial><mass value="{m}"/><inertia ixx="0.01" ixy="0" ixz="0" '
        'iyy="0.01" iyz="0" izz="0.01"/></inertial>{g}</link>'
    )
    cyl = (
        '<collision><origin rpy="1.5707963267948966 0 0"/><geometry>'
        '<cylinder radius="0.05" length="0.02"/></geometry></collision>'
    )

    def joint(n, child, y, axis, kind="continuous", z=0.05):
        return (
            f'<joint name="{n}" type="{kind}"><parent link="base"/><child link="{child}"/>'
            f'<origin xyz="{"-0.2" if kind == "fixed" else "0"} {y} {z}"/>'
            f'<axis xyz="{axis}"/></joint>'
        )

    ball = '<collision><geometry><sphere radius="0.01"/></geometry></collision>'
    body = (
        link.format(n="base", m=5.0, g="")
        + link.format(n="wl", m=0.5, g=cyl)
        + joint("left_j", "wl", 0.15, "0 1 0")
        + link.format(n="wr", m=0.5, g=cyl)
        + joint("right_j", "wr", -0.15, right_axis)
        + link.format(n="c", m=0.1, g=ball)
        + joint("cj", "c", 0, "0 0 1", kind="fixed", z=0.01)
    )
    path.write_text(f'<?xml version="1.0"?><robot name="r">{body}</robot>')
    return str(path)


@pytest.mark.parametrize("right_axis,sign", [("0 1 0", 1), ("0 -1 0", -1)])
def test_wheel_signs_reach_the_robot_file_and_the_exports(
    tmp_path, capsys, gains_file, right_axis, sign
):
    pytest.importorskip("yourdfpy")
    from wmr_jax.io import urdf, urdf_robot

    f = _two_wheel_urdf(tmp_path / "r.urdf", right_axis)
    imp = urdf.import_urdf(f)
    assert imp.wheel_signs == {"left": 1, "right": sign}
    toml = tmp_path / "r.toml"
    toml.write_text(urdf_robot.to_toml(imp))
    assert f"wheel_signs = {{left = 1, right = {sign}}}" in toml.read_text()
    assert W.load_robot(str(toml)).wheel_signs == (1, sign) == urdf_robot.to_robot(imp).wheel_signs
    for robot in (f, str(toml)):  # the URDF itself and its robot file
        argv = ["export", "--gains", gains_file, "--format", "ros2_control", "--robot", robot]
        rc, out, err = run_cli(argv, capsys)
        assert rc == 0, err
        check_schema(yaml.safe_load(out), "humble")  # the signs are comments there
        law = yaml.safe_load(out)["wmr_controller"]["ros__parameters"]
        assert (law["wheel_sign_left"], law["wheel_sign_right"]) == (1.0, float(sign))
        flipped = "a positive velocity of right_j rolls the wheel BACKWARD" in out
        assert flipped == (sign == -1)
    c = io.export.export_gains_file(gains_file, "c", wheel_signs={"left": 1, "right": sign})
    assert f"#define WMR_WHEEL_SIGN_RIGHT WMR_R({float(sign)!r})" in c
    assert "#define WMR_WHEEL_SIGN_LEFT WMR_R(1.0)" in c


def test_wheel_signs_default_from_the_gains_files_robot(tmp_path, gains_file):
    import json

    from wmr_jax.model.robot import Robot

    doc = json.loads(open(gains_file).read())
    robot = Robot(W.RobotParams.drishti(), wheel_signs=(-1, 1))
    doc["robot"] = robot.to_dict()
    assert Robot.from_dict(doc["robot"]) == robot  # the record keeps them
    with pytest.raises(ValueError, match="wheel_signs.left must be 1 or -1, got 2"):
        Robot.from_dict(dict(doc["robot"], wheel_signs={"left": 2, "right": 1}))
    f = tmp_path / "g2.json"
    f.write_text(json.dumps(doc))
    law = yaml.safe_load(io.export.export_gains_file(str(f), "yaml"))
    assert law["wmr_controller"]["ros__parameters"]["wheel_sign_left"] == -1.0
    plain = yaml.safe_load(io.export.export_gains_file(gains_file, "yaml"))
    assert "wheel_sign_left" not in plain["wmr_controller"]["ros__parameters"]
    assert "(not stated in the robot file: 1 assumed)" in io.export.export_gains_file(
        gains_file, "c"
    )


@pytest.mark.parametrize("distro,version", [("humble", 5), ("jazzy", 9)])
def test_reference_bag_metadata_version_per_distro(tmp_path, capsys, gains_file, distro, version):
    """Humble's rosbag2 (0.15.x, bag_metadata.hpp version 5) decodes the fields of 5, with
    offered_qos_profiles a YAML string; Jazzy's (0.26.x) writes 9. No ROS install here:
    the file is checked against those versions' fields, and rosbags reads it back."""
    pytest.importorskip("rosbags")
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    bag = tmp_path / distro
    argv = ["export", "--gains", gains_file, "--format", "path", "--t-final", "1"]
    rc, _, err = run_cli(argv + ["--ros-distro", distro, "--out", str(bag)], capsys)
    assert rc == 0, err
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == version and info["storage_identifier"] == "sqlite3"
    [db] = info["relative_file_paths"]
    assert db.endswith(".db3") and (bag / db).is_file()
    [topic] = info["topics_with_message_count"]
    meta = topic["topic_metadata"]
    assert meta["type"] == "nav_msgs/msg/Path" and topic["message_count"] == 1
    if distro == "humble":  # exactly the fields of version 5
        assert set(info) == set(X._V5_KEYS)
        assert set(meta) == set(X._V5_TOPIC) and isinstance(meta["offered_qos_profiles"], str)
    else:
        assert "type_description_hash" in meta and "ros_distro" in info
    store = Stores.ROS2_HUMBLE if distro == "humble" else Stores.ROS2_JAZZY
    with AnyReader([bag], default_typestore=get_typestore(store)) as reader:
        [(conn, _, raw)] = list(reader.messages())
        msg = reader.deserialize(raw, conn.msgtype)
    assert len(msg.poses) == 11  # t = 0, 0.1, ..., 1 s
