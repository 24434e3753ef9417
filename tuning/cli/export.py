"""wmr export: carry tuned gains to the robot as a ROS 2 parameter file or a C header, with
golden vectors (controller inputs and the torques the JAX controller computes for them)."""

from __future__ import annotations

import os

from .common import named, number, positive_int


def add_parser(sub):
    p = sub.add_parser("export", help="write gains as a ROS 2 YAML parameter file or a C header")
    p.add_argument("--gains", required=True, help="a gains.json written by wmr tune")
    p.add_argument("--format", choices=("yaml", "c"), default="yaml")
    named(
        p,
        "--nominal",
        "FILE.toml",
        "the controller's model (default: the gains file's, else Drishti)",
    )
    p.add_argument("--controller", default=None, help="only if the gains file does not store it")
    p.add_argument(
        "--td", type=float, default=None, help="only if the gains file does not store it"
    )
    number(p, "--vectors", positive_int, 4, "golden input/torque vectors to include (default 4)")
    p.add_argument("--out", default=None, help="output file (default: print to stdout)")
    p.set_defaults(func=run)


def run(args) -> int:
    import wmr_jax
    from tuning.store.files import atomic_write_bytes
    from wmr_jax.io.export import export_gains_file

    nominal = wmr_jax.RobotParams.from_toml(args.nominal) if args.nominal else None
    text = export_gains_file(
        args.gains,
        args.format,
        nominal=nominal,
        controller=args.controller,
        td=args.td,
        n=args.vectors,
    )
    if args.out is None:
        print(text, end="" if text.endswith("\n") else "\n")
    else:
        if os.path.isdir(args.out):
            raise ValueError(f"--out {args.out!r} is a directory; give a file name")
        atomic_write_bytes(args.out, text.encode())
        print(f"wrote {args.out} ({args.format})")
    return 0
