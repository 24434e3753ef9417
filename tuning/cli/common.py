"""Argument helpers shared by the subcommands."""

from __future__ import annotations

import argparse
import os

PATHS = ("circle", "lawnmower", "figure8")
CONTROLLERS = ("smc", "smctd", "tdc")
PAYLOADS = ("none", "paper", "experiment")


def positive_float(name):
    def conv(s):
        try:
            v = float(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {s!r}") from None
        if not v > 0 or v == float("inf"):
            raise argparse.ArgumentTypeError(f"{name} must be positive, got {s}")

        return v

    return conv


def nonneg_float(name):
    def conv(s):
        try:
            v = float(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {s!r}") from None
        if not v >= 0 or v == float("inf"):
            raise argparse.ArgumentTypeError(f"{name} must be a non-negative number, got {s}")
        return v

    return conv


def positive_int(name, minimum=1, maximum=None):
    def conv(s):
        try:
            v = int(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {s!r}") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"{name} must be >= {minimum}, got {v}")
        if maximum is not None and v > maximum:
            raise argparse.ArgumentTypeError(f"{name} must be <= {maximum}, got {v}")
        return v

    return conv


SEED_MAX = 2**32 - 1  # jax.random.PRNGKey keeps 32 bits of the seed without x64


def add_model_args(p, *, controller=True, gains=True, td=True):
    """--robot, --nominal, --path (a built-in name or a CSV file), and optionally
    --controller, --gains, --td, --force (the controller and td default to the ones stored
    in the gains file, else smctd and 0.1 s)."""
    p.add_argument(
        "--robot",
        default=None,
        metavar="FILE.toml",
        help="the true robot: a [robot] table (docs/your_robot.md); default Drishti",
    )
    p.add_argument(
        "--nominal",
        default=None,
        metavar="FILE.toml",
        help="the controller's model (default: the same robot as --robot)",
    )
    p.add_argument(
        "--path",
        default="circle",
        metavar="NAME|FILE.csv",
        help=f"a built-in path ({', '.join(PATHS)}) or a CSV with columns t,x,y",
    )
    if controller:
        p.add_argument(
            "--controller",
            default=None,
            help="smc | smctd | tdc or a registered controller (default: the gains "
            "file's, else smctd)",
        )
    if gains:
        p.add_argument("--gains", default="default", help="gains.json or 'default'")
    if td:
        p.add_argument(
            "--td",
            type=positive_float("--td"),
            default=None,
            help="control period [s] (default: the gains file's, else 0.1)",
        )
    if gains:
        p.add_argument(
            "--force",
            action="store_true",
            help="run with a controller/td that contradicts the gains file, and "
            "overwrite an earlier run in --out",
        )


def robots(args):
    """(true robot, nominal model) from --robot / --nominal (Drishti when not given)."""
    import wmr_jax

    robot = (
        wmr_jax.RobotParams.drishti()
        if not args.robot
        else wmr_jax.RobotParams.from_toml(args.robot)
    )
    nominal = robot if not args.nominal else wmr_jax.RobotParams.from_toml(args.nominal)
    return robot, nominal


def path_arg(spec: str, nominal, literal: bool = False):
    """A built-in path by name or a CSV file (made consistent with the nominal robot)."""
    import wmr_jax

    if spec in PATHS:
        return wmr_jax.paths.get(spec, literal=literal)
    if spec.lower().endswith(".csv"):
        if literal:
            raise ValueError("--literal applies to the built-in circle and lawn mower only")
        return wmr_jax.paths.from_csv(spec, params=nominal)
    raise ValueError(f"unknown path {spec!r}; choose from {', '.join(PATHS)} or give a .csv file")


def gains_and_settings(args, *, sat=None, alloc=None, controllers=None):
    """(Gains, settings): controller, td, sat and alloc, each the flag's value (None = not
    given) resolved against what the gains file stores (wmr_jax.io.stored_settings): a
    contradiction is refused unless --force; unset values fall back to smctd / 0.1 s /
    hard / weighted. ``controllers``: the controllers this command accepts (None: any
    registered one)."""
    import wmr_jax

    if args.gains in (None, "default"):
        g, meta, file = wmr_jax.gains(), {}, None
    else:
        g, meta = wmr_jax.io.load_gains_file(args.gains)
        file = args.gains
    given = {
        "controller": getattr(args, "controller", None),
        "td": getattr(args, "td", None),
        "sat": sat,
        "alloc": alloc,
    }
    st = wmr_jax.io.stored_settings(meta, given, force=getattr(args, "force", False), file=file)
    st["controller"] = st["controller"] or "smctd"
    st["td"] = 0.1 if st["td"] is None else st["td"]
    st["sat"] = st["sat"] or "hard"
    st["alloc"] = st["alloc"] or "weighted"
    allowed = sorted(wmr_jax.controllers.CONTROLLERS) if controllers is None else controllers
    if st["controller"] not in allowed:
        src = (
            f" (stored in the gains file {file!r})" if given["controller"] is None and file else ""
        )
        raise ValueError(
            f"controller {st['controller']!r}{src} is not accepted here; choose "
            f"from {', '.join(allowed)}"
        )
    return g, st


def output_file(flag: str, path: str, exts=("png", "svg", "pdf")) -> str:
    """Check an output file up front: an extension of ``exts``, not a directory, its
    folder existing and writable (probed with a temporary file). Returns ``path``."""
    import tempfile

    if os.path.isdir(path):
        raise ValueError(f"{flag} {path!r} is a directory; give a file name")
    ext = os.path.splitext(path)[1].lstrip(".").lower()
    if ext not in exts:
        got = "." + ext if ext else "no extension"
        raise ValueError(
            f"{flag} {path!r}: the file name must end in "
            f"{', '.join('.' + e for e in exts)} (got {got})"
        )
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise ValueError(f"{flag} {path!r}: folder {parent!r} does not exist")
    try:
        with tempfile.TemporaryFile(dir=parent):
            pass
    except OSError as e:
        raise ValueError(
            f"{flag} {path!r}: cannot write in {parent!r} ({e.strerror or e})"
        ) from None
    if os.path.exists(path) and not os.access(path, os.W_OK):
        raise ValueError(f"{flag} {path!r} exists and is not writable")
    return path


def output_dir(flag: str, path: str) -> str:
    """Create an output folder up front (before any simulation) and probe a write in it,
    so an unwritable --out fails at once. Returns ``path``."""
    import tempfile

    if os.path.exists(path) and not os.path.isdir(path):
        raise ValueError(f"{flag} {path!r} exists and is not a directory")
    try:
        os.makedirs(path, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as e:
        raise ValueError(f"{flag} {path!r} is not a writable folder ({e.strerror or e})") from None
    return path


def load_gains_arg(spec: str):
    """'default' or a gains.json path -> Gains."""
    import wmr_jax

    if spec in (None, "default"):
        return wmr_jax.gains()
    return wmr_jax.io.load_gains(spec)
