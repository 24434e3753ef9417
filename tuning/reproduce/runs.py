"""The runs of the reproduction: SMC's switching gain from the bound (23), the scenario
batch (section IV payload, experiment seeds, ablations) and every run on one path.

Each (controller, path length) pair compiles once: one ``wmr_jax.simulate`` call per
controller and path runs the batch of scenarios [section IV |sin| payload, experiment
seeds 0 .. n-1, the ablations of seed 0] (and, for SMC, a batch of switching gains).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

import wmr_jax
from wmr_jax.model import disturbances as D
from wmr_jax.model import payload as P
from wmr_jax.model import scenario as S
from wmr_jax.model.disturbances import contact_at, friction_torque
from wmr_jax.model.dynamics import Contact, qddot, reduced_inertia, wheel_accel, wheel_bias

from .config import ABLATIONS, CHECK_KEYS, LOST_MM, METRIC_KEYS, PATHS, Config


# ------------------------------------------------------------------------------ the bound (23)
def _model_error_one(plant, nominal, sc, t, q, qd, qdd):
    """|qdd_true - qdd_nominal| (5,) at one reference state under the nominal feed-forward
    torque: the F + D Phi of the bound (23) (docs/model.md)."""
    eta, etad = qd[3:5], qdd[3:5]
    h11, h12, h22 = reduced_inertia(nominal)
    tau = jnp.stack([h11 * etad[0] + h12 * etad[1], h12 * etad[0] + h22 * etad[1]]) + wheel_bias(
        nominal, eta
    )
    p = P.apply(plant, sc.payload, t)
    c = contact_at(plant.r, sc.slip, sc.skid, t)
    tau_true = tau - friction_torque(sc.friction, eta)
    qdd_true = qddot(p, c, q, eta, wheel_accel(p, c, eta, tau_true))
    ci = Contact.ideal(nominal.r)
    qdd_nom = qddot(nominal, ci, q, eta, wheel_accel(nominal, ci, eta, tau))
    return jnp.abs(qdd_true - qdd_nom)


@jax.jit
def _model_error(plant, nominal, scen_batch, ref):
    """max over time of ``_model_error_one`` per scenario (S, 5)."""
    over_t = jax.vmap(_model_error_one, in_axes=(None, None, None, 0, 0, 0, 0))
    over_s = jax.vmap(over_t, in_axes=(None, None, 0, None, None, None, None))
    d = over_s(plant, nominal, scen_batch, ref.t, ref.q, ref.qd, ref.qdd)
    return jnp.max(d, axis=1)


def model_error(plant, nominal, scenarios, ref):
    """max_t |Delta_i(t)| per scenario (S, 5), with slip and skid removed: the nominal
    model's acceleration error of the bound (23), Delta = qdd_true - qdd_nominal at the
    reference state (the paper's SMC designer does not model slip; payload range and
    friction can be bounded in advance)."""
    no_slip = S.stack([s._replace(slip=D.Slip.off(), skid=D.Skid.off()) for s in scenarios])
    return np.asarray(_model_error(plant, nominal, no_slip, ref))


# ------------------------------------------------------------------------------ the scenarios
def paths(cfg: Config) -> dict:
    """name -> (Path, horizon), the horizon rounded to whole control periods."""
    out = {}
    for name in PATHS:
        p = wmr_jax.paths.get(name, literal=cfg.literal)
        t = {"circle": cfg.t_circle, "lawnmower": cfg.t_lawnmower}[name]
        t = p.t_final if t is None else t
        n = int(round(t / cfg.td))
        out[name] = (p, n * cfg.td)
    return out


def ablations(sc):
    """The experiment scenario ``sc`` with one unmodelled effect removed, or only one kept."""
    ideal = S.nominal()._replace(key=sc.key)
    return {
        "full": sc,
        "no_friction": sc._replace(friction=D.Friction.off()),
        "no_slip": sc._replace(slip=D.Slip.off()),
        "no_payload": sc._replace(payload=P.none()),
        "ideal_sensing": sc._replace(sensing=D.Sensing.ideal()),
        "no_torque_limit": sc._replace(tau_max=jnp.full_like(sc.tau_max, jnp.inf)),
        "friction_only": ideal._replace(friction=sc.friction),
        "slip_only": ideal._replace(slip=sc.slip),
        "payload_only": ideal._replace(payload=sc.payload),
    }


def scenarios(cfg: Config, t_final: float) -> list:
    """[section IV |sin| payload] + [experiment analogue, seeds 0 .. n-1] + [ablations of
    experiment seed 0] (an unbatched list; one batch, so one compiled function)."""
    exp = [S.experiment(cfg.seed + i, t_final=t_final) for i in range(cfg.n_seeds)]
    abl = ablations(exp[0])
    return [S.paper(cfg.seed)] + exp + [abl[k] for k in ABLATIONS[1:]]


# ------------------------------------------------------------------------------ the runs
def _gains(cfg: Config, psi):
    return wmr_jax.gains(lam=cfg.lam, psi=psi, eps=cfg.eps)


def _stack_gains(gs):
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *gs)


def _at(a, gi, si):
    return a[gi, si] if gi is not None else a[si]


def _metrics(res, gi, si) -> dict:
    m = {k: float(_at(np.asarray(res.metrics[k]), gi, si)) for k in METRIC_KEYS}
    m["status"] = int(_at(np.asarray(res.status), gi, si))
    t_fail = float(_at(np.asarray(res.t_fail), gi, si))
    if math.isfinite(t_fail):
        m["t_fail_s"] = t_fail
    m["lost_path"] = bool(m["max_path_err_mm"] > LOST_MM or m["status"] != 0)
    return m


def _traj(res, gi, si) -> dict:
    return {"q": np.asarray(_at(res.q, gi, si)), "tau": np.asarray(_at(res.tau, gi, si))}


def _collect(out: dict, cfg: Config, key: str, res, gidx: dict):
    """Metrics, trajectories and ablation rows of one controller row into ``out``."""
    out["metrics"].setdefault("simulation", {})[key] = _metrics(res, gidx["simulation"], 0)
    out["traj"].setdefault("simulation", {})[key] = _traj(res, gidx["simulation"], 0)
    seeds = [_metrics(res, gidx["experiment"], 1 + i) for i in range(cfg.n_seeds)]
    m0 = dict(seeds[0])
    m0["seeds"] = {k: [s[k] for s in seeds] for k in CHECK_KEYS["circle"] + CHECK_KEYS["lawnmower"]}
    m0["seeds"]["lost_path"] = [s["lost_path"] for s in seeds]
    out["metrics"].setdefault("experiment", {})[key] = m0
    out["traj"].setdefault("experiment", {})[key] = _traj(res, gidx["experiment"], 1)
    ab = out.setdefault("ablation", {})
    for j, a in enumerate(ABLATIONS):
        si = 1 if a == "full" else cfg.n_seeds + j
        m = _metrics(res, gidx["experiment"], si)
        ab.setdefault(a, {})[key] = {
            k: m[k]
            for k in (
                "avg_path_err_mm",
                "max_path_err_mm",
                "avg_x_err_mm",
                "avg_y_err_mm",
                "lost_path",
            )
        }


def run_path(cfg: Config, name: str, path, t_final: float, extra_gains=None) -> dict:
    """All runs on one path: SMC (3 switching gains) and SMC-TD over the scenario batch.

    ``extra_gains``: optional {'smc': Gains, 'smctd': Gains} appended to the gains batch
    (the tuned gains of the fair comparison)."""
    plant = wmr_jax.RobotParams.drishti()
    nominal = wmr_jax.RobotParams.drishti()
    ref = path.sample(nominal, t_final, cfg.td)
    scen = scenarios(cfg, t_final)
    # SMC's switching gain from (23): G_i = eta + max |Delta_i|, per study
    delta = model_error(plant, nominal, scen, ref)
    G_sim = cfg.eta + delta[0]
    G_exp = cfg.eta + np.max(delta[1 : 1 + cfg.n_seeds], axis=0)
    smc_g = [_gains(cfg, cfg.psi), _gains(cfg, G_sim), _gains(cfg, G_exp)]
    td_g = [_gains(cfg, cfg.psi)]
    if extra_gains:
        smc_g.append(extra_gains["smc"])
        td_g.append(extra_gains["smctd"])
    kw = dict(
        td=cfg.td,
        t_final=t_final,
        substeps=cfg.substeps,
        sat=cfg.sat,
        div_bound=cfg.div_bound,
        ref=ref,
    )
    batch = S.stack(scen)
    r_smc = wmr_jax.simulate(path, "smc", _stack_gains(smc_g), batch, **kw)
    r_td = wmr_jax.simulate(path, "smctd", _stack_gains(td_g), batch, **kw)
    out = {
        "ref": {"t": np.asarray(ref.t), "q": np.asarray(ref.q), "qd": np.asarray(ref.qd)},
        "size_m": path.size_m,
        "t_final": t_final,
        "G_bound": {"simulation": G_sim, "experiment": G_exp},
        "scenarios": scen,
        "metrics": {},
        "traj": {},
    }
    # (controller key, result, gains index per study)
    rows = [
        ("smc", r_smc, {"simulation": 0, "experiment": 0}),
        ("smc_bound", r_smc, {"simulation": 1, "experiment": 2}),
        ("smctd", r_td, {"simulation": 0, "experiment": 0}),
    ]
    if extra_gains:
        rows += [
            ("smc_tuned", r_smc, {"simulation": 3, "experiment": 3}),
            ("smctd_tuned", r_td, {"simulation": 1, "experiment": 1}),
        ]
    for key, res, gidx in rows:
        _collect(out, cfg, key, res, gidx)
    return out
