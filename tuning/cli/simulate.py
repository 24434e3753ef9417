"""wmr simulate: one closed-loop run, Tables I/II metrics as a table or JSON."""

from __future__ import annotations

import json

from .common import (
    add_model_args,
    add_set,
    add_shared,
    gains_and_settings,
    named,
    output_file,
    positive_int,
)
from .resolve import (
    cli_path,
    horizon,
    record,
    robot_file,
    robots,
    scenario_distribution,
)
from .sets import parse_sets


def add_parser(sub):
    p = sub.add_parser("simulate", help="run one closed-loop simulation")
    add_model_args(p, out=False)
    add_shared(
        p,
        "payload",
        "t_final",
        "substeps",
        "sat",
        "alloc",
        payload={
            "default": None,
            "help": "a built-in scenario (paper: section IV's payload; default: a scenario "
            "of the gains file's distribution, else paper)",
        },
    )
    named(
        p,
        "--dist",
        "FILE.toml",
        "draw the scenario from this distribution (the format of wmr montecarlo --dist; "
        "default: the gains file's)",
    )
    p.add_argument(
        "--scenario",
        type=positive_int("--scenario", 0),
        default=None,
        help="scenario number K of the distribution's seeded sequence (default: the tuning "
        "run's first test scenario, else 0 of --seed)",
    )
    p.add_argument("--literal", action="store_true", help="paper-literal reference (docs/model.md)")
    add_shared(p, "seed", "dtype")
    named(
        p,
        "--plot",
        "FILE.png|svg|pdf",
        "draw the path against the reference, the wheel torques with their "
        "limits and the sliding variables",
    )
    add_shared(p, "json")
    add_set(p)
    p.set_defaults(func=run)


def run(args) -> int:
    import wmr_jax
    import wmr_jax.io
    from wmr_jax.model.robot import problem_physics

    if args.plot:
        output_file("--plot", args.plot)
    robot, nominal = robots(args)
    path = cli_path(args, nominal, literal=args.literal)
    g, st = gains_and_settings(args, sat=args.sat, alloc=args.alloc)
    t_final = horizon(args, path)
    wmr_jax.simulation.problem.check_horizon(st["td"], t_final)
    robot, sc, args.payload = _scenario(args, robot, t_final)
    res = wmr_jax.simulate(
        path,
        st["controller"],
        g,
        sc,
        params=robot,
        nominal=nominal,
        td=st["td"],
        t_final=t_final,
        substeps=args.substeps,
        sat=st["sat"],
        alloc=st["alloc"],
        **problem_physics(robot_file(args)),
    )
    out = _result(res, args, path, st, t_final)
    if args.plot:
        from wmr_jax.io.plots import plot_run

        title = f"{st['controller']} on {path.name}, payload {args.payload}"
        from tuning.store.files import save_figure

        save_figure(plot_run(res, title=title, tau_max=sc.tau_max, gains=g), args.plot, dpi=120)
    if args.json:
        print(json.dumps(out))
    else:
        _print_table(out)
    return 0


def _scenario(args, robot, t_final):
    """(true plant, Scenario, its description): --payload's built-in scenario, else
    scenario K of the distribution (--dist, else the gains file's: then by default the
    tuning run's first test scenario, the one its figures show), else the paper's."""
    import jax
    import numpy as np

    from wmr_jax.model import distributions as D
    from wmr_jax.model import scenario

    rec = record(args)
    drawn = args.dist is not None or args.scenario is not None or rec["distribution"] is not None
    if parse_sets(args.set) and not drawn:  # checked first: never silently unused
        raise ValueError("--set changes a distribution: give --dist, --scenario or tuned --gains")
    if args.payload is not None and args.dist is None and args.scenario is None:
        sc = scenario.preset(args.payload, seed=args.seed, t_final=t_final)
        return robot, _limited(sc, robot_file(args)), args.payload
    if args.payload is not None:
        raise ValueError("give --payload (a built-in scenario) or --dist/--scenario, not both")
    if args.dist is None and rec["distribution"] is None:
        if args.scenario is not None:
            raise ValueError("--scenario draws from a distribution: give --dist or tuned --gains")
        sc = scenario.preset("paper", seed=args.seed, t_final=t_final)
        return robot, _limited(sc, robot_file(args)), "paper"
    dist = scenario_distribution(args, t_final)
    b = rec["batches"]
    if args.scenario is None and args.dist is None and b is not None:
        seed, k = b["seed"], b["n_train"] + b["n_heldout"]
        what = f"test scenario 0 of the tuning run (seed {seed}, scenario {k})"
    else:
        seed, k = args.seed, 0 if args.scenario is None else args.scenario
        what = f"scenario {k} of the distribution (seed {seed})"
    D.check_index_range(k, 1)
    batch = D.sample(dist, jax.random.PRNGKey(seed), D.index_array(np.array([k])), robot)[0]
    one = jax.tree_util.tree_map(lambda x: x[0], batch)
    return one.params, one.scenario, what


def _limited(sc, robot):
    """A built-in scenario with the robot file's torque limit (the lower of the two)."""
    import math

    import jax.numpy as jnp

    if robot is None or not math.isfinite(robot.limits.torque_max):
        return sc
    return sc._replace(tau_max=jnp.minimum(sc.tau_max, robot.limits.torque_max))


def _result(res, args, path, st, t_final) -> dict:
    """The metrics and the run's settings and outcome, as JSON-ready numbers."""
    import numpy as np

    import wmr_jax
    import wmr_jax.io

    out = {k: float(v) for k, v in res.metrics.items()}
    out.update(
        path=path.name,
        controller=st["controller"],
        payload=args.payload,
        td=st["td"],
        t_final=t_final,
        diverged=bool(res.diverged),
        status=wmr_jax.STATUS_NAMES[int(res.status)],
    )
    if np.isfinite(float(res.t_fail)):
        out["t_fail"] = float(res.t_fail)
    return out


def _outcome(out: dict) -> str:
    """'' for a run that finished, else its status and time (tipped over at 0.2 s)."""
    if not out["diverged"]:
        return ""
    word = {"tipped over": "TIPPED", "lost traction": "TRACTION"}.get(out["status"], "DIVERGED")
    when = f" at {out['t_fail']:g} s" if "t_fail" in out else ""
    return f"  {word}: {out['status']}{when}"


def _print_table(out: dict) -> None:
    print(
        f"{out['controller']} on {out['path']} (payload {out['payload']}, td {out['td']} s, "
        f"{out['t_final']:g} s){_outcome(out)}"
    )
    print(f"{'':12s}{'avg [mm]':>10s}{'max [mm]':>10s}{'avg [%]':>9s}{'max [%]':>9s}")
    for lab, k in (("x error", "x_err"), ("y error", "y_err"), ("path error", "path_err")):
        print(
            f"{lab:12s}{out['avg_' + k + '_mm']:10.2f}{out['max_' + k + '_mm']:10.2f}"
            f"{out['avg_' + k + '_pct']:9.3f}{out['max_' + k + '_pct']:9.3f}"
        )
    print(
        f"torque total variation {out['torque_tv']:.3f} N m, control energy "
        f"{out['control_energy']:.3f} N^2 m^2 s"
    )
