"""The stress report: how gains fare under what decides deployment on a real robot.

A grid of stresses (``Stress``), each applied to every scenario of a batch: an actuator
input delay and a first-order torque lag (docs/actuator.md; they replace the batch's own
actuator values), an error of the controller's nominal mass (chassis mass and inertia
scaled, as ``tdc_check.nominal_params``), and a common scale of the gains (lam, psi, eps).
Every set of gains is evaluated at every point (hard saturation; statistics over the
scenarios that finished, divergences counted), and the delay margin is found by bisection:
the largest input delay in [0, td] at which the gains still finish every scenario with a
mean path error below ``ratio`` x their own error without stress.
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np

import wmr_jax
from wmr_jax import Batch, Gains, Problem
from wmr_jax._util import check_number
from wmr_jax.io import read_toml
from wmr_jax.simulation.metrics import SUMMARY_KEYS
from wmr_jax.simulation.status import status_counts
from wmr_jax.simulation.summary import improvement, status_fractions, summarize

from .stress_plot import plot  # noqa: F401,E402  (the report's figure: stress.png)

KEYS = SUMMARY_KEYS  # what each stress point reports


@dataclasses.dataclass(frozen=True)
class Stress:
    """One stress point (all effects at once)."""

    name: str
    delay: float = 0.0  # s, input delay (<= td)
    tau_lag: float = 0.0  # s, torque lag time constant
    nominal_scale: float = 1.0  # the controller's nominal mass and inertia x this
    gains_scale: float = 1.0  # lam, psi, eps x this

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"stress name must be a non-empty string, got {self.name!r}")
        where = f"stress {self.name!r}: "
        for f in ("delay", "tau_lag"):
            check_number(where + f, getattr(self, f), noun="number of seconds")
        for f in ("nominal_scale", "gains_scale"):
            check_number(where + f, getattr(self, f), positive=True)


DEFAULT_GRID = (
    Stress("none"),
    Stress("delay 10 ms", delay=0.010),
    Stress("delay 20 ms", delay=0.020),
    Stress("delay 50 ms", delay=0.050),
    Stress("lag 10 ms", tau_lag=0.010),
    Stress("lag 20 ms", tau_lag=0.020),
    Stress("lag 50 ms", tau_lag=0.050),
    Stress("delay 20 ms + lag 20 ms", delay=0.020, tau_lag=0.020),
    Stress("nominal mass -20 %", nominal_scale=0.8),
    Stress("nominal mass +20 %", nominal_scale=1.2),
    Stress("gains x0.8", gains_scale=0.8),
    Stress("gains x1.25", gains_scale=1.25),
)


def load_grid(path: str) -> tuple[Stress, ...]:
    """A grid from TOML: ``[[stress]]`` tables with the fields of ``Stress``."""
    d = read_toml(path, "stress grid")
    unknown_top = sorted(set(d) - {"stress"})
    if unknown_top or not isinstance(d.get("stress"), list) or not d["stress"]:
        raise ValueError(
            f"stress grid {path!r}: expected [[stress]] tables only"
            + (f" (unknown key(s): {', '.join(unknown_top)})" if unknown_top else "")
        )
    names = {f.name for f in dataclasses.fields(Stress)}
    out = []
    for i, t in enumerate(d["stress"]):
        bad = sorted(set(t) - names) if isinstance(t, dict) else ["(not a table)"]
        if bad:
            raise ValueError(
                f"stress grid {path!r}, point {i + 1}: unknown key(s) {', '.join(bad)}"
            )
        if "name" not in t:
            raise ValueError(f"stress grid {path!r}, point {i + 1}: missing key 'name'")
        try:
            out.append(Stress(**t))
        except ValueError as e:
            raise ValueError(f"stress grid {path!r}, point {i + 1}: {e}") from None
    return tuple(out)


def apply(stress: Stress, problem: Problem, gains: Gains, batch: Batch):
    """(problem, gains, batch) under ``stress``."""
    if stress.delay > problem.spec.td:
        raise ValueError(
            f"stress {stress.name!r}: delay {stress.delay} exceeds td = {problem.spec.td}"
        )
    sc = batch.scenario
    dt = sc.tau_max.dtype
    # on the host (numpy): eagerly, each jnp operation here would compile a program
    act = sc.actuator._replace(
        delay=np.full(np.shape(sc.actuator.delay), stress.delay, dt),
        tau_lag=np.full(np.shape(sc.actuator.tau_lag), stress.tau_lag, dt),
    )
    batch = Batch(batch.params, sc._replace(actuator=act))

    def scaled(x, k):
        a = np.asarray(x)
        return jnp.asarray(a * a.dtype.type(k))

    if stress.nominal_scale != 1.0:
        n, s = problem.nominal, stress.nominal_scale
        problem = problem._replace(
            nominal=n._replace(m=scaled(n.m, s), K=scaled(n.K, s), I=scaled(n.I, s))
        )
    if stress.gains_scale != 1.0:
        k, fixed = stress.gains_scale, problem.spec.controller.FIXED
        gains = gains._replace(
            **{f: scaled(getattr(gains, f), k) for f in gains._fields if f not in fixed}
        )
    return problem, gains, batch


def _evaluate(stress, problem, gains, batch):
    p, g, b = apply(stress, problem, gains, batch)
    # the actuator path at every point, the unstressed ones too: one compiled program
    # for the whole grid (the held-out evaluation's, when that batch has an actuator)
    m, st = wmr_jax.evaluate(p, g, b, actuator=True)
    return dict(m, status=st)


def delay_margin(
    problem: Problem,
    gains: Gains,
    batch: Batch,
    *,
    ratio: float = 2.0,
    iters: int = 8,
    base: float | None = None,
) -> dict:
    """The largest input delay in [0, td] (bisection, td / 2^iters resolution) at which
    every scenario finishes with mean avg path error < ratio x the unstressed error."""
    if base is None:
        r = _evaluate(Stress("none"), problem, gains, batch)
        base = summarize(r, r["status"], KEYS)["avg_path_err_mm"]["mean"]

    def ok(d):
        r = _evaluate(Stress("d", delay=d), problem, gains, batch)
        s = summarize(r, r["status"], KEYS)
        return s["diverged"] == 0 and s["avg_path_err_mm"]["mean"] < ratio * base

    td = problem.spec.td
    if base is None or not ok(0.0):
        return {"delay_margin_s": 0.0, "at_least": False, "ratio": ratio, "base_mm": base}
    if ok(td):
        return {"delay_margin_s": td, "at_least": True, "ratio": ratio, "base_mm": base}
    lo, hi = 0.0, td
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return {"delay_margin_s": lo, "at_least": False, "ratio": ratio, "base_mm": base}


def run(
    problem: Problem,
    gains: dict,
    batch: Batch,
    grid=DEFAULT_GRID,
    *,
    reference: str = "default",
    margin_for: str | None = "tuned",
    progress: bool = False,
) -> dict:
    """Evaluate every named set of ``gains`` (e.g. {'default': g0, 'tuned': g1}) at every
    point of ``grid``; per point, each set's summary and the improvement of each set over
    ``reference`` (on the scenarios both finished). With ``margin_for``, that set's delay
    margin. ``progress``: a bar over the points on stderr (``store.progress``).

    Over 60 lines: the report's assembly, point by point, then the margin."""
    from tuning.store.progress import Progress

    bar = Progress(len(grid), "stress", progress)
    bar.phase(
        f"{len(grid)} points x {len(gains)} gains on {batch.n} scenarios (the first point "
        "compiles) ..."
    )
    problem = problem.with_spec(sat="hard")
    points = []
    for i, st in enumerate(grid):
        runs = {name: _evaluate(st, problem, g, batch) for name, g in gains.items()}
        row = {
            "stress": dataclasses.asdict(st),
            "summary": {n: summarize(r, r["status"], KEYS) for n, r in runs.items()},
            "status_counts": {n: status_counts(r["status"]) for n, r in runs.items()},
            "status_fractions": {n: status_fractions(r["status"]) for n, r in runs.items()},
        }
        ref = runs.get(reference)
        if ref is not None:
            row["improvement"] = {
                n: improvement((ref, ref["status"]), (r, r["status"]))
                for n, r in runs.items()
                if n != reference
            }
            row["tv_ratio"] = {
                n: _tv_ratio(row["summary"][reference], row["summary"][n])
                for n in runs
                if n != reference
            }
        points.append(row)
        bar.bar(i + 1, f"point {st.name}")
    bar.close()
    out = {
        "grid": [dataclasses.asdict(s) for s in grid],
        "points": points,
        "n_scenarios": batch.n,
        "reference": reference,
        "td": problem.spec.td,
    }
    if margin_for is not None and margin_for in gains:
        none = next((p for p in points if p["stress"] == dataclasses.asdict(Stress("none"))), None)
        base = None if none is None else none["summary"][margin_for]["avg_path_err_mm"]["mean"]
        bar.phase(f"delay margin of {margin_for!r} (bisection on the input delay) ...")
        out["delay_margin"] = {
            margin_for: delay_margin(problem, gains[margin_for], batch, base=base)
        }
    out["worst"] = worst_point(out, margin_for)
    return out


def _tv_ratio(ref: dict, other: dict):
    a, b = ref["torque_tv"]["mean"], other["torque_tv"]["mean"]
    return None if a is None or b is None or a <= 0 else b / a


def worst_point(report: dict, name: str | None) -> dict | None:
    """The stress point where ``name`` improves least over the reference (a divergence or
    an undefined factor counts as the worst)."""
    if name is None or not report["points"] or "improvement" not in report["points"][0]:
        return None

    def rank(p):
        f = p["improvement"][name]["factor"]
        div = p["summary"][name]["diverged"]
        return (0 if div else 1, -div, -math.inf if f is None else f)

    w = min(report["points"], key=rank)
    return {
        "name": w["stress"]["name"],
        "factor": w["improvement"][name]["factor"],
        "diverged": w["summary"][name]["diverged"],
        "tv_ratio": w["tv_ratio"][name],
        "summary": w["summary"][name],
    }


def status_lines(report: dict) -> list:
    """A line per point and set that had a failed scenario: the fraction of each failure
    status with its 95 % Wilson interval (``summary.status_fractions``); one line saying
    so when none failed."""
    rows = []
    for p in report["points"]:
        for n, fr in p.get("status_fractions", {}).items():
            bad = [k for k in ("tipped", "traction", "diverged", "unsimulated") if fr[k]["count"]]
            cells = [
                f"{k} {fr[k]['count']} ({100 * fr[k]['fraction']:.1f} %, 95 % Wilson "
                f"{100 * fr[k]['ci95'][0]:.1f}-{100 * fr[k]['ci95'][1]:.1f} %)"
                for k in bad
            ]
            if cells:
                rows.append(f"  status at {p['stress']['name']}, {n}: " + ", ".join(cells))
    return rows or ["status: no scenario tipped, lost traction, diverged or went unsimulated"]


def _fmt(v, nd=2):
    return "n/a" if v is None else f"{v:.{nd}f}"


def table(report: dict, names=None) -> str:
    """A plain-text table: per stress point, each set's mean avg path error, mean torque
    TV and divergences, and the improvement factor over the reference."""
    names = names or list(report["points"][0]["summary"])
    ref = report["reference"]
    head = (
        f"{'stress':26s}"
        + "".join(f"{n + ' avg/TV/div':>26s}" for n in names)
        + f"{'x better':>10s}"
    )
    lines = [head]
    for p in report["points"]:
        cells = ""
        for n in names:
            s = p["summary"][n]
            avg, tv = _fmt(s["avg_path_err_mm"]["mean"], 2), _fmt(s["torque_tv"]["mean"], 1)
            cells += f"{avg:>10s} /{tv:>8s} /{s['diverged']:>4d}"
        others = [n for n in names if n != ref]
        f = p.get("improvement", {}).get(others[0], {}).get("factor") if others else None
        lines.append(f"{p['stress']['name']:26s}{cells}{_fmt(f, 1):>10s}")
    for n, m in report.get("delay_margin", {}).items():
        lines.append(
            f"delay margin of {n}: {'>= ' if m['at_least'] else ''}"
            f"{1000 * m['delay_margin_s']:.1f} ms (error < {m['ratio']:g} x unstressed)"
        )
    lines += status_lines(report)
    return "\n".join(lines)
