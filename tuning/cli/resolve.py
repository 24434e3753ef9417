"""What a command simulates: the robot, the nominal model, the path, the horizon and the
scenario distribution, from its flags, else from what the --gains file records of its
tuning run (``wmr_jax.io.tuned_for``), else the defaults (docs/your_robot.md, "The same
numbers everywhere")."""

from __future__ import annotations

import functools
import os
import sys

from .common import PATHS, distribution
from .urdf_flags import URDF_SUFFIXES, check_used, xacro_options


def record(args) -> dict:
    """What --gains says its gains were tuned on (``wmr_jax.io.tuned_for``; every entry
    None for 'default' or a file without the record), read once per command."""
    import wmr_jax.io

    if getattr(args, "_record", None) is None:
        spec = getattr(args, "gains", None)
        meta = {} if spec in (None, "default") else wmr_jax.io.load_gains_file(spec)[1]
        args._record = wmr_jax.io.tuned_for(meta, spec)
        args._record["nominal"] = meta.get("nominal")
    return args._record


def same_params(a, b) -> bool:
    """Whether two unbatched RobotParams agree (to float32 rounding)."""
    da, db = a.to_dict(), b.to_dict()
    return all(abs(da[k] - db[k]) <= 1e-6 * max(1.0, abs(db[k])) for k in da)


def _contradicts(args, flag: str, what: str) -> None:
    """Refuse a flag that contradicts the gains file's record, unless --force."""
    if not getattr(args, "force", False):
        raise ValueError(
            f"{flag} contradicts the gains file {args.gains!r}: its gains were tuned on {what} "
            "(leave the flag out to use it, or give --force to run anyway)"
        )


def load_robot(path, *, with_import: bool = False, cli=None):
    """The robot file ``path`` as a ``wmr_jax.model.robot.Robot``: a TOML file, or a
    .urdf/.xacro file through the importer (``wmr_jax.io.urdf_robot``: the same [robot]
    table a ``wmr import urdf`` file holds, its defaults printed on stderr), read with the
    command ``cli``'s --arg and --package (``urdf_flags.xacro_options``).
    ``with_import``: (Robot, the ``Imported`` record or None)."""
    from wmr_jax.model import robot as R

    if not str(path).endswith(URDF_SUFFIXES):
        r = R.load(path)
        return (r, None) if with_import else r
    try:
        st = os.stat(path)
        key = (os.path.abspath(path), st.st_mtime_ns, st.st_size)
    except OSError:
        key = (str(path), 0, 0)  # the importer names the missing file
    opts = xacro_options(cli)
    frozen = tuple(tuple(sorted(opts[k].items())) for k in ("args", "packages"))
    r, imp = _imported(*key, *frozen)
    return (r, imp) if with_import else r


@functools.lru_cache(maxsize=8)
def _imported(path: str, _mtime: int, _size: int, xargs: tuple, packages: tuple):
    """A URDF robot, read (and its defaults printed) once per file version and xacro
    options per process."""
    from wmr_jax.io import urdf_robot

    r, imp = urdf_robot.load(path, args=dict(xargs), packages=dict(packages))
    print(f"wmr: {urdf_robot.defaults_note(imp)}", file=sys.stderr)
    return r, imp


def robot_file(args):
    """The true robot as a ``wmr_jax.model.robot.Robot`` (params, limits, uncertainty):
    --robot, else the gains file's record, else None (Drishti). --robot contradicting the
    record is refused unless --force."""
    from wmr_jax.model import robot as R

    check_used(args)
    rec = record(args)
    if not getattr(args, "robot", None):
        return rec["robot"]
    mine = load_robot(args.robot, cli=args)
    if rec["robot"] is not None and not same_params(mine.params, rec["robot"].params):
        _contradicts(
            args, "--robot", f"the robot recorded in it ({rec['robot'].name or 'another robot'})"
        )
    elif rec["robot"] is None and rec["distribution"] is not None:
        if not same_params(mine.params, R.RobotParams.drishti()):
            _contradicts(args, "--robot", "Drishti (the default robot)")
    return mine


def robots(args):
    """(true robot, nominal model) as RobotParams: --robot / --nominal, else the gains
    file's record, else Drishti; the nominal model defaults to the true robot."""
    import wmr_jax
    import wmr_jax.io

    r = robot_file(args)
    robot = wmr_jax.RobotParams.drishti() if r is None else r.params
    rec = record(args)
    stored = (
        None
        if not isinstance(rec.get("nominal"), dict)
        else wmr_jax.RobotParams.from_dict(rec["nominal"], where="the gains file's nominal")
    )
    if args.nominal:
        nominal = load_robot(args.nominal, cli=args).params
        if stored is not None and not same_params(nominal, stored):
            _contradicts(args, "--nominal", "another nominal model")
    elif stored is not None:
        nominal = stored
    else:
        nominal = robot
    return robot, nominal


def path_spec(args) -> str:
    """--path, else the gains file's path (the CSV it was read from, or a built-in name),
    else the circle."""
    if args.path:
        return args.path
    rec = record(args)
    if rec.get("path_file"):
        return rec["path_file"]
    if rec.get("path") in PATHS:
        return rec["path"]
    return "circle"


def cli_path(args, nominal, literal: bool = False):
    """The command's path: ``path_spec``, smoothed by --smooth (else, for the gains file's
    own path, the smoothing it was tuned with) and checked against the robot's limits."""
    r = robot_file(args)
    smooth = getattr(args, "smooth", None)
    if smooth is None and not args.path:
        smooth = record(args).get("smooth")
    return path_arg(
        path_spec(args), nominal, literal, None if r is None else r.limits, smooth=smooth
    )


def horizon(args, path) -> float:
    """--t-final, else the gains file's horizon when the path is the tuned one, else the
    path's."""
    if args.t_final is not None:
        return args.t_final
    rec = record(args)
    if rec.get("t_final") is not None and not args.path:
        return rec["t_final"]
    return path.t_final


def scenario_distribution(args, horizon_s: float, *, preset=None, actuator: bool = False):
    """``_scenario_distribution`` with the ``--set`` quantities applied."""
    from wmr_jax.model import distributions

    from .sets import parse_sets

    d = _scenario_distribution(args, horizon_s, preset=preset, actuator=actuator)
    d = distributions.with_overrides(d, parse_sets(getattr(args, "set", None)))
    check_standing(args, d)
    return d


def check_standing(args, d) -> None:
    """Refuse a --dist or --set distribution whose payloads tip the robot over at rest
    (``robot.check_standing``: the offending corner named) unless --allow-tipping."""
    from wmr_jax.model import robot as R

    if getattr(args, "allow_tipping", False):
        return
    if getattr(args, "dist", None) or getattr(args, "set", None):
        R.check_standing(d, robot_file(args), "--dist/--set (--allow-tipping runs it)")


def _scenario_distribution(args, horizon_s: float, *, preset=None, actuator: bool = False):
    """The distribution a study draws from: --dist FILE, else the preset ``preset`` (the
    --payload flag's value, scaled to the robot), else the gains file's record, else the
    robot's default (``wmr_jax.model.robot.distribution``; ``actuator``: with the drive's
    delay and lag ranges). A flag contradicting the record is refused unless --force."""
    from wmr_jax.model import robot as R

    rec = record(args)
    robot = robot_file(args)
    stored = rec["distribution"]
    spec = getattr(args, "dist", None)
    if spec:
        d = distribution(spec, horizon_s)
        d = R.with_limits(d, robot)
        flag = "--dist"
    elif preset is not None:
        d = R.distribution(robot, preset, horizon_s, actuator=actuator)
        flag = "--payload"
    elif stored is not None:
        return stored
    else:
        return R.distribution(robot, None, horizon_s, actuator=actuator)
    if stored is not None and d != stored:
        _contradicts(args, flag, "another scenario distribution")
    return d


def path_arg(spec: str, nominal, literal: bool = False, limits=None, smooth: float | None = None):
    """A built-in path by name or a CSV file (made consistent with the nominal robot,
    smoothed by ``smooth`` [m] (--smooth), checked against the robot's ``limits``: v_max,
    wheel_speed_max)."""
    import math

    import wmr_jax
    import wmr_jax.io

    if spec in PATHS:
        if smooth is not None:
            raise ValueError("--smooth applies to a recorded path (a CSV file), not " + spec)
        return wmr_jax.paths.get(spec, literal=literal)
    if spec.lower().endswith(".csv"):
        if literal:
            raise ValueError("--literal applies to the built-in circle and lawn mower only")
        kw = {}
        if limits is not None:
            if math.isfinite(limits.v_max):
                kw["v_max"] = limits.v_max
            if math.isfinite(limits.wheel_speed_max):
                kw["wheel_rate_max"] = limits.wheel_speed_max
        return wmr_jax.paths.from_csv(spec, params=nominal, smooth=smooth, **kw)
    raise ValueError(f"unknown path {spec!r}; choose from {', '.join(PATHS)} or give a .csv file")


def make_problem(args, st: dict, nominal, **kw):
    """``wmr_jax.Problem.build`` for --path and --t-final (``path_spec``, ``horizon``) with
    the resolved settings ``st`` of ``gains_and_settings`` (controller, td, sat, alloc),
    tip-over and traction checked on the robot's supports (``robot.support_model``)."""
    import wmr_jax
    import wmr_jax.io
    from wmr_jax.model.robot import problem_physics

    path = cli_path(args, nominal)
    kw = {**problem_physics(robot_file(args)), **kw}
    return wmr_jax.Problem.build(
        path,
        st["controller"],
        td=st["td"],
        t_final=horizon(args, path),
        sat=st["sat"],
        alloc=st["alloc"],
        nominal=nominal,
        **kw,
    )
