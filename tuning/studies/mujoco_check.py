"""Gains checked in a second physics engine: the closed loop in MuJoCo (docs/mujoco.md).

The law is ``wmr_jax.controllers.law_numpy.Law``, the NumPy reference of the C export (one
law, two targets), stepped every td with a zero-order hold around ``mujoco.mj_step`` on
the plant of ``mujoco_plant.Plant`` (one scenario of the run's distribution mapped onto
MuJoCo: payload bodies and their time profiles, wheel damping and frictionloss, input
delay, filter lag, torque limits). The metrics are the reduced model's
(wmr_jax/simulation/metrics.py): the path error of the tracked point P sampled after every
hold interval, torque TV and energy of the applied commands; a run is diverged when its
path error leaves ``problem.div_bound`` (ERROR_BOUND) or its physics fails (non-finite or
MuJoCo's warnings: NONFINITE; the chassis fell over: TIPPED, ``mujoco_plant.FALL_ANGLE``
and ``WHEEL_OFF_S``), with the reason kept.

``run`` evaluates named sets of gains over the same scenarios and the same stress grid as
``tuning.studies.stress`` (``stress.apply`` makes each point), next to the reduced model's
figures for them, and flags a point (``FLAG_RULE``) where the two engines disagree about
the gains.
"""

from __future__ import annotations

import concurrent.futures as cf
import math
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from tuning.studies import mujoco_band as _band
from tuning.studies import stress as _stress
from tuning.studies.mujoco_plant import Plant
from wmr_jax.controllers.law_numpy import NOMINAL_KEYS, Law
from wmr_jax.io.export_mjcf import log_to
from wmr_jax.model.params import RobotParams
from wmr_jax.simulation.metrics import KEYS as METRIC_KEYS
from wmr_jax.simulation.status import ERROR_BOUND, NONFINITE, OK, status_counts
from wmr_jax.simulation.summary import improvement, status_fractions, summarize

KEYS = _stress.KEYS
FLAG_RATIO = 3.0
FLAG_RULE = (
    "flag: the tuned set is not better than the reference in MuJoCo (factor <= 1), "
    "falls (TIPPED) or diverges in any MuJoCo scenario, leaves the agreement band in "
    f"any scenario, or the reduced model's factor exceeds MuJoCo's by more than "
    f"{FLAG_RATIO:g}x"
)


def scenario_at(batch, i: int):
    """(true robot, scenario) number i of a ``Batch``, as host (NumPy) values."""
    p = batch.params
    params = RobotParams(**{f: float(np.asarray(getattr(p, f))[i]) for f in NOMINAL_KEYS})
    return params, jax.tree_util.tree_map(lambda a: np.asarray(a)[i], batch.scenario)


@jax.jit
def _noise_draws(key, ks):
    def one(k):
        kq, kd = jax.random.split(jax.random.fold_in(key, k))
        return jax.random.normal(kq, (5,), jnp.float32), jax.random.normal(kd, (5,), jnp.float32)

    return jax.vmap(one)(ks)


def _sensing(sc, n: int):
    """measure(q, qd, k) with the reduced model's draws (wmr_jax.model.disturbances.measure:
    the same keys, so the same noise at every step), or None when the sensing is exact."""
    sn = sc.sensing
    nq, nd, quant = (np.asarray(getattr(sn, f), float) for f in ("noise_q", "noise_qd", "quant_q"))
    if not (np.any(nq) or np.any(nd) or np.any(quant)):
        return None
    zq, zd = (np.asarray(a, float) for a in _noise_draws(jnp.asarray(sc.key), jnp.arange(n)))
    step = np.where(quant > 0, quant, 1.0)

    def measure(q, qd, k):
        q, qd = q + nq * zq[k], qd + nd * zd[k]
        return np.where(quant > 0, np.round(q / step) * step, q), qd

    return measure


def closed_loop(
    problem, gains, params: RobotParams, sc, *, settle_s: float = 1.0, mjcf=None
) -> dict:
    """One scenario in MuJoCo: {metric: value for metrics.KEYS, "status", "reason",
    "t_fail"}. ``problem``: the reference, nominal model, td, substeps, controller (smctd
    or tdc), sat and alloc; ``gains`` a ``Gains``; the torque limit is the scenario's;
    ``mjcf`` the robot's own model options (``export_mjcf.plant_options``: casters,
    com_z; None: Drishti's)."""
    spec = problem.spec
    if spec.controller_name not in ("smctd", "tdc"):
        raise ValueError(
            f"the MuJoCo check runs the exported law (smctd or tdc), not {spec.controller_name!r}"
        )
    ref = [np.asarray(a, np.float64) for a in (problem.ref.t, problem.ref.q)]
    ref_qd, ref_qdd = (np.asarray(a, np.float64) for a in (problem.ref.qd, problem.ref.qdd))
    t, rq = ref
    n, td = t.shape[0] - 1, spec.td
    tmax = float(np.min(np.asarray(sc.tau_max)))
    law = Law(
        {k: np.asarray(getattr(gains, k), float) for k in ("lam", "psi", "eps", "w")},
        {k: float(np.asarray(getattr(problem.nominal, k))) for k in NOMINAL_KEYS},
        td,
        sat=spec.sat,
        alloc=spec.alloc,
        controller=spec.controller_name,
        torque_max=None if math.isinf(tmax) else tmax,
    )
    plant = Plant(params, sc, td, spec.substeps, **(mjcf or {}))
    plant.reset(np.asarray(problem.q0, float), np.asarray(problem.eta0, float), settle_s)
    measure = _sensing(sc, n)
    bound, t0 = float(problem.div_bound), float(problem.metrics_from)
    ep, exy, taus = [], [], []
    status, reason, t_fail = OK, None, math.inf
    for k in range(n):
        q, qd = plant.observe()
        if measure is not None:
            q, qd = measure(q, qd, k)
        tau = law.step(q, qd, rq[k], ref_qd[k], ref_qdd[k])
        bad = (NONFINITE, "non-finite torque") if not np.all(np.isfinite(tau)) else None
        bad = bad or plant.advance(tau)
        if bad is not None:
            (status, reason), t_fail = bad, t[k + 1]
            break
        q1 = plant.observe()[0]
        ex, ey = q1[0] - rq[k + 1, 0], q1[1] - rq[k + 1, 1]
        if not ex * ex + ey * ey <= bound**2:
            status, reason, t_fail = ERROR_BOUND, "error above bound", t[k + 1]
            break
        taus.append(tau)
        if t[k + 1] >= t0:
            exy.append((abs(ex), abs(ey)))
            ep.append(math.hypot(ex, ey))
    out = _metrics(
        np.array(exy).reshape(-1, 2), np.array(ep), np.array(taus).reshape(-1, 2), t, t0, td
    )
    return dict(out, status=status, reason=reason, t_fail=t_fail)


def _metrics(exy, ep, taus, t, t0, td) -> dict:
    """metrics.finalize's figures from the samples inside the window (t >= t0)."""
    w = t[1 : 1 + len(taus)] >= t0  # which torques count (metrics.update's weight)
    dtau = np.r_[0.0, np.sum(np.abs(np.diff(taus, axis=0)), axis=1)] if len(taus) else np.zeros(0)
    n = max(len(ep), 1)

    def mx(a):
        return 1e3 * float(np.max(a)) if len(a) else 0.0

    vals = {
        "avg_x_err_mm": 1e3 * float(np.sum(exy[:, 0])) / n,
        "max_x_err_mm": mx(exy[:, 0]),
        "avg_y_err_mm": 1e3 * float(np.sum(exy[:, 1])) / n,
        "max_y_err_mm": mx(exy[:, 1]),
        "avg_path_err_mm": 1e3 * float(np.sum(ep)) / n,
        "max_path_err_mm": mx(ep),
        "rms_path_err_mm": 1e3 * math.sqrt(float(np.sum(ep**2)) / n + 1e-30),
        "torque_tv": float(np.sum(dtau[w])),
        "control_energy": float(np.sum(taus[w] ** 2) * td),
    }
    assert set(vals) == set(METRIC_KEYS)
    return vals


def ideal_floor(problem, gains, batch, *, log_dir=None, mjcf=None) -> float:
    """MuJoCo's avg path error [mm] of ``gains`` on the ideal plant (``scenario.nominal``:
    no payload, friction, delay, noise) of the nominal robot, under the torque limit of
    ``batch``'s first scenario: the floor of the agreement band (mujoco_band.py)."""
    from wmr_jax.model.scenario import nominal

    sc = jax.tree_util.tree_map(np.asarray, nominal())
    sc = sc._replace(tau_max=np.asarray(batch.scenario.tau_max)[0])
    params = RobotParams(
        **{f: float(np.asarray(getattr(problem.nominal, f))) for f in NOMINAL_KEYS}
    )
    with log_to(log_dir):
        return float(closed_loop(problem, gains, params, sc, mjcf=mjcf)["avg_path_err_mm"])


def evaluate(problem, gains, batch, *, threads: int = 1, log_dir=None, mjcf=None) -> dict:
    """Every scenario of ``batch`` in MuJoCo: {metric: (S,), "status": (S,), "reason":
    [S]} (``threads`` > 1: a thread pool; MuJoCo releases the GIL in mj_step). MuJoCo's
    log file goes to ``log_dir`` (None: no file)."""
    jobs = [scenario_at(batch, i) for i in range(batch.n)]

    def one(job):
        return closed_loop(problem, gains, *job, mjcf=mjcf)

    with log_to(log_dir):
        if threads > 1:
            with cf.ThreadPoolExecutor(threads) as ex:
                res = list(ex.map(one, jobs))
        else:
            res = [one(j) for j in jobs]
    out = {k: np.array([r[k] for r in res]) for k in METRIC_KEYS}
    out["status"] = np.array([r["status"] for r in res], np.int32)
    out["reason"] = [r["reason"] for r in res]
    return out


def _compare(runs: dict, reference: str) -> dict:
    row = {"summary": {n: summarize(r, r["status"], KEYS) for n, r in runs.items()}}
    ref = runs.get(reference)
    if ref is not None:
        others = [n for n in runs if n != reference]
        row["improvement"] = {
            n: improvement((ref, ref["status"]), (runs[n], runs[n]["status"])) for n in others
        }
        row["tv_ratio"] = {
            n: _stress._tv_ratio(row["summary"][reference], row["summary"][n]) for n in others
        }
    row["diverged_reasons"] = {
        n: sorted({x for x in r["reason"] if x}) for n, r in runs.items() if "reason" in r
    }
    return row


def run(
    problem,
    gains: dict,
    batch,
    grid=_stress.DEFAULT_GRID,
    *,
    reference: str = "default",
    threads: int = 1,
    reduced: bool = True,
    log_dir=None,
    mjcf=None,
    support=None,
    progress: bool = False,
) -> dict:
    """Every named set of ``gains`` at every point of ``grid`` in MuJoCo over the scenarios
    of ``batch`` (hard saturation, as the stress report), with the reduced model's report
    (``reduced``) and the flags. MuJoCo's log goes to ``log_dir`` (None: no file); ``mjcf``
    the robot's model options (``closed_loop``); ``support`` a ``SupportModel``: the reduced
    model's tip-over check and its agreement with MuJoCo; ``progress``: a line per point."""
    problem = problem.with_spec(sat="hard")
    t0 = time.perf_counter()
    others = [n for n in gains if n != reference]
    floor = {n: ideal_floor(problem, gains[n], batch, log_dir=log_dir, mjcf=mjcf) for n in others}
    points = []
    for st in grid:
        runs = {}
        for name, g in gains.items():
            p, g2, b2 = _stress.apply(st, problem, g, batch)
            runs[name] = evaluate(p, g2, b2, threads=threads, log_dir=log_dir, mjcf=mjcf)
        point = dict(stress=_stress.dataclasses.asdict(st), **_compare(runs, reference))
        point["status_counts"] = {n: status_counts(r["status"]) for n, r in runs.items()}
        point["status_fractions"] = {n: status_fractions(r["status"]) for n, r in runs.items()}
        if reduced:
            red = {n: _stress._evaluate(st, problem, gains[n], batch) for n in others}
            point["band"] = {n: _band.band(runs[n], red[n], floor[n]) for n in others}
        point.update(_support(st, problem, gains, batch, support, runs))
        points.append(point)
        if progress:
            print(f"MuJoCo: point {len(points)}/{len(grid)} ({st.name}) done "
                  f"[{time.perf_counter() - t0:.0f} s]", file=sys.stderr, flush=True)  # fmt: skip
    out = {
        "engine": "mujoco",
        "mujoco_version": __import__("mujoco").__version__,
        "points": points,
        "n_scenarios": batch.n,
        "reference": reference,
        "td": problem.spec.td,
        "seconds": time.perf_counter() - t0,
        "flag_rule": FLAG_RULE,
        "band_rule": _band.BAND_RULE,
        "floor_mm": floor,
    }
    if reduced:
        t1 = time.perf_counter()
        out["reduced"] = _stress.run(
            problem, gains, batch, grid, reference=reference, margin_for=None
        )
        out["reduced_seconds"] = time.perf_counter() - t1
    out["flags"] = flags(out)
    return out


def _support(st, problem, gains: dict, batch, support, runs: dict) -> dict:
    """{"support": per set, the reduced model's support check of the runs at stress point
    ``st`` (status counts) and which scenarios fell in one engine and not the other};
    {} without a ``support`` model."""
    from wmr_jax.simulation import support_check
    from wmr_jax.simulation.run import simulate_batch

    if support is None:
        return {}
    out = {}
    for name, g in gains.items():
        p, g2, b2 = _stress.apply(st, problem, g, batch)
        res = simulate_batch(p.with_spec(save=True).for_batch(b2, actuator=True), g2, b2)
        chk = support_check.check(support, b2, res, p.spec.td)
        out[name] = {
            "status_counts": status_counts(chk["status"]),
            "agreement": _band.tip_agreement(runs[name]["status"], chk["status"]),
        }
    return {"support": out}


def flags(report: dict) -> list:
    """[(point name, set, why)] by ``FLAG_RULE``."""
    out = []
    red = report.get("reduced", {}).get("points")
    for i, p in enumerate(report["points"]):
        for name, imp in p.get("improvement", {}).items():
            fm = imp["factor"]
            why = []
            if fm is None or fm <= 1:
                why.append("not better than " + report["reference"] + " in MuJoCo")
            if red is not None:
                rp = red[i]
                fr = rp["improvement"][name]["factor"]
                if fr is not None and fm is not None and fm > 0 and fr / fm > FLAG_RATIO:
                    why.append(f"reduced model {fr / fm:.1f}x more optimistic")
            why += _band.verdict(p, name)
            if why:
                out.append((p["stress"]["name"], name, "; ".join(why)))
    return out


def _tip_lines(report: dict, other) -> list:
    """The tip-over agreement of set ``other``: a line per point where either engine had a
    scenario tip over, or one line saying none did."""
    rows, seen = [], False
    for p in report["points"]:
        a = p.get("support", {}).get(other, {}).get("agreement")
        seen = seen or a is not None
        if a is not None and any(a.values()):
            rows.append(
                f"  tipped ({other}) at {p['stress']['name']}: both engines {len(a['both'])}, "
                f"reduced only {len(a['reduced_only'])}, MuJoCo only {len(a['mujoco_only'])}"
            )
    return rows or ([f"  tipped ({other}): no scenario in either engine"] if seen else [])


def _f(v, nd=2):
    return "n/a" if v is None else f"{v:.{nd}f}"


def table(report: dict, names=None) -> str:
    """Per stress point: each set's mean avg path error [mm] in the reduced model and in
    MuJoCo, the factor of the first non-reference set over the reference in each, its TV
    ratio in MuJoCo, MuJoCo's divergences and the flag."""
    names = names or list(report["points"][0]["summary"])
    ref = report["reference"]
    other = next((n for n in names if n != ref), None)
    red = report.get("reduced", {}).get("points")
    flagged = {(a, b) for a, b, _ in report.get("flags", [])}
    head = f"{'stress':26s}" + "".join(f"{'red ' + n:>12s}" for n in names) + f"{'red x':>8s}"
    head += "".join(f"{'mj ' + n:>12s}" for n in names) + f"{'mj x':>8s}{'mj TV':>7s}{'div':>5s}"
    head += f"{'band':>6s}"
    lines = [head]
    for i, p in enumerate(report["points"]):
        nm = p["stress"]["name"]
        cells = f"{nm:26s}"
        for src in (red[i] if red else None, p):
            for n in names:
                v = None if src is None else src["summary"][n]["avg_path_err_mm"]["mean"]
                cells += f"{_f(v, 3):>12s}"
            f = None if src is None or other is None else src["improvement"][other]["factor"]
            cells += f"{_f(f, 1):>8s}"
        tv = p.get("tv_ratio", {}).get(other)
        div = "/".join(str(p["summary"][n]["diverged"]) for n in names)
        b = p.get("band", {}).get(other)
        cells += f"{_f(tv, 2):>7s}{div:>5s}{'-' if b is None else len(b['outside']):>6}"
        cells += "  FLAG" if (nm, other) in flagged else ""
        lines.append(cells)
    lines.append(FLAG_RULE)
    if report.get("floor_mm"):
        floors = ", ".join(f"{n} {v:.3f} mm" for n, v in report["floor_mm"].items())
        lines.append(_band.BAND_RULE + f"; floor {floors}; band: scenarios outside")
    for nm, n, why in report.get("flags", []):
        lines.append(f"  {nm}: {n}: {why}")
    lines += _tip_lines(report, other) + _stress.status_lines(report)
    s = f"MuJoCo {report['mujoco_version']}: {report['n_scenarios']} scenarios x "
    s += f"{len(report['points'])} points x {len(names)} sets in {report['seconds']:.1f} s"
    if "reduced_seconds" in report:
        s += f"; reduced model {report['reduced_seconds']:.1f} s"
    lines.append(s)
    return "\n".join(lines)


def with_torque_limit(batch, torque_max: float | None):
    """``batch`` with every scenario's torque limit at most ``torque_max`` [N m] (None:
    unchanged): the gains file's limit applied to the plant of both engines."""
    if torque_max is None or math.isinf(torque_max):
        return batch
    sc = batch.scenario
    tm = np.minimum(np.asarray(sc.tau_max), float(torque_max)).astype(np.asarray(sc.tau_max).dtype)
    return type(batch)(batch.params, sc._replace(tau_max=jnp.asarray(tm)))
