"""wmr export --format ros2_control | path: the robot's ros2_control configuration and the
reference trajectory (``wmr_jax.io.export_ros2``), from a gains file and its record."""

from __future__ import annotations

import sys

from .common import named, positive_float


def add_args(p) -> None:
    """The flags of the two formats (beside export's own)."""
    p.add_argument(
        "--ros-distro",
        choices=("humble", "jazzy"),
        default="humble",
        help="ros2_control: the diff_drive_controller key set of this distro; path: a ROS 2 "
        "bag in the metadata version its rosbag2 writes (humble 5, jazzy 9)",
    )
    p.add_argument(
        "--wheels",
        default=None,
        metavar="LEFT,RIGHT",
        help="ros2_control: the wheel joints' names (default: the --robot URDF's)",
    )
    named(
        p,
        "--path",
        "NAME|FILE.csv",
        "ros2_control, path: the path (default: the gains file's, else circle)",
    )
    p.add_argument(
        "--smooth",
        type=positive_float("--smooth"),
        metavar="NOISE_M",
        help="a recorded CSV path's position noise [m] (as wmr tune's --smooth)",
    )
    p.add_argument(
        "--t-final",
        type=positive_float("--t-final"),
        default=None,
        help="path: the horizon [s] (default: the gains file's, else the path's)",
    )


def _settings(args):
    """(td, nominal RobotParams, Robot or None, Imported or None) of the export."""
    import wmr_jax
    import wmr_jax.io

    from .resolve import load_robot, record, robot_file

    meta = wmr_jax.io.load_gains_file(args.gains)[1] if args.gains else {}
    td = wmr_jax.io.stored_settings(meta, {"td": args.td}, file=args.gains)["td"]
    if td is None:
        raise ValueError(f"--format {args.format}: the gains file does not store td; give --td")
    imp = load_robot(args.robot, with_import=True, cli=args)[1] if args.robot else None
    robot = robot_file(args)  # --robot (checked against the gains file's record), else it
    if args.nominal:
        nominal = load_robot(args.nominal, cli=args).params
    elif isinstance(record(args).get("nominal"), dict):
        nominal = wmr_jax.RobotParams.from_dict(record(args)["nominal"], where="gains nominal")
    else:
        nominal = wmr_jax.RobotParams.drishti() if robot is None else robot.params
    return float(td), nominal, robot, imp


def _reference(args, nominal, td: float):
    from .resolve import cli_path, horizon

    path = cli_path(args, nominal)
    return path, path.sample(nominal, horizon(args, path), td)


def _wheel_joints(args, robot, imp) -> dict:
    if args.wheels:
        names = [w.strip() for w in args.wheels.split(",")]
        if len(names) != 2 or not all(names):
            raise ValueError(f"--wheels must be LEFT,RIGHT joint names, got {args.wheels!r}")
        return {"left": names[0], "right": names[1]}
    if robot is not None and robot.wheel_joints:
        return dict(zip(("left", "right"), robot.wheel_joints, strict=True))
    if imp is not None:
        return dict(imp.wheel_joints)
    raise ValueError(
        "--format ros2_control needs the wheel joints' names: [robot] wheel_joints of "
        "--robot (or of the gains file's robot), --robot FILE.urdf, or --wheels LEFT,RIGHT"
    )


def ros2_control(args) -> str:
    """The ros2_control parameter file (``export_ros2.to_ros2_control``) with the tuned
    law's node (``export.export_gains_file``'s yaml)."""
    from wmr_jax.io import export_ros2
    from wmr_jax.io.export import export_gains_file

    if args.gains is None:
        raise ValueError("--format ros2_control needs --gains")
    td, nominal, robot, imp = _settings(args)
    export_ros2.update_rate(td)  # refused before anything is computed
    joints = _wheel_joints(args, robot, imp)
    _, ref = _reference(args, nominal, td)
    signs = _wheel_signs(args, robot, imp)
    law = export_gains_file(
        args.gains,
        "yaml",
        nominal=nominal,
        td=args.td,
        node=args.node,
        n=args.vectors,
        torque_max=args.torque_max,
        wheel_signs=signs,
    )
    return export_ros2.to_ros2_control(
        td=td,
        nominal=nominal,
        wheel_joints=joints,
        ref=ref,
        limits=None if robot is None else robot.limits,
        law_yaml=law,
        distro=args.ros_distro,
        wheel_signs=signs,
    )


def _wheel_signs(args, robot, imp) -> dict | None:
    """The wheel joints' forward signs: the robot's ``wheel_signs`` (a robot file, the
    gains file's robot, a URDF's joint axes), None when none states them or --wheels
    names other joints."""
    if args.wheels:
        return None
    if robot is not None and robot.wheel_signs:
        return dict(zip(("left", "right"), robot.wheel_signs, strict=True))
    return dict(imp.wheel_signs) if imp is not None else None


def reference(args) -> str | None:
    """The reference trajectory: CSV text, or None once a bag (--out FILE.bag: ROS 1;
    another name than .csv: a ROS 2 bag folder) is written."""
    from wmr_jax.io import export_ros2

    td, nominal, _, _ = _settings(args)
    path, ref = _reference(args, nominal, td)
    if args.out is not None and not args.out.endswith(".csv"):
        export_ros2.write_reference_bag(args.out, ref, distro=args.ros_distro)
        fmt = "ROS 1" if args.out.endswith(".bag") else f"ROS 2 {args.ros_distro}"
        print(
            f"wrote {args.out} ({fmt} bag: nav_msgs/msg/Path on /wmr/reference_path)",
            file=sys.stderr,
        )
        return None
    return export_ros2.reference_csv(ref, note=f"path {path.name}, td = {td:g} s")
