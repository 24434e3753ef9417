"""wmr import: a robot file from a URDF/xacro description (``wmr import urdf``) and a path
file from a ROS bag (``wmr import path``), docs/import.md."""

from __future__ import annotations

import os
import shlex
import sys

from .common import named, nonneg_float, number, positive_float
from .urdf_flags import add_xacro_args, check_used, xacro_options


def add_parser(sub):
    p = sub.add_parser("import", help="a robot file from a URDF, a path file from a ROS bag")
    what = p.add_subparsers(dest="what", metavar="WHAT", parser_class=type(p))
    what.required = True
    u = what.add_parser("urdf", help="a robot file (TOML) from a URDF or xacro file")
    u.add_argument("file", metavar="FILE", help="a .urdf or .xacro file")
    add_urdf_args(u)
    u.add_argument("--out", default=None, help="the robot file (default: print to stdout)")
    u.set_defaults(func=run_urdf)
    b = what.add_parser("path", help="a path file (CSV) from a ROS bag's odometry")
    b.add_argument("log", metavar="LOG", help="a ROS 2 bag folder (.db3, .mcap) or a ROS 1 .bag")
    b.add_argument("--topic", default="/odom", help="Odometry or PoseStamped topic")
    named(b, "--robot", "FILE.toml|.urdf", "the robot (default: Drishti)")
    add_xacro_args(b)
    b.add_argument(
        "--frame",
        default=None,
        help="the logged frame (default: the Odometry's child_frame_id; PoseStamped: base_link)",
    )
    b.add_argument(
        "--frame-offset",
        type=float,
        default=None,
        metavar="X_M",
        help="the logged frame's position ahead of the axle midpoint [m] (default: from a "
        "URDF --robot, else 0)",
    )
    b.add_argument(
        "--smooth",
        default="auto",
        metavar="auto|none|NOISE_M",
        help="auto: keep the samples if the robot follows them, else smooth at the noise "
        "level they show; none; or the position noise [m] (docs/your_robot.md) (default: auto)",
    )
    number(
        b,
        "--still",
        positive_float,
        0.01,  # wmr_jax.io.rosbag.STILL_M (not imported here: the parser builds without it)
        "leading (trailing) samples within this of the first (last) position are standstill, "
        "trimmed [m]",
    )
    b.add_argument("--out", default=None, help="the path file (default: print to stdout)")
    b.set_defaults(func=run_path)


def add_urdf_args(p):
    """--arg, --package, --wheels, --floor-tol of a URDF import."""
    add_xacro_args(p, robot_flags=False)
    p.add_argument(
        "--wheels",
        default=None,
        metavar="LEFT,RIGHT",
        help="the driven wheel joints (default: the two continuous joints)",
    )
    number(
        p,
        "--floor-tol",
        nonneg_float,
        0.005,
        "a collision geometry this close to the floor plane is a caster's contact [m]",
    )


def urdf_kwargs(args) -> dict:
    """import_urdf keyword arguments from --arg, --package, --wheels, --floor-tol."""
    wheels = None
    if args.wheels:
        wheels = [w.strip() for w in args.wheels.split(",")]
        if len(wheels) != 2 or not all(wheels):
            raise ValueError(f"--wheels must be LEFT,RIGHT joint names, got {args.wheels!r}")
    return {
        **xacro_options(args),
        "wheels": wheels,
        "floor_tol": args.floor_tol,
    }


def _write(out, text: str, what: str) -> None:
    from tuning.store.files import atomic_write_bytes

    if out is None:
        sys.stdout.write(text)
        return
    if os.path.isdir(out):
        raise ValueError(f"--out {out!r} is a directory; give a file name")
    atomic_write_bytes(out, text.encode())
    print(f"wrote {out} ({what})", file=sys.stderr)


def run_urdf(args) -> int:
    from wmr_jax.io import urdf_robot
    from wmr_jax.io.urdf import import_urdf

    imp = import_urdf(args.file, **urdf_kwargs(args))
    urdf_robot.to_robot(imp)  # refused here, naming the element, rather than on first use
    cmd = "wmr " + " ".join(shlex.quote(a) for a in args._argv)
    _write(args.out, urdf_robot.to_toml(imp, command=cmd), "robot file")
    return 0


def _smooth(value: str):
    if value in ("auto", "none"):
        return None if value == "none" else "auto"
    try:
        v = float(value)
    except ValueError:
        v = float("nan")
    if not v > 0:
        raise ValueError(f"--smooth must be auto, none or a positive noise in m, got {value!r}")
    return v


def run_path(args) -> int:
    import wmr_jax
    from wmr_jax.io import rosbag

    from .resolve import load_robot

    smooth = _smooth(args.smooth)
    check_used(args)
    robot, imp = (wmr_jax.RobotParams.drishti(), None)
    if args.robot:
        r, imp = load_robot(args.robot, with_import=True, cli=args)
        robot = r.params
    poses = rosbag.read_poses(args.log, args.topic, frame=args.frame)
    if args.frame_offset is not None:
        frame_pose = (args.frame_offset, 0.0, 0.0)
    elif imp is not None:
        if poses.frame not in imp.frames:
            raise ValueError(
                f"{poses.source}: the logged frame {poses.frame!r} is not a link of "
                f"{args.robot} (its links: {', '.join(imp.frames)}); give --frame-offset"
            )
        frame_pose = imp.frames[poses.frame]
    else:
        frame_pose = (0.0, 0.0, 0.0)
        print(
            f"wmr import path: {poses.frame} taken to be on the axle midpoint (a robot "
            "file has no frames: --robot FILE.urdf or --frame-offset to place it)",
            file=sys.stderr,
        )
    text, notes = rosbag.import_path(poses, robot, frame_pose, smooth=smooth, still=args.still)
    for n in notes:
        print(f"wmr import path: {n}", file=sys.stderr)
    _write(args.out, text, "path file")
    return 0
