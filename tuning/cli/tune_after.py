"""What ``wmr tune`` does after the tuning run: the Pareto front (``--pareto``) and the
MuJoCo check of the tuned against the default gains (``--check mujoco``, docs/mujoco.md).

The check is ``wmr stress --engine mujoco``'s (tuning/studies/mujoco_check.py) on the
run's robot, path, horizon and control period, over the first ``--check-scenarios`` of
its test batch (default: all of it) and the stress grid, with the run's torque limit on
both engines. It writes DIR/mujoco_check.json, the figures (mujoco_engines,
mujoco_worst) and MuJoCo's log (DIR/MUJOCO_LOG.TXT, only when MuJoCo logs), adds a
``mujoco`` key to report.json (``mujoco_report.record``) and a flag to its ``flags`` for
a fall or divergence of the tuned gains or runs outside the agreement band.
"""

from __future__ import annotations

import dataclasses
import os

from .common import number, positive_int

CHECK_MISSING = 'wmr tune --check mujoco needs MuJoCo: pip install "wmr-jax[mujoco]"'


def add_args(p) -> None:
    p.add_argument(
        "--check",
        choices=("mujoco",),
        default=None,
        help="at the end, run the tuned and the default gains in MuJoCo over the stress "
        "grid (wmr stress --engine mujoco's check): mujoco_check.json, figures and "
        "report.json's mujoco key; a fall or divergence of the tuned gains is a flag",
    )
    number(
        p,
        "--check-scenarios",
        positive_int,
        None,
        "--check mujoco: the first N scenarios of the test batch (default: all, --heldout)",
    )


def refuse(args) -> None:
    """What ``--check`` cannot do, refused before the tune starts (ValueError, exit 2)."""
    if args.check is None:
        if args.check_scenarios is not None:
            raise ValueError("--check-scenarios applies to --check mujoco")
        return
    controller = args.controller or "smctd"
    if controller not in ("smctd", "tdc"):
        raise ValueError(
            f"--check mujoco runs the exported law (smctd or tdc), not --controller {controller}"
        )
    if args.schedule is not None:
        raise ValueError("--check mujoco checks fixed gains; --schedule gains are not exported")
    if args.check_scenarios is not None and args.check_scenarios > args.heldout:
        raise ValueError(
            f"--check-scenarios {args.check_scenarios} exceeds the test batch "
            f"({args.heldout} scenarios, --heldout)"
        )
    try:
        import mujoco  # noqa: F401
    except ImportError:
        raise ValueError(CHECK_MISSING) from None


def pareto(args, cfg) -> None:
    """--pareto: the accuracy-vs-chatter front in the run directory, and its line."""
    if not args.pareto:
        return
    from tuning.autotune import pareto as front

    fr = front(
        cfg["problem"],
        cfg["scenarios"],
        search=cfg["search"],
        objective=cfg["objective"]._replace(tv_budget=None),
        out=args.out,
        fmt=args.plot_format,
    )
    c = fr["points"][fr["chosen"]]
    print(
        f"Pareto front: {len(fr['points'])} chatter weights; chosen weight {c['weight']:g}: "
        f"test {c['test_avg_path_err_mm']:.3f} mm, torque TV {c['test_torque_tv']:.1f} N m "
        f"(pareto.csv, pareto.{args.plot_format})"
    )


def check(args, cfg, res) -> dict | None:
    """--check mujoco on the finished run ``res`` (a ``TuneResult`` with its directory):
    the check's files, report.json's ``mujoco`` key and flags (``res.report`` too);
    returns the record (None without --check)."""
    if args.check is None:
        return None
    from tuning.store.files import write_json
    from tuning.studies import mujoco_check, mujoco_report
    from tuning.studies.stress import DEFAULT_GRID
    from wmr_jax.io import load_gains_file, read_checked_json
    from wmr_jax.io.export import _torque_max
    from wmr_jax.io.export_mjcf import plant_options

    from .resolve import robot_file
    from .stress import _support_model, mujoco_figures

    out, problem = res.out, cfg["problem"]
    scen = cfg["scenarios"]
    n = args.check_scenarios or scen.test_size
    test = dataclasses.replace(scen, n_test=n).batches(problem.t_final)[2]
    meta = load_gains_file(os.path.join(out, "gains.json"))[1]
    test = mujoco_check.with_torque_limit(test, _torque_max(meta, None))
    robot = robot_file(args)
    gains, mjcf = {"default": res.default_gains, "tuned": res.gains}, plant_options(robot)
    rep = mujoco_check.run(
        problem, gains, test, DEFAULT_GRID, log_dir=out, mjcf=mjcf,
        support=_support_model(robot), progress=not args.no_progress,
    )  # fmt: skip
    write_json(os.path.join(out, "mujoco_check.json"), rep)
    figs = [] if args.no_plots else mujoco_figures(out, rep, problem, gains, test, mjcf,
                                                   args.plot_format)  # fmt: skip
    rec = dict(mujoco_report.record(rep, "tuned"), file="mujoco_check.json", figures=figs)
    path = os.path.join(out, "report.json")
    on_disk = read_checked_json(path, "report file")
    for r in (on_disk, res.report):
        r["mujoco"] = rec
        r["flags"] = list(r.get("flags", [])) + mujoco_report.report_flags(rec)
    on_disk["files"] = dict(on_disk.get("files", {}), mujoco_check="mujoco_check.json",
                            **{f.split(".")[0]: f for f in figs})  # fmt: skip
    write_json(path, on_disk)
    return rec


def print_check(rec: dict | None, out: str) -> None:
    """The verdict lines of a --check record, and where its files are."""
    if rec is None:
        return
    from tuning.studies import mujoco_report

    print("\n".join(mujoco_report.verdict_lines(rec)))
    files = ", ".join(["mujoco_check.json"] + rec["figures"])
    print(f"wrote {files} in {out}; report.json's mujoco key")
