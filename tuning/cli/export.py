"""wmr export: carry tuned gains to the robot: a ROS 2 parameter file and its golden
vectors (two YAML files), or a C99 header with the law itself and a test main that checks
it against golden vectors (controller inputs and the torques the JAX controller computes
for them), or the robot as a MuJoCo model (a robot file and the scene that includes it).
One format per call: --format picks which (docs/your_robot.md, docs/mujoco.md)."""

from __future__ import annotations

import os
import re

from . import export_ros
from .common import named, number, positive_float, positive_int
from .urdf_flags import add_xacro_args, check_used

FORMAT_HELP = (
    "yaml: ROS 2 parameter file; yaml-golden: its golden vectors; c: C99 header with the "
    "SMC-TD/TDC law; c-test: C test main for that header; py: the law in NumPy with its "
    "golden vectors, a script that checks itself; mjcf: the robot as a MuJoCo model "
    "(docs/mujoco.md); ros2_control: the controller_manager and diff_drive_controller "
    "configuration with the law's node; path: the reference trajectory as CSV, or a bag of "
    "nav_msgs/msg/Path (--out FILE.bag: ROS 1, another name: a ROS 2 bag folder) "
    "(docs/import.md) (default: yaml)"
)

OUT_HELP = (
    "output file (default: print to stdout); mjcf: the robot file, and beside it "
    "NAME_scene.xml, the scene (option, floor, light) that includes it"
)


def add_parser(sub):
    p = sub.add_parser(
        "export", help="write gains as a ROS 2 parameter file or a C header with the law"
    )
    p.add_argument(
        "--gains", default=None, help="a gains.json written by wmr tune (mjcf: or --robot)"
    )
    p.add_argument(
        "--format",
        choices=("yaml", "yaml-golden", "c", "c-test", "py", "mjcf", "ros2_control", "path"),
        default="yaml",
        help=FORMAT_HELP,
    )
    named(
        p,
        "--robot",
        "FILE.toml|.urdf",
        "mjcf, ros2_control, path: the robot file (default: the gains file's robot, else "
        "its nominal)",
    )
    named(
        p,
        "--nominal",
        "FILE.toml|.urdf",
        "the controller's model (default: the gains file's, else Drishti)",
    )
    p.add_argument("--controller", default=None, help="only if the gains file does not store it")
    p.add_argument(
        "--td", type=float, default=None, help="only if the gains file does not store it"
    )
    number(
        p,
        "--torque-max",
        positive_float,
        None,
        "torque limit per wheel [N m] of the law and its golden vectors (default: the gains "
        "file's limits.torque_max, else none)",
    )
    p.add_argument(
        "--node",
        default="wmr_controller",
        help="ROS 2 node name of the yaml parameter file (default: wmr_controller)",
    )
    p.add_argument(
        "--header",
        default="wmr_gains.h",
        help="the header's file name that the c-test main includes (default: wmr_gains.h)",
    )
    number(
        p,
        "--vectors",
        positive_int,
        6,
        "golden vectors, controller steps (default: 6: fewer leave out the wrap at step 5, the "
        "torque limit at step 3 below 4)",
    )
    add_xacro_args(p)
    export_ros.add_args(p)
    p.add_argument("--out", default=None, help=OUT_HELP)
    p.set_defaults(func=run)


_HEADER = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*\.h")


def check_names(args) -> None:
    """--node and --header, whatever the format, before any file is read."""
    from wmr_jax.io.export import check_node

    try:
        check_node(args.node)
    except ValueError as e:
        raise ValueError(f"--node: {e}") from None
    if not _HEADER.fullmatch(args.header):
        raise ValueError(
            "--header must be a C header's file name (letters, digits, '_', '-', '.', "
            f"ending in .h), got {args.header!r}"
        )


def run(args) -> int:
    from tuning.store.files import atomic_write_bytes

    check_names(args)
    check_used(args)
    if args.format == "mjcf":
        return _mjcf(args)
    if args.format == "ros2_control":
        text = export_ros.ros2_control(args)
    elif args.format == "path":
        text = export_ros.reference(args)
        if text is None:
            return 0
    elif args.gains is None:
        raise ValueError(f"--format {args.format} needs --gains")
    elif args.robot:
        raise ValueError(
            "--robot applies to --format mjcf, ros2_control and path only (the law uses --nominal)"
        )
    else:
        text = _law(args)
    if args.out is None:
        print(text, end="" if text.endswith("\n") else "\n")
    else:
        _check_out(args.out)
        atomic_write_bytes(args.out, text.encode())
        print(f"wrote {args.out} ({args.format})")
    return 0


def _check_out(path: str) -> None:
    if os.path.isdir(path):
        raise ValueError(f"--out {path!r} is a directory; give a file name")


def scene_name(path: str) -> str:
    """The scene file written beside the robot file ``path``: robot.xml -> robot_scene.xml."""
    stem, ext = os.path.splitext(path)
    return f"{stem}_scene{ext or '.xml'}"


def _mjcf(args) -> int:
    """The robot of --robot (else the gains file's robot) with its torque limit: printed,
    or with --out the robot file and a scene file that includes it."""
    from tuning.store.files import atomic_write_bytes
    from wmr_jax.io.export_mjcf import export_target, robot_xml, scene_xml

    if args.gains is None and not args.robot:
        raise ValueError("--format mjcf needs --gains or --robot")
    from .resolve import load_robot

    mine = load_robot(args.robot, cli=args) if args.robot else None
    params, opts = export_target(args.gains, robot=mine, torque_max=args.torque_max)
    text = robot_xml(params, **opts)
    if args.out is None:
        print(text, end="")
        return 0
    _check_out(args.out)
    scene = scene_name(args.out)
    atomic_write_bytes(args.out, text.encode())
    atomic_write_bytes(scene, scene_xml(os.path.basename(args.out), name=opts["name"]).encode())
    print(f"wrote {args.out} (mjcf: the robot) and {scene} (the scene that includes it)")
    return 0


def _law(args) -> str:
    import wmr_jax
    import wmr_jax.io
    from wmr_jax.io.export import export_gains_file

    if "schedule" in wmr_jax.io.load_gains_file(args.gains)[1]:  # wmr tune --schedule
        raise ValueError(
            f"--gains {args.gains!r} holds gains scheduled on the payload mass (wmr tune "
            "--schedule); export writes fixed gains only (docs/tuning.md)"
        )
    from .resolve import load_robot

    nominal = load_robot(args.nominal, cli=args).params if args.nominal else None
    text = export_gains_file(
        args.gains,
        args.format,
        nominal=nominal,
        controller=args.controller,
        td=args.td,
        n=args.vectors,
        node=args.node,
        torque_max=args.torque_max,
        header=args.header,
    )
    return text
