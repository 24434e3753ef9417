"""Argument helpers shared by the subcommands."""

from __future__ import annotations

import argparse
import contextlib
import os

from .urdf_flags import add_xacro_args

PATHS = ("circle", "lawnmower", "figure8")
PAYLOADS = ("none", "paper", "experiment")


def _converter(name, cast, noun, problem):
    """An argparse type: ``cast(s)``, refused with '<name> must be <noun>' when the cast
    fails and with '<name> must be <problem(v, s)>' when that is not None."""

    def conv(s):
        try:
            v = cast(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be {noun}, got {s!r}") from None
        bad = problem(v, s)
        if bad is not None:
            raise argparse.ArgumentTypeError(f"{name} must be {bad}")
        return v

    return conv


def positive_float(name):
    return _converter(
        name,
        float,
        "a number",
        lambda v, s: None if v > 0 and v != float("inf") else f"positive, got {s}",
    )


def nonneg_float(name):
    return _converter(
        name,
        float,
        "a number",
        lambda v, s: None if v >= 0 and v != float("inf") else f"a non-negative number, got {s}",
    )


def unit_float(name):
    """A number in [0, 1)."""
    return _converter(
        name, float, "a number", lambda v, s: None if 0 <= v < 1 else f"in [0, 1), got {s}"
    )


def positive_int(name, minimum=1, maximum=None):
    def problem(v, s):
        if v < minimum:
            return f">= {minimum}, got {v}"
        if maximum is not None and v > maximum:
            return f"<= {maximum}, got {v}"
        return None

    return _converter(name, int, "an integer", problem)


SEED_MAX = 2**32 - 1  # jax.random.PRNGKey keeps 32 bits of the seed without x64
SUBSTEPS_MAX = 1000  # RK4 substeps per control period: td / 1000 resolves any drive here

# The flags several subcommands share: name -> argparse keywords (the flag is --name with
# '_' written '-'). add_shared adds them; a command changes a keyword with add_shared(...,
# name={...}).
SHARED = {
    "payload": dict(
        choices=PAYLOADS,
        default="paper",
        help="payload scenario: none, paper (the paper's payload) or experiment (its "
        "experiment analogue)",
    ),
    "seed": dict(
        type=positive_int("--seed", 0, SEED_MAX),
        default=0,
        help=f"random seed of the scenarios (0..{SEED_MAX})",
    ),
    "t_final": dict(type=positive_float("--t-final"), default=None, help="duration [s]"),
    "substeps": dict(
        type=positive_int("--substeps", 1, SUBSTEPS_MAX),
        default=10,
        help=f"RK4 substeps per control period (1..{SUBSTEPS_MAX}; default: 10)",
    ),
    "sat": dict(
        choices=("hard", "smooth"),
        default=None,
        help="saturation (default: the gains file's, else hard)",
    ),
    "alloc": dict(
        choices=("weighted", "literal"),
        default=None,
        help="allocation (default: the gains file's, else weighted)",
    ),
    "dtype": dict(
        choices=("float32", "float64"),
        default=None,
        help="floating-point precision (default: float32, or float64 with JAX_ENABLE_X64=1)",
    ),
    "out": dict(default=None),
    "json": dict(action="store_true", help="print one JSON object"),
}


def no_progress(p) -> None:
    """--no-progress, and --quiet (its old name in tune) as a hidden alias."""
    p.add_argument("--no-progress", action="store_true", help="no progress lines on stderr")
    p.add_argument("--quiet", dest="no_progress", action="store_true", help=argparse.SUPPRESS)


def add_shared(p, *names, **changes):
    """Add the shared flags ``names`` (keys of ``SHARED``, in this order) to parser ``p``;
    ``changes``: per name, the argparse keywords that differ in this command."""
    for name in names:
        p.add_argument("--" + name.replace("_", "-"), **{**SHARED[name], **changes.get(name, {})})


def number(p, flag: str, conv, default=None, help=None, **limits):
    """Add a numeric flag whose values ``conv(flag, **limits)`` checks (positive_float,
    nonneg_float, positive_int), so the flag is named once."""
    p.add_argument(flag, type=conv(flag, **limits), default=default, help=help)


def named(p, flag: str, metavar: str, help: str, default=None):
    """Add a flag that names a file (or a built-in), shown as ``metavar`` in the help."""
    p.add_argument(flag, default=default, metavar=metavar, help=help)


def add_model_args(p, *, controller=True, gains=True, td=True, out=True):
    """--robot, --nominal, --path (a built-in name or a CSV file), and optionally
    --controller, --gains, --td, --force (the controller and td default to the ones stored
    in the gains file, else smctd and 0.1 s); ``out``: whether the command has --out."""
    named(
        p,
        "--robot",
        "FILE.toml|.urdf",
        "the true robot: a [robot] table (docs/your_robot.md) or a .urdf/.xacro file "
        "(docs/import.md) (default: Drishti)",
    )
    named(
        p,
        "--nominal",
        "FILE.toml|.urdf",
        "the controller's model (default: the same robot as --robot)",
    )
    add_xacro_args(p)
    named(
        p,
        "--path",
        "NAME|FILE.csv",
        f"a built-in path ({', '.join(PATHS)}) or a CSV with columns t,x,y "
        + ("(default: the gains file's, else circle)" if gains else "(default: circle)"),
    )
    p.add_argument(
        "--smooth",
        type=positive_float("--smooth"),
        metavar="NOISE_M",
        help="a recorded CSV path's position noise [m]: smooth it with a smoothing spline "
        "whose residual RMS is NOISE_M (default: interpolate the samples as they are)",
    )
    if controller:
        p.add_argument(
            "--controller",
            default=None,
            help="a built-in controller: smc, smctd, tdc, pid, ... (docs/quantities.md) "
            "(default: the gains file's, else smctd)",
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
            help="run with a controller, td, sat, robot, nominal model or distribution that "
            "contradicts the gains file"
            + (" (only that: it never replaces or deletes files in --out)" if out else ""),
        )


def gains_and_settings(args, *, sat=None, alloc=None, controllers=None):
    """(Gains, settings): controller, td, sat and alloc, each the flag's value (None = not
    given) resolved against what the gains file stores (wmr_jax.io.stored_settings): a
    contradiction is refused unless --force; unset values fall back to smctd / 0.1 s /
    hard / weighted. ``controllers``: the controllers this command accepts (None: any
    registered one)."""
    import wmr_jax
    import wmr_jax.io

    if args.gains in (None, "default"):
        g, meta, file = None, {}, None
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
    allowed = tuple(wmr_jax.controllers.BUILTINS) if controllers is None else controllers
    if st["controller"] not in allowed:
        src = (
            f" (stored in the gains file {file!r})" if given["controller"] is None and file else ""
        )
        raise ValueError(
            f"controller {st['controller']!r}{src} is not accepted here; choose "
            f"from {', '.join(allowed)}"
        )
    if g is None:  # no file: the controller's declared defaults
        g = wmr_jax.controllers.get(st["controller"]).gains()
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


def not_a_file(flag: str, path) -> None:
    """Refuse an output folder that exists as a file (checked before any work)."""
    if path is not None and os.path.exists(path) and not os.path.isdir(path):
        raise ValueError(f"{flag} {path!r} exists and is not a directory")


def save_png(fig, path: str, dpi: int) -> None:
    """Write a matplotlib figure as PNG, atomically."""
    import io

    from tuning.store.files import atomic_write_bytes

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    atomic_write_bytes(path, buf.getvalue())


def sets_t_final(path: str) -> bool:
    """Whether a distribution TOML sets t_final itself (else a study sets its horizon)."""
    from wmr_jax.io import read_toml

    d = read_toml(path, "distribution file")
    d = d.get("distribution", d)
    return isinstance(d, dict) and "t_final" in d


def distribution(spec, horizon, default=None):
    """The scenario distribution of --dist (a TOML file), its events placed within
    ``horizon`` unless it sets t_final; when not given, ``default`` as it is, or (None)
    ``wmr_jax.Distribution()`` within ``horizon``."""
    import dataclasses

    import wmr_jax
    import wmr_jax.io

    if spec:
        dist, sets = wmr_jax.model.distributions.from_toml(spec), sets_t_final(spec)
    elif default is not None:
        return default
    else:
        dist, sets = wmr_jax.Distribution(), False
    return dist if sets else dataclasses.replace(dist, t_final=float(horizon))


def load_gains_arg(spec: str):
    """'default' or a gains.json path -> Gains."""
    import wmr_jax
    import wmr_jax.io

    if spec in (None, "default"):
        return wmr_jax.gains()
    return wmr_jax.io.load_gains(spec)


@contextlib.contextmanager
def host_devices(n, default=None):
    """A block in which JAX starts its backend with ``n`` CPU devices (``--host-devices``),
    or ``default`` when ``n`` is None and ``XLA_FLAGS`` names no count of its own; the
    block must start JAX (``jax.local_device_count()``). ``XLA_FLAGS`` is restored after
    it, so processes started later do not inherit the split. An explicit ``n`` that did
    not take effect (JAX had already started) is a ValueError."""
    import jax

    from wmr_jax.xla import HOST_DEVICES_FLAG
    from wmr_jax.xla import host_devices as ask

    before = os.environ.get("XLA_FLAGS")
    want = n
    if want is None and default is not None and default > 1:
        want = None if HOST_DEVICES_FLAG in (before or "") else default
    if want is not None:
        ask(want)
    try:
        yield
    finally:
        if before is None:
            os.environ.pop("XLA_FLAGS", None)
        else:
            os.environ["XLA_FLAGS"] = before
    if n is not None and jax.local_device_count() != n:
        raise ValueError(
            f"--host-devices {n}: JAX started with {jax.local_device_count()} devices "
            "(set XLA_FLAGS before it starts)"
        )


def add_set(p) -> None:
    """``--set NAME=VALUE`` (repeatable): a quantity of the scenario distribution set on
    top of the one the command draws from (docs/quantities.md: a range as LO:HI); and
    ``--allow-tipping``, which runs a --dist or --set that tips the robot at rest."""
    p.add_argument(
        "--set",
        action="append",
        default=None,
        metavar="NAME=VALUE",
        help="set a distribution quantity, e.g. --set payload_mass=0:5 --set step_prob=0.2 "
        "(ranges LO:HI; the names in docs/quantities.md; repeatable)",
    )
    p.add_argument(
        "--allow-tipping",
        action="store_true",
        help="run a --dist or --set whose payloads tip the robot over at rest (refused "
        "otherwise); each scenario that tips is reported TIPPED",
    )
