"""A recorded run from a ROS bag as a path file (docs/import.md): the poses of one topic
moved to the tracked point, the standstill at either end trimmed.

Needs the ``ros`` extra (rosbags: ROS 2 bag folders with ``.db3`` or ``.mcap`` storage,
ROS 1 ``.bag`` files; no ROS install). Message types: ``nav_msgs/msg/Odometry`` (the pose
of the frame ``child_frame_id`` in ``header.frame_id``) and
``geometry_msgs/msg/PoseStamped`` (the pose of a frame the caller names). Time is
``header.stamp``, the bag's receive time when the stamp is zero; yaw comes from the
quaternion, unwrapped.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from wmr_jax.io._extras import need

TYPES = ("nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseStamped")
STILL_M = 0.01  # m: a sample this close to the first (last) position is standstill


@dataclasses.dataclass(frozen=True)
class Poses:
    """The logged poses of one topic: t [s] (from the first message), x, y [m], yaw [rad,
    unwrapped] of ``frame`` (the logged frame) in ``world``; ``source`` names the bag,
    topic and type; ``stamp_from`` 'header.stamp' or 'bag time'."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    frame: str
    world: str
    source: str
    stamp_from: str


def _reader(path: str):
    rosbags = need("rosbags.highlevel", "reading a ROS bag")
    typesys = need("rosbags.typesys", "reading a ROS bag")
    from pathlib import Path

    p = Path(path)
    if not p.exists():
        raise ValueError(f"bag {path!r} does not exist")
    if p.is_dir() and not (p / "metadata.yaml").is_file():
        raise ValueError(f"bag {path!r} is a folder without metadata.yaml (not a ROS 2 bag)")
    if p.is_file() and p.suffix != ".bag":
        raise ValueError(
            f"bag {path!r}: give a ROS 2 bag's folder (metadata.yaml with .db3 or .mcap) or a "
            "ROS 1 .bag file"
        )
    store = typesys.Stores.ROS1_NOETIC if p.is_file() else typesys.Stores.ROS2_HUMBLE
    return rosbags.AnyReader([p], default_typestore=typesys.get_typestore(store))


def yaw_of(qx, qy, qz, qw):
    """The heading [rad] of a unit quaternion (rotation about z of its z-y-x angles)."""
    return np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def read_poses(path, topic: str, *, frame: str | None = None) -> Poses:
    """The poses of ``topic`` in the bag ``path``; ``frame`` names the logged frame of a
    PoseStamped topic (default base_link) and must match an Odometry's child_frame_id.
    Raises ValueError: a missing topic or an unsupported type (naming the bag's topics and
    types), fewer than 4 messages, a non-increasing time (naming the field)."""
    path = str(path)
    try:
        reader = _reader(path)
        reader.open()
    except ValueError:
        raise
    except Exception as e:  # rosbags' own errors: not a bag
        raise ValueError(f"bag {path!r}: not readable: {type(e).__name__}: {e}") from None
    try:
        topics = {c.topic: c.msgtype for c in reader.connections}
        listed = ", ".join(f"{k} ({v})" for k, v in sorted(topics.items())) or "none"
        if topic not in topics:
            raise ValueError(f"bag {path!r} has no topic {topic!r}; its topics: {listed}")
        if topics[topic] not in TYPES:
            raise ValueError(
                f"bag {path!r}: topic {topic!r} is {topics[topic]}, not one of "
                f"{', '.join(TYPES)}; its topics: {listed}"
            )
        conns = [c for c in reader.connections if c.topic == topic]
        rows, frames, worlds, zero = [], set(), set(), 0
        for conn, bag_ns, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            st = msg.header.stamp
            ns = int(st.sec) * 1_000_000_000 + int(st.nanosec)
            zero += ns == 0
            pose = msg.pose.pose if conn.msgtype == TYPES[0] else msg.pose
            if conn.msgtype == TYPES[0]:
                frames.add(msg.child_frame_id)
            worlds.add(msg.header.frame_id)
            p, q = pose.position, pose.orientation
            rows.append((ns or bag_ns, p.x, p.y, q.x, q.y, q.z, q.w))
    finally:
        reader.close()
    return _poses(path, topic, topics[topic], rows, frames, worlds, frame, zero)


def _poses(path, topic, msgtype, rows, frames, worlds, frame, zero) -> Poses:
    where = f"bag {path!r} topic {topic!r}"
    if len(rows) < 4:
        raise ValueError(f"{where}: {len(rows)} messages, at least 4 needed")
    if len(frames) > 1 or len(worlds) > 1:
        raise ValueError(
            f"{where}: the frames change within the topic (header.frame_id "
            f"{sorted(worlds)}, child_frame_id {sorted(frames)})"
        )
    logged = frames.pop() if frames else (frame or "base_link")
    if frame is not None and frame != logged:
        raise ValueError(f"{where}: child_frame_id is {logged!r}, not the given frame {frame!r}")
    a = np.asarray(rows, float)
    order = np.argsort(a[:, 0], kind="stable")
    a = a[order]
    t = (a[:, 0] - a[0, 0]) * 1e-9
    k = np.flatnonzero(np.diff(t) <= 0)
    field = "header.stamp" if zero == 0 else "header.stamp (bag time where it is zero)"
    if k.size:
        raise ValueError(f"{where}: {field} does not increase at message {int(order[k[0] + 1])}")
    norm = np.sqrt(np.sum(a[:, 3:7] ** 2, axis=1))
    bad = np.flatnonzero(~(np.abs(norm - 1.0) < 1e-3))
    if bad.size:
        raise ValueError(
            f"{where}: pose.orientation of message {int(order[bad[0]])} is not a unit "
            f"quaternion (norm {norm[bad[0]]:.6g})"
        )
    yaw = np.unwrap(yaw_of(*(a[:, i] for i in range(3, 7))))
    return Poses(
        t,
        a[:, 1],
        a[:, 2],
        yaw,
        logged,
        worlds.pop(),
        f"{where} ({msgtype})",
        "header.stamp" if zero == 0 else "bag time",
    )


def tracked_point(poses: Poses, frame_pose, d: float):
    """(x, y, yaw) of the tracked point and the robot's heading: the logged frame is at
    ``frame_pose`` = (x, y, yaw) in the axle-midpoint frame, the tracked point ``d`` [m]
    ahead of the axle midpoint."""
    fx, fy, fyaw = (float(v) for v in frame_pose)
    heading = poses.yaw - fyaw  # the robot's x axis in the world
    # the tracked point relative to the logged frame, in the robot's axes
    ox, oy = d - fx, -fy
    c, s = np.cos(heading), np.sin(heading)
    return poses.x + c * ox - s * oy, poses.y + s * ox + c * oy, heading


def trim_standstill(t, x, y, still: float = STILL_M):
    """The index range [i, j) of the samples between the standstill at either end: the
    leading (trailing) samples within ``still`` [m] of the first (last) position."""
    d0 = np.hypot(x - x[0], y - y[0])
    d1 = np.hypot(x - x[-1], y - y[-1])
    moving0, moving1 = np.flatnonzero(d0 > still), np.flatnonzero(d1 > still)
    if moving0.size == 0 or moving1.size == 0:
        raise ValueError(f"the logged frame never moves more than {still} m: nothing to track")
    i, j = max(int(moving0[0]) - 1, 0), min(int(moving1[-1]) + 2, t.size)
    return i, j


def path_csv(t, x, y, yaw, header: list) -> str:
    """The path file: ``#`` comment lines ``header``, then t,x,y,yaw rows (t from 0)."""
    t = np.asarray(t, float) - float(t[0])
    lines = [f"# {h}" for h in header] + ["t,x,y,yaw"]
    lines += [f"{a:.6f},{b:.7f},{c:.7f},{e:.7f}" for a, b, c, e in zip(t, x, y, yaw, strict=True)]
    return "\n".join(lines) + "\n"


def _accepted(t, x, y, yaw, robot, smooth=None) -> str | None:
    """None when the path is accepted for ``robot`` (RobotParams), else the refusal."""
    from wmr_jax.paths import from_waypoints

    try:
        from_waypoints(np.stack([x, y], 1), t, params=robot, smooth=smooth, yaw=yaw, _hint=False)
    except ValueError as e:
        return str(e)
    return None


def smoothed(t, x, y, yaw, robot, smooth):
    """(x, y, note) by the recorded-path rules (docs/your_robot.md): ``smooth`` None keeps
    the samples; a number [m] replaces them by the smoothing spline whose residual RMS is
    that; 'auto' keeps samples the robot can follow, else smooths at the level a GCV
    smoothing spline leaves when the samples look noisy (``_recorded.noise_hint``'s rule)."""
    from wmr_jax.paths._recorded import _gcv_noise, smooth_positions

    if smooth is None:
        return x, y, "positions as logged (not smoothed)"
    if smooth == "auto":
        if _accepted(t, x, y, yaw, robot) is None:
            return x, y, "positions as logged: the robot follows them unsmoothed"
        sigma, rho = _gcv_noise(t - t[0], x - x[0], y - y[0])
        if sigma < 1e-6 or rho > 0.5:
            raise ValueError(
                "the logged path is refused for this robot and does not look noisy: "
                + str(_accepted(t, x, y, yaw, robot))
            )
        smooth = float(f"{sigma:.2g}")
    xs = x[0] + smooth_positions(t - t[0], x - x[0], float(smooth))
    ys = y[0] + smooth_positions(t - t[0], y - y[0], float(smooth))
    why = _accepted(t, xs, ys, yaw, robot)
    if why is not None:
        raise ValueError(f"smoothed at {smooth:.2g} m the logged path is still refused: {why}")
    return xs, ys, f"positions smoothed: residual RMS {smooth:.2g} m (the --smooth rule)"


def import_path(poses: Poses, robot, frame_pose, *, smooth="auto", still: float = STILL_M):
    """The path file text of ``poses`` for ``robot`` (RobotParams; its ``d`` places the
    tracked point): moved from the logged frame at ``frame_pose`` (x, y, yaw in the
    axle-midpoint frame) to the tracked point, the standstill at either end trimmed
    (``trim_standstill``), smoothed by ``smoothed``. Returns (text, notes)."""
    d = float(np.asarray(robot.d))
    x, y, yaw = tracked_point(poses, frame_pose, d)
    i, j = trim_standstill(poses.t, x, y, still)
    t, x, y, yaw = poses.t[i:j], x[i:j], y[i:j], yaw[i:j]
    x, y, note = smoothed(t, x, y, yaw, robot, smooth)
    notes = [
        f"from {poses.source}: {poses.frame} in {poses.world}, time from {poses.stamp_from}",
        f"tracked point {d:.6g} m ahead of the axle midpoint; the logged frame at x = "
        f"{frame_pose[0]:.6g} m, y = {frame_pose[1]:.6g} m, yaw = {frame_pose[2]:.6g} rad",
        f"standstill trimmed: messages {i}..{j - 1} of {poses.t.size} kept (t0 = "
        f"{poses.t[i]:.6g} s of the log)",
        note,
    ]
    return path_csv(t, x, y, yaw, notes), notes
