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

from . import mujoco_report as _report
from .mujoco_report import FLAG_RATIO, FLAG_RULE, flags, table  # noqa: F401 (re-exported)

KEYS = _stress.KEYS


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


def closed_loop(problem, gains, params, sc, *, settle_s=1.0, mjcf=None, record=False) -> dict:
    """One scenario in MuJoCo: {metric: value for metrics.KEYS, "status", "reason",
    "t_fail"; ``record``: "xy", P at t = 0 and after each hold}. ``problem``: the
    reference, nominal model, td, substeps, controller (smctd or tdc), sat and alloc;
    ``gains`` a ``Gains``; ``params`` the true ``RobotParams``; the torque limit is the
    scenario's; ``mjcf`` the robot's own model options (``export_mjcf.plant_options``:
    casters, com_z; None: Drishti's). MuJoCo's log: wherever the caller's ``log_to`` says."""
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
    status, reason, t_fail, xy = OK, None, math.inf, [plant.observe()[0][:2]]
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
        xy.append(q1[:2])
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
    rec = {"xy": np.array(xy)} if record else {}
    return dict(out, status=status, reason=reason, t_fail=t_fail, **rec)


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


def evaluate(
    problem, gains, batch, *, threads: int = 1, log_dir=None, mjcf=None, tick=None
) -> dict:
    """Every scenario of ``batch`` in MuJoCo: {metric: (S,), "status": (S,), "reason":
    [S]} (``threads`` > 1: a thread pool; MuJoCo releases the GIL in mj_step). MuJoCo's
    log file goes to ``log_dir`` (None: no file); ``tick(k)`` is called with the number
    of scenarios done after each (in this thread)."""
    jobs = [scenario_at(batch, i) for i in range(batch.n)]

    def one(job):
        return closed_loop(problem, gains, *job, mjcf=mjcf)

    res = []
    with log_to(log_dir), cf.ThreadPoolExecutor(max(threads, 1)) as ex:
        for r in ex.map(one, jobs) if threads > 1 else map(one, jobs):
            res.append(r)
            if tick is not None:
                tick(len(res))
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
    (``reduced``; then each point's ``scenarios``: every scenario's error and status in
    both engines, and the report's ``worst`` scenario) and the flags. MuJoCo's log goes to
    ``log_dir`` (None: no file); ``mjcf`` the robot's model options (``closed_loop``);
    ``support`` a ``SupportModel``: the reduced model's tip-over check and its agreement
    with MuJoCo; ``progress``: a bar over the MuJoCo runs (``store.progress``: tqdm on a
    terminal, a line every 10 s and the heartbeat's phase otherwise)."""
    from tuning.store.progress import Progress

    problem = problem.with_spec(sat="hard")
    t0 = time.perf_counter()
    others = [n for n in gains if n != reference]
    bar = Progress(len(others) + len(grid) * len(gains) * batch.n, "mujoco", progress)
    bar.phase(f"the ideal plant's floor of {', '.join(others) or 'no set'} ...")
    floor = {}
    for n in others:
        floor[n] = ideal_floor(problem, gains[n], batch, log_dir=log_dir, mjcf=mjcf)
        bar.bar(len(floor), f"floor of {n}")
    ctx = dict(threads=threads, log_dir=log_dir, mjcf=mjcf, support=support, done=len(floor))
    points = []
    for st in grid:
        points.append(_point(st, problem, gains, batch, reference, floor if reduced else None,
                             bar, ctx))  # fmt: skip
    bar.close()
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
        out["worst"] = _report.worst(out, next(iter(others), reference))
    out["flags"] = flags(out)
    return out


def _point(st, problem, gains: dict, batch, reference: str, floor, bar, ctx: dict) -> dict:
    """One stress point of ``run``: every set in MuJoCo (a bar update per scenario), the
    comparison, the statuses and, with the band's ``floor`` (None: no reduced model),
    every scenario's reduced-model error and the band."""
    runs = {}
    for name, g in gains.items():
        p, g2, b2 = _stress.apply(st, problem, g, batch)
        done, what = ctx["done"], f"point {st.name}, {name}"
        kw = {k: ctx[k] for k in ("threads", "log_dir", "mjcf")}
        runs[name] = evaluate(p, g2, b2, tick=lambda k, d=done, w=what: bar.bar(d + k, w), **kw)
        ctx["done"] = done + batch.n
    point = dict(stress=_stress.dataclasses.asdict(st), **_compare(runs, reference))
    point["status_counts"] = {n: status_counts(r["status"]) for n, r in runs.items()}
    point["status_fractions"] = {n: status_fractions(r["status"]) for n, r in runs.items()}
    if floor is not None:
        red = {n: _stress._evaluate(st, problem, g, batch) for n, g in gains.items()}
        point["band"] = {n: _band.band(runs[n], red[n], floor[n]) for n in floor}
        point["scenarios"] = _report.per_scenario(runs, red)
    point.update(_support(st, problem, gains, batch, ctx["support"], runs))
    return point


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


def worst_runs(problem, gains: dict, batch, report: dict, *, log_dir=None, mjcf=None):
    """The report's worst scenario (``mujoco_report.worst``) run again with its
    trajectory in both engines: {"t" [s], "t0" (the metrics' window's start),
    "reference", "reduced", "mujoco" ((n, 2) of the tracked point P [m]),
    "reduced_status", "mujoco_status" (messages)}; None when the report has no worst
    scenario."""
    from wmr_jax.simulation.run import simulate_batch
    from wmr_jax.simulation.status import message

    w = report.get("worst")
    if w is None:
        return None
    p, g, b = _stress.apply(_stress.Stress(**w["stress"]), problem.with_spec(sat="hard"),
                            gains[w["set"]], batch)  # fmt: skip
    with log_to(log_dir):
        mj = closed_loop(p, g, *scenario_at(b, w["scenario"]), mjcf=mjcf, record=True)
    red = simulate_batch(p.with_spec(save=True).for_batch(b, actuator=True), g, b)
    i = w["scenario"]
    return {
        "t": np.asarray(problem.ref.t, float),
        "t0": float(problem.metrics_from),
        "reference": np.asarray(problem.ref.q, float)[:, :2],
        "reduced": np.asarray(red.q[i], float)[:, :2],
        "mujoco": mj["xy"],
        "reduced_status": message(np.asarray(red.status)[i]),
        "mujoco_status": message(mj["status"]),
    }


def with_torque_limit(batch, torque_max: float | None):
    """``batch`` with every scenario's torque limit at most ``torque_max`` [N m] (None:
    unchanged): the gains file's limit applied to the plant of both engines."""
    if torque_max is None or math.isinf(torque_max):
        return batch
    sc = batch.scenario
    tm = np.minimum(np.asarray(sc.tau_max), float(torque_max)).astype(np.asarray(sc.tau_max).dtype)
    return type(batch)(batch.params, sc._replace(tau_max=jnp.asarray(tm)))
