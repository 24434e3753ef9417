"""--arg and --package: how a .urdf/.xacro robot file is read (xacro arguments, the
folders ``$(find pkg)`` and ``package://pkg/...`` refer to), on ``wmr import urdf`` and on
every command that takes --robot or --nominal (docs/import.md)."""

from __future__ import annotations

URDF_SUFFIXES = (".urdf", ".xacro")


def add_xacro_args(p, *, robot_flags: bool = True) -> None:
    """--arg NAME:=VALUE and --package NAME=DIR (repeatable). ``robot_flags``: the help
    says they apply to --robot/--nominal FILE.urdf|.xacro (else to the file imported)."""
    of = "a --robot/--nominal .xacro file" if robot_flags else "the .xacro file"
    p.add_argument(
        "--arg",
        action="append",
        default=None,
        metavar="NAME:=VALUE",
        help=f"a xacro argument of {of} (repeatable)",
    )
    p.add_argument(
        "--package",
        action="append",
        default=None,
        metavar="NAME=DIR",
        help="the folder of a package that $(find NAME) or package://NAME/ refers to (repeatable)",
    )


def pairs(values, sep: str, flag: str) -> dict:
    """{NAME: VALUE} of the repeated flag ``flag``'s values NAME<sep>VALUE."""
    out = {}
    for v in values or ():
        k, s, val = v.partition(sep)
        if not s or not k or not val:
            raise ValueError(f"{flag} must be NAME{sep}VALUE, got {v!r}")
        out[k] = val
    return out


def xacro_options(args) -> dict:
    """``import_urdf``'s ``args`` and ``packages`` from --arg and --package (empty when
    the command has neither)."""
    return {
        "args": pairs(getattr(args, "arg", None), ":=", "--arg"),
        "packages": pairs(getattr(args, "package", None), "=", "--package"),
    }


def check_used(args) -> None:
    """Refuse --arg/--package when neither --robot nor --nominal is a .urdf/.xacro file
    (they would be ignored silently)."""
    given = [f for f in ("arg", "package") if getattr(args, f, None)]
    if not given:
        return
    files = [getattr(args, f, None) for f in ("robot", "nominal")]
    if not any(str(f).endswith(URDF_SUFFIXES) for f in files if f):
        flags = " and ".join(f"--{f}" for f in given)
        verb = "applies" if len(given) == 1 else "apply"
        raise ValueError(f"{flags} {verb} to a --robot or --nominal .urdf/.xacro file; none given")
    if getattr(args, "arg", None) and not any(str(f).endswith(".xacro") for f in files if f):
        raise ValueError("--arg applies to a --robot or --nominal .xacro file; none given")
