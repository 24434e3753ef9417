"""ros2_control's configuration of the robot (``wmr export --format ros2_control``) and the
reference trajectory the firmware tracks (``--format path``: CSV, or a bag of
``nav_msgs/msg/Path``), docs/import.md.

diff_drive_controller commands wheel velocities from a twist; it does not run the tuned
torque-level law. That law runs in the robot's firmware or in the user's own effort
controller, from the C export (``--format c``); its parameters are written under their own
node (``export.to_yaml``) for that controller to read.

Keys and types per distro are those of ros2_controllers' diff_drive_controller parameter
definitions (``diff_drive_controller_parameter.yaml``) and ros2_control's controller
manager (``update_rate``: an integer, Hz) for Humble and Jazzy.
"""

from __future__ import annotations

import math

import numpy as np

from wmr_jax.io.export_c import num as _num

DISTROS = ("humble", "jazzy")
CONTROLLER_TYPE = "diff_drive_controller/DiffDriveController"
PATH_MARGIN = 1.5  # a limit not implied by [limits]: the path's peak times this
RATE_TOL = 1e-9  # relative: 1/td within this of an integer is that integer


def update_rate(td: float) -> int:
    """The controller manager's update rate [Hz] = 1 / td, an integer. Raises ValueError
    for a td whose 1/td is not whole, naming the nearest valid td on each side."""
    rate = 1.0 / float(td)
    n = round(rate)
    if n >= 1 and abs(rate - n) <= RATE_TOL * rate:
        return int(n)
    lo, hi = max(math.floor(rate), 1), math.floor(rate) + 1
    raise ValueError(
        f"td = {td:.6g} s is an update rate of {rate:.6g} Hz, and ros2_control's "
        f"controller_manager update_rate is an integer: the nearest valid td are "
        f"{1.0 / lo:.6g} s ({lo} Hz) and {1.0 / hi:.6g} s ({hi} Hz)"
    )


def _peaks(ref, nominal) -> dict:
    """The reference's peak |v|, |a| of the axle midpoint and |w|, |dw/dt|."""
    r = nominal.to_dict()["r"]
    qd, qdd = np.asarray(ref.qd, float), np.asarray(ref.qdd, float)
    return {
        "v": float(np.max(np.abs(r * (qd[:, 3] + qd[:, 4]) / 2))),
        "a": float(np.max(np.abs(r * (qdd[:, 3] + qdd[:, 4]) / 2))),
        "w": float(np.max(np.abs(qd[:, 2]))),
        "dw": float(np.max(np.abs(qdd[:, 2]))),
    }


def _torque_implied(nominal, tmax: float) -> tuple[float, float]:
    """(linear, angular) acceleration at torque_max on both wheels, the nominal model
    without payload or friction: (m + 2 Iw / r^2) a = 2 tau / r and
    (I_O + Iw b^2 / (2 r^2)) dw/dt = b tau / r, I_O the yaw inertia about the axle midpoint."""
    p = {k: float(v) for k, v in nominal.to_dict().items()}
    m, r, b, Iw, d = p["m"], p["r"], p["b"], p["Iw"], p["d"]
    xg, yg = d - p["K"] / m, -p["K_y"] / m  # the COM in the axle frame
    I_o = p["I"] - m * ((xg - d) ** 2 + yg**2) + m * (xg**2 + yg**2)
    lin = 2.0 * tmax / r / (m + 2.0 * Iw / r**2)
    ang = b * tmax / r / (I_o + Iw * b**2 / (2.0 * r**2))
    return lin, ang


def drive_limits(ref, nominal, limits) -> dict:
    """{"linear": (max velocity, max acceleration, their sources), "angular": ...}: from
    ``limits`` (wheel_speed_max r, v_max; torque_max through ``_torque_implied``) where
    stated, else the reference's peak times PATH_MARGIN."""
    pk = _peaks(ref, nominal)
    r, b = nominal.to_dict()["r"], nominal.to_dict()["b"]
    path = f"the path's peak x {PATH_MARGIN:g}"
    v, vs = pk["v"] * PATH_MARGIN, path
    w, ws = pk["w"] * PATH_MARGIN, path
    if limits is not None and math.isfinite(limits.wheel_speed_max):
        v, vs = limits.wheel_speed_max * r, "[limits] wheel_speed_max x wheel_radius"
        w, ws = 2.0 * limits.wheel_speed_max * r / b, "2 wheel_speed_max r / wheel_separation"
    if limits is not None and math.isfinite(limits.v_max) and limits.v_max < v:
        v, vs = limits.v_max, "[limits] v_max"
    a, as_ = pk["a"] * PATH_MARGIN, path
    dw, dws = pk["dw"] * PATH_MARGIN, path
    if limits is not None and math.isfinite(limits.torque_max):
        a, dw = _torque_implied(nominal, limits.torque_max)
        as_ = dws = "[limits] torque_max on both wheels, the nominal model"
    return {"linear": (v, a, vs, as_), "angular": (w, dw, ws, dws)}


def _limit_lines(axis: str, vals: tuple, distro: str) -> list:
    """The limits of one axis (``x`` of linear, ``z`` of angular) with the distro's keys:
    Humble's has_*_limits and min_acceleration, Jazzy's max_deceleration (where
    has_*_limits and min_acceleration are deprecated). An acceleration of 0 (none implied)
    is left unlimited: Humble's has_acceleration_limits false, Jazzy's keys left out."""
    v, a = (float(f"{x:.6g}") for x in vals[:2])  # 6 digits: limits, not model values
    vs, as_ = vals[2:]
    pre = " " * 8
    L = [f"      {axis}:"]
    if distro == "humble":
        L += [
            pre + "has_velocity_limits: true",
            pre + f"has_acceleration_limits: {str(a > 0).lower()}",
        ]
    L += [pre + f"max_velocity: {_num(v)}  # {vs}", pre + f"min_velocity: {_num(-v)}"]
    if a > 0:
        low = "min_acceleration" if distro == "humble" else "max_deceleration"
        L += [pre + f"max_acceleration: {_num(a)}  # {as_}", pre + f"{low}: {_num(-a)}"]
    else:
        L.append(pre[:-2] + f"  # no acceleration limit: {as_} is 0 and no [limits] torque_max")
    return L


def _sign_comment(joints: dict, signs: dict | None) -> list:
    """diff_drive_controller has no per-wheel sign: it sends each wheel joint +v/r to go
    forward. A joint whose positive rotation rolls its wheel backward (sign -1: its axis
    points right, -y) must be flipped where ros2_control users flip it: the joint's axis in
    the URDF, or the command and state of that joint in the hardware interface."""
    if signs is None:
        return ["    # wheel joints' forward signs not stated: both taken as +1 (axis +y)"]
    back = [joints[s] for s in ("left", "right") if signs[s] == -1]
    if not back:
        return ["    # both wheel joints roll forward for a positive velocity (axis +y)"]
    return [
        f"    # WARNING: a positive velocity of {' and '.join(back)} rolls the wheel BACKWARD",
        "    # (wheel_signs -1: the joint axis points -y). diff_drive_controller has no",
        "    # per-wheel sign: flip that joint's axis in the URDF (to +y), or negate its",
        "    # command and state in your hardware interface.",
    ]


def to_ros2_control(
    *,
    td: float,
    nominal,
    wheel_joints: dict,
    ref,
    limits=None,
    law_yaml: str = "",
    distro: str = "humble",
    controller: str = "diff_drive_controller",
    wheel_signs: dict | None = None,
) -> str:
    """The parameter file: ``controller_manager`` (``update_rate`` = 1/td, an integer,
    ``update_rate``; the controller and its ``type``), the diff_drive_controller's node
    (``left_wheel_names``/``right_wheel_names`` from ``wheel_joints`` {left, right},
    ``wheel_separation``, ``wheel_radius`` of ``nominal``, the linear.x and angular.z
    limits of ``drive_limits`` with the key set of ``distro``; ``wheel_signs`` {left,
    right}: a joint of sign -1 is named in a comment, ``_sign_comment``), then
    ``law_yaml`` (the tuned law's own node, ``export.to_yaml``)."""
    if distro not in DISTROS:
        raise ValueError(f"ros distro must be one of {', '.join(DISTROS)}, got {distro!r}")
    for side in ("left", "right"):
        if not isinstance(wheel_joints.get(side), str) or not wheel_joints[side]:
            raise ValueError(f"wheel_joints needs a {side} joint name, got {wheel_joints!r}")
    rate = update_rate(td)
    lim = drive_limits(ref, nominal, limits)
    L = [
        f"# wmr-jax export: ros2_control configuration ({distro}). diff_drive_controller",
        "# commands wheel velocities; the tuned torque-level law is not run by any stock",
        "# controller: it runs in your firmware or effort controller (wmr export --format c),",
        "# reading its parameters from the last node below.",
        "controller_manager:",
        "  ros__parameters:",
        f"    update_rate: {rate}  # Hz, 1 / td",
        f"    {controller}:",
        f"      type: {CONTROLLER_TYPE}",
        "",
        f"{controller}:",
        "  ros__parameters:",
        f'    left_wheel_names: ["{wheel_joints["left"]}"]',
        f'    right_wheel_names: ["{wheel_joints["right"]}"]',
        *_sign_comment(wheel_joints, wheel_signs),
        f"    wheel_separation: {_num(nominal.to_dict()['b'])}  # m",
        f"    wheel_radius: {_num(nominal.to_dict()['r'])}  # m",
        "    linear:",
    ]
    L += _limit_lines("x", lim["linear"], distro) + ["    angular:"]
    L += _limit_lines("z", lim["angular"], distro)
    text = "\n".join(L) + "\n"
    return text + ("\n" + law_yaml if law_yaml else "")


# ------------------------------------------------------------------ the reference path
REF_COLUMNS = ("t", "x", "y", "yaw", "x_dot", "y_dot", "yaw_rate", "wheel_right_rate",
               "wheel_left_rate")  # fmt: skip


def reference_csv(ref, *, note: str = "") -> str:
    """The reference at the controller instants as CSV: ``REF_COLUMNS`` (s, m, rad, m/s,
    rad/s) of the tracked point; t, x, y, yaw is a path file the commands read."""
    t, q, qd = (np.asarray(a, float) for a in (ref.t, ref.q, ref.qd))
    L = ["# wmr-jax reference trajectory of the tracked point" + (f": {note}" if note else "")]
    L.append(",".join(REF_COLUMNS))
    for k in range(t.size):
        row = (t[k], q[k, 0], q[k, 1], q[k, 2], qd[k, 0], qd[k, 1], qd[k, 2], qd[k, 3], qd[k, 4])
        L.append(",".join(f"{v:.9g}" for v in row))
    return "\n".join(L) + "\n"


def _path_message(ts, ref, frame_id: str, ros1: bool):
    T = ts.types
    t, q = np.asarray(ref.t, float), np.asarray(ref.q, float)

    def header(sec: float):
        s = int(math.floor(sec))
        seq = {"seq": 0} if ros1 else {}  # ROS 1's Header has a sequence number
        return T["std_msgs/msg/Header"](
            **seq,
            stamp=T["builtin_interfaces/msg/Time"](sec=s, nanosec=int(round((sec - s) * 1e9))),
            frame_id=frame_id,
        )

    def pose(k: int):
        h = 0.5 * q[k, 2]
        return T["geometry_msgs/msg/PoseStamped"](
            header=header(t[k]),
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=q[k, 0], y=q[k, 1], z=0.0),
                orientation=T["geometry_msgs/msg/Quaternion"](
                    x=0.0, y=0.0, z=math.sin(h), w=math.cos(h)
                ),
            ),
        )

    poses = [pose(k) for k in range(t.size)]
    return T["nav_msgs/msg/Path"](header=header(0.0), poses=poses)


# rosbag2's metadata.yaml version each distro writes (rosbag2_storage bag_metadata.hpp:
# humble 0.15.x: 5; jazzy 0.26.x: 9). Humble reads any version number but decodes the
# fields of 5 (offered_qos_profiles a YAML string) and fails on 9's QoS lists.
BAG_VERSION = {"humble": 5, "jazzy": 9}
_V5_KEYS = ("version", "storage_identifier", "duration", "starting_time", "message_count",
            "topics_with_message_count", "compression_format", "compression_mode",
            "relative_file_paths", "files")  # fmt: skip
_V5_TOPIC = ("name", "type", "serialization_format", "offered_qos_profiles")


def _as_version_5(folder) -> None:
    """Rewrite a version 8 bag's metadata.yaml (rosbags' Writer) as Humble's version 5:
    the same fields less the later ones (custom_data, ros_distro, the topics'
    type_description_hash). The sqlite3 file is left as rosbags writes it (its extra
    tables and columns are not read by Humble's sqlite3 plugin, which selects by name)."""
    import os

    from wmr_jax.io._extras import need

    yaml = need("ruamel.yaml", "writing a ROS bag").YAML(typ="safe")
    yaml.default_flow_style = False
    path = os.path.join(folder, "metadata.yaml")
    with open(path, encoding="utf-8") as f:
        info = yaml.load(f)["rosbag2_bagfile_information"]
    if info["version"] != 8:
        raise AssertionError(f"{path}: expected rosbags' version 8, got {info['version']}")
    out = {k: info[k] for k in _V5_KEYS}
    out["version"] = 5
    out["topics_with_message_count"] = [
        {"topic_metadata": {k: t["topic_metadata"][k] for k in _V5_TOPIC},
         "message_count": t["message_count"]}
        for t in info["topics_with_message_count"]
    ]  # fmt: skip
    with open(path, "w", encoding="utf-8") as f:
        yaml.dump({"rosbag2_bagfile_information": out}, f)


def write_reference_bag(
    out, ref, *, topic: str = "/wmr/reference_path", frame_id="odom", distro: str = "humble"
):
    """One ``nav_msgs/msg/Path`` message (the reference's poses, stamped from 0) in a bag:
    a ROS 1 bag when ``out`` ends in .bag, else a ROS 2 bag folder (sqlite3 storage) in
    the metadata version ``distro``'s rosbag2 writes (``BAG_VERSION``: Humble 5, Jazzy 9).
    ``out`` must not exist."""
    import os

    from wmr_jax.io._extras import need

    if distro not in BAG_VERSION:
        raise ValueError(f"ros distro must be one of {', '.join(BAG_VERSION)}, got {distro!r}")
    typesys = need("rosbags.typesys", "writing a ROS bag")
    if os.path.exists(out):
        raise ValueError(f"--out {out!r} exists; a bag is written only to a new name")
    ros1 = str(out).endswith(".bag")
    S = typesys.Stores
    ts = typesys.get_typestore(
        S.ROS1_NOETIC if ros1 else S.ROS2_HUMBLE if distro == "humble" else S.ROS2_JAZZY
    )
    msg = _path_message(ts, ref, frame_id, ros1)
    mtype = "nav_msgs/msg/Path"
    if ros1:
        W = need("rosbags.rosbag1", "writing a ROS bag").Writer
        with W(out) as w:
            conn = w.add_connection(topic, mtype, typestore=ts)
            w.write(conn, 1, ts.serialize_ros1(msg, mtype))
        return
    W = need("rosbags.rosbag2", "writing a ROS bag").Writer
    version = BAG_VERSION[distro]
    with W(out, version=8 if version == 5 else version) as w:  # rosbags writes 8 or 9
        conn = w.add_connection(topic, mtype, typestore=ts)
        w.write(conn, 1, ts.serialize_cdr(msg, mtype))
    if version == 5:
        _as_version_5(out)
