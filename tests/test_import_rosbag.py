"""wmr import path: ROS 2 bags (sqlite3 and mcap) and a ROS 1 bag written here with rosbags'
writers, Odometry of base_footprint on a known path (an arc of radius R driven with a smooth
speed profile and a standstill at either end), against the tracked point of the model."""

import math
import os

import numpy as np
import pytest

from tests.helpers import one_line_error, run_cli

pytest.importorskip("rosbags")
pytest.importorskip("yourdfpy")

from rosbags.typesys import Stores, get_typestore  # noqa: E402

HERE = os.path.dirname(__file__)
XACRO = os.path.join(HERE, "data", "tb3_like.urdf.xacro")
PKG = os.path.join(HERE, "data", "tb3_like_description")

R_ARC = 1.0  # m: the axle midpoint's turn radius
V0 = 0.10  # m/s cruise
T_STILL, T_RAMP, T_CRUISE = 1.0, 2.0, 6.0  # s
HZ = 20.0
T0 = 100.0  # s: the first header.stamp


def _speed(t):
    """Standstill, a smooth (cosine) ramp up, cruise, a ramp down, standstill."""
    t = np.asarray(t, float)
    up = np.clip((t - T_STILL) / T_RAMP, 0, 1)
    down = np.clip((t - T_STILL - T_RAMP - T_CRUISE) / T_RAMP, 0, 1)
    return V0 * 0.5 * ((1 - np.cos(np.pi * up)) - (1 - np.cos(np.pi * down)))


def _truth(noise=0.0, seed=0):
    """(t, x, y, yaw) of base_footprint (on the axle midpoint) at HZ; x, y with ``noise``."""
    t = np.arange(0.0, 2 * T_STILL + 2 * T_RAMP + T_CRUISE, 1 / HZ)
    fine = np.linspace(0, t[-1], 200 * t.size)
    s = np.interp(t, fine, np.concatenate([[0], np.cumsum(np.diff(fine) * _speed(fine[1:]))]))
    psi = s / R_ARC
    x, y = R_ARC * np.sin(psi), R_ARC * (1 - np.cos(psi))
    rng = np.random.default_rng(seed)
    return t, x + rng.normal(0, noise, t.size), y + rng.normal(0, noise, t.size), psi


def tracked(psi, d):
    """The tracked point d ahead of the axle midpoint at heading psi on the arc."""
    return R_ARC * np.sin(psi) + d * np.cos(psi), R_ARC * (1 - np.cos(psi)) + d * np.sin(psi)


def _odometry(ts, t, x, y, yaw, seq=None):
    T = ts.types
    sec = int(math.floor(T0 + t))
    stamp = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=int(round((T0 + t - sec) * 1e9)))
    ros1 = {} if seq is None else {"seq": seq}  # ROS 1's Header has a sequence number
    return T["nav_msgs/msg/Odometry"](
        header=T["std_msgs/msg/Header"](**ros1, stamp=stamp, frame_id="odom"),
        child_frame_id="base_footprint",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
                orientation=T["geometry_msgs/msg/Quaternion"](
                    x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
                ),
            ),
            covariance=np.zeros(36),
        ),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](
                linear=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
            ),
            covariance=np.zeros(36),
        ),
    )


def _pose_stamped(ts, t, x, y, yaw, seq=None):
    """The pose of an Odometry message as a PoseStamped (its frame is not in the message)."""
    odo = _odometry(ts, t, x, y, yaw, seq)
    return ts.types["geometry_msgs/msg/PoseStamped"](header=odo.header, pose=odo.pose.pose)


def write_bag(path, kind: str, noise=0.0, extra_topic=False, pose=False):
    """A bag of /odom (``pose``: PoseStamped on /pose): kind 'db3', 'mcap' (ROS 2 folders)
    or 'bag' (ROS 1)."""
    mtype = "geometry_msgs/msg/PoseStamped" if pose else "nav_msgs/msg/Odometry"
    make = _pose_stamped if pose else _odometry
    t, x, y, yaw = _truth(noise)
    if kind == "bag":
        from rosbags.rosbag1 import Writer

        ts, ser = get_typestore(Stores.ROS1_NOETIC), "serialize_ros1"
        w = Writer(path)
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        ts, ser = get_typestore(Stores.ROS2_HUMBLE), "serialize_cdr"
        plug = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
        w = Writer(path, version=8, storage_plugin=plug)
    with w:
        conn = w.add_connection("/pose" if pose else "/odom", mtype, typestore=ts)
        if extra_topic:
            other = w.add_connection("/chatter", "std_msgs/msg/String", typestore=ts)
            msg = ts.types["std_msgs/msg/String"](data="hi")
            w.write(other, int(T0 * 1e9), getattr(ts, ser)(msg, "std_msgs/msg/String"))
        for k in range(t.size):
            msg = make(ts, t[k], x[k], y[k], yaw[k], seq=k if kind == "bag" else None)
            w.write(conn, int((T0 + t[k]) * 1e9), getattr(ts, ser)(msg, mtype))
    return str(path)


@pytest.fixture(scope="module")
def robot_urdf(tmp_path_factory):
    from wmr_jax.io import urdf

    p = tmp_path_factory.mktemp("robot") / "robot.urdf"
    p.write_text(urdf.expand(XACRO, packages={"tb3_like_description": PKG}))
    return str(p)


def _read(out):
    rows = [ln for ln in open(out).read().splitlines() if ln and not ln.startswith("#")]
    assert rows[0] == "t,x,y,yaw"
    a = np.array([[float(v) for v in ln.split(",")] for ln in rows[1:]])
    return a[:, 0], a[:, 1], a[:, 2], a[:, 3]


D = 0.04  # the tb3-like URDF's default point_offset: track_width / 4


@pytest.mark.parametrize("kind", ["db3", "mcap", "bag"])
def test_exact_odometry_moves_to_the_tracked_point(tmp_path, capsys, robot_urdf, kind):
    bag = write_bag(tmp_path / ("run.bag" if kind == "bag" else "run"), kind)
    out = tmp_path / "path.csv"
    argv = ["import", "path", bag, "--robot", robot_urdf, "--smooth", "none", "--out", str(out)]
    rc, _, err = run_cli(argv, capsys)
    assert rc == 0, err
    t, x, y, yaw = _read(out)
    tx, ty = tracked(yaw, D)
    assert np.max(np.hypot(x - tx, y - ty)) < 1e-6  # the CSV's 7 decimals
    # trimmed: the first and last rows are the last still and first still samples
    assert t[0] == 0.0 and t[-1] < 2 * T_RAMP + T_CRUISE + 2 / HZ
    step = np.hypot(np.diff(x), np.diff(y))
    assert step[0] > 0 and step[-1] > 0


def test_noisy_odometry_imports_within_a_millimetre_and_is_accepted(tmp_path, capsys, robot_urdf):
    import wmr_jax
    from tuning.cli.resolve import load_robot

    bag = write_bag(tmp_path / "run", "db3", noise=0.001)
    out = tmp_path / "path.csv"
    rc, _, err = run_cli(["import", "path", bag, "--robot", robot_urdf, "--out", str(out)], capsys)
    assert rc == 0, err
    assert "positions smoothed" in err
    t, x, y, yaw = _read(out)
    ex, ey = x - tracked(yaw, D)[0], y - tracked(yaw, D)[1]
    err = np.hypot(ex, ey)
    # the offset: the mean error along the heading (a wrong d shows here in full)
    assert abs(np.mean(ex * np.cos(yaw) + ey * np.sin(yaw))) < 1e-3
    assert np.sqrt(np.mean(err**2)) < 1e-3
    # a smoothing spline is least certain at its ends: within 1 mm away from them (seed 0:
    # 0.52 mm; 2.8 mm in the first and last second)
    inner = (t > 1.0) & (t < t[-1] - 1.0)
    assert np.max(err[inner]) < 1e-3
    wmr_jax.paths.from_csv(str(out), params=load_robot(robot_urdf).params)  # no --smooth


def test_missing_topic_and_unsupported_type_name_the_bag_topics(tmp_path, capsys):
    bag = write_bag(tmp_path / "run", "db3", extra_topic=True)
    err = one_line_error(capsys, ["import", "path", bag, "--topic", "/pose"])
    assert "no topic '/pose'" in err and "/odom (nav_msgs/msg/Odometry)" in err
    err = one_line_error(capsys, ["import", "path", bag, "--topic", "/chatter"])
    assert "std_msgs/msg/String" in err and "/odom (nav_msgs/msg/Odometry)" in err


def test_frame_offset_places_the_logged_frame(tmp_path, capsys):
    """A robot file has no frames: --frame-offset X says the logged frame is X ahead of the
    axle midpoint, so the tracked point is d - X ahead of it (Drishti: d = 0.1 m)."""
    bag = write_bag(tmp_path / "run", "db3")
    out = tmp_path / "p.csv"
    argv = ["import", "path", bag, "--frame-offset", "0.03", "--smooth", "none"]
    rc, _, err = run_cli(argv + ["--out", str(out)], capsys)
    assert rc == 0, err
    t, x, y, yaw = _read(out)
    tx, ty = tracked(yaw, 0.10 - 0.03)
    assert np.max(np.hypot(x - tx, y - ty)) < 1e-6


def test_pose_stamped_of_a_named_frame(tmp_path, capsys, robot_urdf):
    """PoseStamped carries no child frame: --frame names it (here a caster link 81 mm
    behind and 50 mm left of the axle midpoint), and the tracked point is placed from it."""
    bag = write_bag(tmp_path / "run", "mcap", pose=True)
    out = tmp_path / "p.csv"
    argv = ["import", "path", bag, "--topic", "/pose", "--robot", robot_urdf]
    argv += ["--frame", "caster_left_link", "--smooth", "none", "--out", str(out)]
    rc, _, err = run_cli(argv, capsys)
    assert rc == 0, err
    t, x, y, yaw = _read(out)
    # the logged poses are of the axle midpoint's path, taken as the caster's: the tracked
    # point is then d + 0.081 ahead and 0.05 right of the logged position
    c, s = np.cos(yaw), np.sin(yaw)
    bx, by = tracked(yaw, 0.0)
    ex, ey = bx + c * (D + 0.081) + s * 0.05, by + s * (D + 0.081) - c * 0.05
    assert np.max(np.hypot(x - ex, y - ey)) < 1e-6


@pytest.mark.slow
def test_tune_accepts_the_imported_path(tmp_path, capsys, robot_urdf):
    bag = write_bag(tmp_path / "run", "mcap", noise=0.001)
    out = tmp_path / "path.csv"
    rc, _, err = run_cli(["import", "path", bag, "--robot", robot_urdf, "--out", str(out)], capsys)
    assert rc == 0, err
    argv = ["tune", "--robot", robot_urdf, "--path", str(out), "--scenarios", "2"]
    argv += ["--heldout", "2", "--steps", "2", "--no-stress", "--no-plots", "--no-progress"]
    rc, _, err = run_cli(argv + ["--out", str(tmp_path / "tuned")], capsys)
    assert rc == 0, err


def test_missing_extra_is_one_line_naming_it(tmp_path, capsys, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "rosbags", None)
    monkeypatch.setitem(sys.modules, "rosbags.highlevel", None)
    err = one_line_error(capsys, ["import", "path", str(tmp_path / "none.bag")])
    assert 'pip install "wmr-jax[ros]"' in err
