"""Reproduce Roy et al.: the simulation study (section IV), an analogue of the experiment
(section V), Tables I/II beside the paper's numbers, and the check of the paper's claim.

Everything is batched so that each (controller, path length) pair compiles once: one
``simulate`` call per controller and path runs a batch of scenarios
[section IV |sin| payload, experiment seed 0, 1, ..., n-1] (and, for SMC, a batch of
switching gains). Figures are drawn from the saved trajectories afterwards.

Choices the paper leaves open (see ``Config`` and docs/reproduce.md):
- SMC-TD: psi = 0.5, eps = 0.5 on every coordinate (the project defaults).
- SMC, rule 1 ('smc'): the same switching magnitude G = psi and the same eps, so the two
  controllers differ only in the equivalent control (nominal model vs time-delay estimate).
- SMC, rule 2 ('smc_bound'): G from the bound (23), G_i = eta + max_t |Delta_i(t)|, where
  Delta = qdd_true - qdd_nominal is the nominal-model error at the reference state under the
  nominal feed-forward torque, maximised over the study's scenarios with slip removed (the
  paper's SMC designer does not model slip; payload range and friction can be bounded).
- The same sliding surface s = ed + Lambda e (20) with Lambda = 2 for both; hard sat (24)/(37).
"""
from __future__ import annotations

import dataclasses
import math
import os
import time

import numpy as np

# ------------------------------------------------------------------------- the paper's numbers
# Table I (circle, experiment): % of the 3 m diameter. Table II (lawn mower, experiment):
# % as printed (the paper's 'maximum path length', about 2.45 m by its own ratios).
PAPER_TABLE1 = {
    "smc": {"avg_x_err_mm": 49.4, "avg_x_err_pct": 1.65, "max_x_err_mm": 156.0, "max_x_err_pct": 5.2,
            "avg_y_err_mm": 59.3, "avg_y_err_pct": 1.98, "max_y_err_mm": 179.0, "max_y_err_pct": 5.97},
    "smctd": {"avg_x_err_mm": 14.8, "avg_x_err_pct": 0.49, "max_x_err_mm": 41.0, "max_x_err_pct": 1.37,
              "avg_y_err_mm": 14.6, "avg_y_err_pct": 0.49, "max_y_err_mm": 41.0, "max_y_err_pct": 1.37},
}
PAPER_TABLE2 = {
    "smc": {"avg_path_err_mm": 42.62, "avg_path_err_pct": 1.74, "max_path_err_mm": 116.89,
            "max_path_err_pct": 4.76},
    "smctd": {"avg_path_err_mm": 12.52, "avg_path_err_pct": 0.51, "max_path_err_mm": 55.66,
              "max_path_err_pct": 2.27},
}

PATHS = ("circle", "lawnmower")
STUDIES = ("simulation", "experiment")
# rows of the comparison: key -> label
CONTROLLERS = {"smc": "SMC (G = psi)", "smc_bound": "SMC (G from (23))", "smctd": "SMC-TD"}
SMC_VARIANTS = ("smc", "smc_bound")
# what the check compares, per path (Table I: x and y; Table II: path error)
CHECK_KEYS = {"circle": ("avg_x_err_mm", "max_x_err_mm", "avg_y_err_mm", "max_y_err_mm"),
              "lawnmower": ("avg_path_err_mm", "max_path_err_mm")}
METRIC_KEYS = ("avg_x_err_mm", "max_x_err_mm", "avg_y_err_mm", "max_y_err_mm",
               "avg_path_err_mm", "max_path_err_mm", "rms_path_err_mm", "torque_tv",
               "control_energy", "avg_x_err_pct", "max_x_err_pct", "avg_y_err_pct",
               "max_y_err_pct", "avg_path_err_pct", "max_path_err_pct")
LOST_MM = 1000.0  # a run whose path error exceeds 1 m has lost the path


@dataclasses.dataclass(frozen=True)
class Config:
    """Settings of one reproduction run (defaults: the paper's section IV settings)."""

    quick: bool = False
    literal: bool = False
    n_seeds: int = 8          # experiment-analogue scenarios (seed 0 is the one plotted)
    td: float = 0.1           # s, control period = delay (section IV)
    lam: float = 2.0          # Lambda on all coordinates (section IV)
    psi: float = 0.5          # SMC-TD switching gain (and SMC's G under rule 1)
    eps: float = 0.5          # boundary layer of sat(s / eps)
    eta: float = 0.05         # reaching margin of the bound (23) [m/s^2, rad/s^2]
    substeps: int = 10
    sat: str = "hard"         # the paper's sat
    div_bound: float = 5.0    # m; runs continue past 1 m so that a lost path is visible
    t_circle: float | None = None     # s (default: one lap, 2 pi / 0.25)
    t_lawnmower: float | None = None  # s (default: two periods, 50 s)
    dpi: int = 100
    tuned: bool = False
    tune_steps: int = 40
    tuned_from: str | None = None   # results.json of an earlier --tuned run: reuse its gains
    tune_scenarios: int = 4
    seed: int = 0

    def __post_init__(self):
        if self.n_seeds < 1:
            raise ValueError(f"n_seeds must be >= 1, got {self.n_seeds}")
        if self.dpi < 30 or self.dpi > 600:
            raise ValueError(f"dpi must be in [30, 600], got {self.dpi}")
        for name in ("td", "lam", "psi", "eps", "div_bound"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive, got {v}")
        if self.eta < 0:
            raise ValueError(f"eta must be non-negative, got {self.eta}")

    @classmethod
    def quick_config(cls, **kw):
        base = dict(quick=True, n_seeds=2, t_circle=3.0, t_lawnmower=3.0, dpi=60, tuned=False)
        base.update(kw)
        return cls(**base)


# ------------------------------------------------------------------------------ the bound (23)
def _model_error_fn():
    """jit: max over (scenarios, time) of |qdd_true - qdd_nominal| per coordinate (5,),
    at the reference state under the nominal feed-forward torque (the F + D Phi of (23))."""
    import jax
    import jax.numpy as jnp

    from wmr_jax import payload as P
    from wmr_jax.disturbances import contact_at, friction_torque
    from wmr_jax.dynamics import Contact, qddot, reduced_inertia, wheel_accel, wheel_bias

    def one(plant, nominal, sc, t, q, qd, qdd):
        eta, etad = qd[3:5], qdd[3:5]
        h11, h12, h22 = reduced_inertia(nominal)
        tau = jnp.stack([h11 * etad[0] + h12 * etad[1], h12 * etad[0] + h22 * etad[1]]) \
            + wheel_bias(nominal, eta)
        p = P.apply(plant, sc.payload, t)
        c = contact_at(plant.r, sc.slip, sc.skid, t)
        qdd_true = qddot(p, c, q, eta, wheel_accel(p, c, eta, tau - friction_torque(sc.friction, eta)))
        ci = Contact.ideal(nominal.r)
        qdd_nom = qddot(nominal, ci, q, eta, wheel_accel(nominal, ci, eta, tau))
        return jnp.abs(qdd_true - qdd_nom)

    def f(plant, nominal, scen_batch, ref):
        over_t = jax.vmap(one, in_axes=(None, None, None, 0, 0, 0, 0))
        over_s = jax.vmap(over_t, in_axes=(None, None, 0, None, None, None, None))
        d = over_s(plant, nominal, scen_batch, ref.t, ref.q, ref.qd, ref.qdd)
        return jnp.max(d, axis=1)  # (S, 5): per scenario

    return jax.jit(f)


_MODEL_ERROR = None


def model_error(plant, nominal, scenarios, ref):
    """max_t |Delta_i(t)| per scenario (S, 5), with slip and skid removed."""
    global _MODEL_ERROR
    from wmr_jax import disturbances as D
    from wmr_jax import scenario as S

    if _MODEL_ERROR is None:
        _MODEL_ERROR = _model_error_fn()
    no_slip = S.stack([s._replace(slip=D.Slip.off(), skid=D.Skid.off()) for s in scenarios])
    return np.asarray(_MODEL_ERROR(plant, nominal, no_slip, ref))


# --------------------------------------------------------------------------------- the runs
def _paths(cfg: Config):
    import wmr_jax

    out = {}
    for name in PATHS:
        p = wmr_jax.paths.get(name, literal=cfg.literal)
        t = {"circle": cfg.t_circle, "lawnmower": cfg.t_lawnmower}[name]
        t = p.t_final if t is None else t
        n = int(round(t / cfg.td))
        out[name] = (p, n * cfg.td)
    return out


ABLATIONS = ("full", "no_friction", "no_slip", "no_payload", "ideal_sensing", "no_torque_limit",
             "friction_only", "slip_only", "payload_only")


def ablations(sc):
    """The experiment scenario ``sc`` with one unmodelled effect removed, or only one kept."""
    import jax.numpy as jnp

    from wmr_jax import disturbances as D
    from wmr_jax import payload as P
    from wmr_jax import scenario as S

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


def _scenarios(cfg: Config, t_final: float):
    """[section IV |sin| payload] + [experiment analogue, seeds 0 .. n-1] + [ablations of
    experiment seed 0] (an unbatched list; one batch, so one compiled function)."""
    from wmr_jax import scenario as S

    exp = [S.experiment(cfg.seed + i, t_final=t_final) for i in range(cfg.n_seeds)]
    abl = ablations(exp[0])
    return [S.paper(cfg.seed)] + exp + [abl[k] for k in ABLATIONS[1:]]


def _gains(cfg: Config, psi):
    import wmr_jax

    return wmr_jax.gains(lam=cfg.lam, psi=psi, eps=cfg.eps)


def _stack_gains(gs):
    import jax
    import jax.numpy as jnp

    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *gs)


def _metrics(res, gi, si) -> dict:
    m = {}
    for k in METRIC_KEYS:
        a = np.asarray(res.metrics[k])
        m[k] = float(a[gi, si] if gi is not None else a[si])
    st = np.asarray(res.status)
    tf = np.asarray(res.t_fail)
    m["status"] = int(st[gi, si] if gi is not None else st[si])
    t_fail = float(tf[gi, si] if gi is not None else tf[si])
    if math.isfinite(t_fail):
        m["t_fail_s"] = t_fail
    m["lost_path"] = bool(m["max_path_err_mm"] > LOST_MM or m["status"] != 0)
    return m


def _traj(res, gi, si) -> dict:
    take = lambda a: np.asarray(a[gi, si] if gi is not None else a[si])
    return {"q": take(res.q), "tau": take(res.tau)}


def run_path(cfg: Config, name: str, path, t_final: float, extra_gains=None) -> dict:
    """All runs on one path: SMC (3 switching gains) and SMC-TD over the scenario batch.

    ``extra_gains``: optional {'smc': Gains, 'smctd': Gains} appended to the gains batch
    (the tuned gains of the fair comparison)."""
    import wmr_jax
    from wmr_jax import scenario as S

    plant = wmr_jax.RobotParams.drishti()
    nominal = wmr_jax.RobotParams.drishti()
    ref = path.sample(nominal, t_final, cfg.td)
    scen = _scenarios(cfg, t_final)
    batch = S.stack(scen)
    # SMC's switching gain from (23): G_i = eta + max |Delta_i|, per study
    delta = model_error(plant, nominal, scen, ref)
    G_sim = cfg.eta + delta[0]
    G_exp = cfg.eta + np.max(delta[1:1 + cfg.n_seeds], axis=0)
    smc_g = [_gains(cfg, cfg.psi), _gains(cfg, G_sim), _gains(cfg, G_exp)]
    td_g = [_gains(cfg, cfg.psi)]
    if extra_gains:
        smc_g.append(extra_gains["smc"])
        td_g.append(extra_gains["smctd"])
    kw = dict(td=cfg.td, t_final=t_final, substeps=cfg.substeps, sat=cfg.sat,
              div_bound=cfg.div_bound, ref=ref)
    r_smc = wmr_jax.simulate(path, "smc", _stack_gains(smc_g), batch, **kw)
    r_td = wmr_jax.simulate(path, "smctd", _stack_gains(td_g), batch, **kw)
    size = path.size_m
    out = {"ref": {"t": np.asarray(ref.t), "q": np.asarray(ref.q), "qd": np.asarray(ref.qd)},
           "size_m": size, "t_final": t_final, "G_bound": {"simulation": G_sim, "experiment": G_exp},
           "scenarios": scen, "metrics": {}, "traj": {}}
    # (controller key, result, gains index per study)
    rows = [("smc", r_smc, {"simulation": 0, "experiment": 0}),
            ("smc_bound", r_smc, {"simulation": 1, "experiment": 2}),
            ("smctd", r_td, {"simulation": 0, "experiment": 0})]
    if extra_gains:
        rows += [("smc_tuned", r_smc, {"simulation": 3, "experiment": 3}),
                 ("smctd_tuned", r_td, {"simulation": 1, "experiment": 1})]
    for key, res, gidx in rows:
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
            ab.setdefault(a, {})[key] = {k: m[k] for k in ("avg_path_err_mm", "max_path_err_mm",
                                                            "avg_x_err_mm", "avg_y_err_mm", "lost_path")}
    return out


# -------------------------------------------------------------------------------- the check
def check(metrics: dict, smc_key: str, td_key: str = "smctd", n_seeds: int = 1) -> dict:
    """Does SMC-TD beat SMC in average and maximum error on both paths?

    ``metrics[path][study][controller]``. Returns per study: per path and key a bool, the
    overall answer, and for the experiment the number of seeds where every item holds."""
    out = {}
    for study in STUDIES:
        items = {}
        for path in PATHS:
            a, b = metrics[path][study][smc_key], metrics[path][study][td_key]
            for k in CHECK_KEYS[path]:
                items[f"{path}_{k}"] = bool(b[k] < a[k])
        res = {"items": items, "all": all(items.values())}
        if study == "experiment" and "seeds" in metrics[PATHS[0]][study][smc_key]:
            wins = 0
            for i in range(n_seeds):
                ok = all(metrics[p][study][td_key]["seeds"][k][i] < metrics[p][study][smc_key]["seeds"][k][i]
                         for p in PATHS for k in CHECK_KEYS[p])
                wins += int(ok)
            res["seeds_all_hold"] = wins
            res["n_seeds"] = n_seeds
        out[study] = res
    return out


def ratios(metrics: dict, smc_key: str, td_key: str = "smctd") -> dict:
    """SMC / SMC-TD average-error ratios (the paper: 3.3-4.1x in its experiment)."""
    out = {}
    for study in STUDIES:
        r = {}
        for path in PATHS:
            for k in CHECK_KEYS[path]:
                if k.startswith("avg"):
                    b = metrics[path][study][td_key][k]
                    r[f"{path}_{k}"] = metrics[path][study][smc_key][k] / max(b, 1e-9)
        out[study] = r
    return out


PAPER_RATIOS = {"circle_avg_x_err_mm": 49.4 / 14.8, "circle_avg_y_err_mm": 59.3 / 14.6,
                "lawnmower_avg_path_err_mm": 42.62 / 12.52}


# ----------------------------------------------------------------------------- tables.md
def _fmt(v, nd=2):
    return f"{v:.{nd}f}" if abs(v) < 1e4 else f"{v:.3g}"


def _row(label, m, keys, status=True):
    cells = []
    for k in keys:
        cells += [_fmt(m[k + "_mm"], 1 if m[k + "_mm"] >= 100 else 2), _fmt(m[k + "_pct"], 2)]
    note = ""
    if status and m.get("lost_path"):
        note = " (lost the path)"
    return f"| {label}{note} | " + " | ".join(cells) + " |"


def tables_md(results: dict, cfg: Config) -> str:
    lit = " (paper-literal references)" if cfg.literal else ""
    M = results["metrics"]
    rows_ours = [k for k in CONTROLLERS] + [k for k in ("smc_tuned", "smctd_tuned") if k in M["circle"]["simulation"]]
    label = dict(CONTROLLERS, smc_tuned="SMC, tuned", smctd_tuned="SMC-TD, tuned")
    L = [f"# Tables I and II: ours beside the paper{lit}", ""]
    L.append(f"Settings: Lambda = {cfg.lam:g}, td = {cfg.td:g} s, psi = {cfg.psi:g}, eps = {cfg.eps:g}, "
             f"{cfg.sat} sat, nominal mass 35 kg; circle {results['settings']['t_final_s']['circle']:g} s, "
             f"lawn mower {results['settings']['t_final_s']['lawnmower']:g} s. Experiment analogue: seed 0 "
             f"(the plotted run); mean over {cfg.n_seeds} seeds below. Percentages: of the 3 m "
             f"circle diameter and of 2.4 m for the lawn mower (the paper's Table II % are "
             f"printed as published).")
    L.append("")
    def table_rows(path, keys, paper, paper_title, ncol):
        """Paper rows, then ours (experiment seed 0, simulation, experiment seed mean)."""
        out = [f"| **{paper_title}** |" + " |" * ncol]
        for c, lab in (("smc", "SMC"), ("smctd", "SMC-TD")):
            out.append(_row(lab, paper[c], keys, status=False))
        for study, title in (("experiment", "Ours, experiment analogue (section V), seed 0"),
                             ("simulation", "Ours, simulation study (section IV)")):
            out.append(f"| **{title}** |" + " |" * ncol)
            for c in rows_ours:
                out.append(_row(label[c], M[path][study][c], keys))
        out.append(f"| **Ours, experiment analogue, mean over {cfg.n_seeds} seeds** |" + " |" * ncol)
        size = results["metrics"][path]["size_m"]
        for c in rows_ours:
            out.append(_row(label[c], _seed_mean(M[path]["experiment"][c], keys, size), keys, status=False))
        return out

    # ---- Table I
    k1 = ("avg_x_err", "max_x_err", "avg_y_err", "max_y_err")
    hdr = ("| Controller | x avg [mm] | x avg [%] | x max [mm] | x max [%] | y avg [mm] | y avg [%] "
           "| y max [mm] | y max [%] |")
    sep = "|" + "---|" * 9
    L += ["## Table I: circular path, x_c and y_c position error", "", hdr, sep]
    L += table_rows("circle", k1, PAPER_TABLE1, "Paper, experiment (Table I)", 8)
    L.append("")
    # ---- Table II
    k2 = ("avg_path_err", "max_path_err")
    L += ["## Table II: lawn mower path, path error (Euclidean)", "",
          "| Controller | avg [mm] | avg [%] | max [mm] | max [%] |", "|" + "---|" * 5]
    L += table_rows("lawnmower", k2, PAPER_TABLE2, "Paper, experiment (Table II)", 4)
    L.append("")
    # ---- switching gains
    L += ["## Switching gains", "",
          "| Path | Study | SMC G from (23), (x, y, phi, theta_r, theta_l) [m/s^2, rad/s^2] |", "|---|---|---|"]
    for p in PATHS:
        for s in STUDIES:
            g = results["settings"]["G_bound"][p][s]
            L.append(f"| {p} | {s} | " + ", ".join(f"{x:.3g}" for x in g) + " |")
    L.append("")
    if "tuned_gains" in results:
        L += ["## Tuned gains (fair comparison; (x, y, phi, theta_r, theta_l))", "",
              "| Path | Controller | lam [1/s] | psi or G [m/s^2] | eps [m/s] |", "|---|---|---|---|---|"]
        for p in PATHS:
            for c, g in results["tuned_gains"][p].items():
                L.append(f"| {p} | {c} | " + " | ".join(", ".join(f"{x:.3g}" for x in g[k])
                                                   for k in ("lam", "psi", "eps")) + " |")
        L.append("")
    # ---- ablation
    L += ["## Why: the experiment analogue (seed 0) with one effect removed, or only one kept", "",
          "Average path error [mm] (max in parentheses).", "",
          "| Scenario | " + " | ".join(f"{label[c]}, {p}" for p in PATHS for c in CONTROLLERS) + " |",
          "|" + "---|" * (1 + len(PATHS) * len(CONTROLLERS))]
    for a in ABLATIONS:
        cells = []
        for p in PATHS:
            for c in CONTROLLERS:
                m = results["ablation"][p][a][c]
                cells.append(f"{_fmt(m['avg_path_err_mm'], 1)} ({_fmt(m['max_path_err_mm'], 0)})")
        L.append(f"| {a.replace('_', ' ')} | " + " | ".join(cells) + " |")
    L.append("")
    # ---- the check
    L += ["## Does SMC-TD beat SMC in average and maximum error on both paths?", ""]
    for line in check_lines(results):
        L.append(f"- {line}")
    L.append("")
    return "\n".join(L)


def _seed_mean(m: dict, keys, size_m) -> dict:
    out = {}
    for k in keys:
        v = float(np.mean(m["seeds"][k + "_mm"]))
        out[k + "_mm"] = v
        out[k + "_pct"] = v / (10.0 * size_m)
    return out


def check_lines(results: dict) -> list[str]:
    lines = []
    variants = [(k, CONTROLLERS[k], "smctd", "SMC-TD") for k in SMC_VARIANTS]
    if "smc_tuned" in results["check"]:
        variants.append(("smc_tuned", "SMC, tuned", "smctd_tuned", "SMC-TD, tuned"))
    for key, lab, td_key, td_lab in variants:
        for study in STUDIES:
            c = results["check"][key][study]
            failed = [k for k, v in c["items"].items() if not v]
            verdict = "YES, reproduced" if c["all"] else "NO, not reproduced (SMC-TD not better in: " + ", ".join(failed) + ")"
            extra = ""
            if "seeds_all_hold" in c:
                extra = f"; all items hold in {c['seeds_all_hold']}/{c['n_seeds']} seeds"
            lost = [p for p in PATHS if results["metrics"][p][study][key]["lost_path"]]
            lost_td = [p for p in PATHS if results["metrics"][p][study][td_key]["lost_path"]]
            if lost:
                extra += f"; SMC lost the path (> 1 m) on {', '.join(lost)}"
            if lost_td:
                extra += f"; SMC-TD lost the path (> 1 m) on {', '.join(lost_td)}"
            lines.append(f"{study}, {lab} vs {td_lab}: {verdict}{extra}")
    return lines


# -------------------------------------------------------------------------------- figures
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


STYLE = {"smc": dict(color="tab:red", lw=1.2, label="SMC (G = psi)"),
         "smc_bound": dict(color="tab:orange", lw=1.2, ls="--", label="SMC (G from (23))"),
         "smctd": dict(color="tab:blue", lw=1.4, label="SMC-TD"),
         "smc_tuned": dict(color="tab:purple", lw=1.2, ls="-.", label="SMC, tuned"),
         "smctd_tuned": dict(color="tab:green", lw=1.4, ls=":", label="SMC-TD, tuned")}


def _save(fig, out_dir, name, dpi, written):
    path = os.path.join(out_dir, name)
    fig.savefig(path, dpi=dpi)
    _plt().close(fig)
    written.append(name)


def _finish_xy(fig, ax, title):
    """Labels, equal aspect, legend and grid of an x-y path plot."""
    ax.set_xlabel("x_c [m]")
    ax.set_ylabel("y_c [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8, loc="best")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()


def _heading_arrows(ax, q, every):
    idx = np.arange(0, q.shape[0], every)
    ax.quiver(q[idx, 0], q[idx, 1], np.cos(q[idx, 2]), np.sin(q[idx, 2]), angles="xy",
              scale_units="inches", scale=2.2, width=0.005, color="0.4", label="desired heading")


def _payload_series(scenario, t):
    import jax
    import jax.numpy as jnp

    from wmr_jax import payload as P

    return np.asarray(jax.vmap(lambda s: P.total_mass(scenario.payload, s))(jnp.asarray(t)))


def _slip_spans(scenario):
    s = scenario.slip
    t0, dur = np.asarray(s.t0), np.asarray(s.dur)
    k = np.asarray(s.kappa_r) + np.asarray(s.kappa_l)
    return [(a, a + d) for a, d, kk in zip(t0, dur, k) if kk > 0]


def _error_plot(ax, t, series, ylabel, log_if=20.0):
    peaks = []
    for key, e in series.items():
        ax.plot(t, e, **STYLE[key])
        peaks.append(max(float(np.max(e)), 1e-6))
    if max(peaks) / min(peaks) > log_if:
        ax.set_yscale("log")
        ax.set_ylim(bottom=max(1e-3, min(float(np.percentile(e[1:], 5)) for e in series.values()) / 2))
        ylabel += " (log scale)"
    ax.set_xlabel("time t [s]")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)


def figures(runs: dict, cfg: Config, out_dir: str) -> list[str]:
    """Figures analogous to the paper's Figs. 2-8 and 10-15 (PNG, labelled axes, SI units)."""
    plt = _plt()
    written = []
    dpi = cfg.dpi
    keys = list(CONTROLLERS)  # the paper-setting comparison; tuned runs get their own figure
    lit = " (paper-literal)" if cfg.literal else ""
    C, Lw = runs["circle"], runs["lawnmower"]
    tC, tL = C["ref"]["t"], Lw["ref"]["t"]

    # Fig. 2: payload of the simulation study
    fig, ax = plt.subplots(figsize=(6, 3.2))
    tt = np.linspace(0.0, max(tC[-1], tL[-1]), 1000)
    ax.plot(tt, 35.0 + _payload_series(C["scenarios"][0], tt), color="k")
    ax.axhline(35.0, color="0.5", ls=":", label="nominal 35 kg")
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("robot mass m [kg]")
    ax.set_title("Fig. 2 analogue: |sin| payload variation (simulation)")
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    _save(fig, out_dir, "fig02_payload_simulation.png", dpi, written)

    # Fig. 3 / Fig. 6: desired paths (with desired heading arrows)
    for run, name, title, every in ((C, "fig03_circle_desired.png", "Fig. 3 analogue: desired circle", 20),
                                    (Lw, "fig06_lawnmower_desired.png", "Fig. 6 analogue: desired lawn mower path", 25)):
        q = run["ref"]["q"]
        fig, ax = plt.subplots(figsize=(5.2, 4.6))
        ax.plot(q[:, 0], q[:, 1], "k-", label="desired path of (x_c, y_c)")
        ax.plot(q[0, 0], q[0, 1], "go", label="start")
        _heading_arrows(ax, q, every)
        _finish_xy(fig, ax, title + lit)
        _save(fig, out_dir, name, dpi, written)

    # Fig. 7: desired wheel velocities
    qd = Lw["ref"]["qd"]
    fig, ax = plt.subplots(figsize=(6, 3.2))
    ax.plot(tL, qd[:, 3], label="right wheel, d theta_R / dt")
    ax.plot(tL, qd[:, 4], "--", label="left wheel, d theta_L / dt")
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("wheel velocity [rad/s]")
    ax.set_title("Fig. 7 analogue: desired wheel velocities (Fourier square waves)", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    _save(fig, out_dir, "fig07_wheel_velocities.png", dpi, written)

    def errs(run, study, what):
        qr = run["ref"]["q"]
        out = {}
        for k in keys:
            e = (run["traj"][study][k]["q"] - qr)[:, :2] * 1e3
            out[k] = {"x": np.abs(e[:, 0]), "y": np.abs(e[:, 1]), "path": np.hypot(e[:, 0], e[:, 1])}[what]
        return out

    # Figs. 4, 5, 8 (simulation) and 12, 13, 15 (experiment)
    specs = [("simulation", C, tC, "x", "fig04_circle_x_error.png", "Fig. 4 analogue: |x_c error|, circle, simulation"),
             ("simulation", C, tC, "y", "fig05_circle_y_error.png", "Fig. 5 analogue: |y_c error|, circle, simulation"),
             ("simulation", Lw, tL, "path", "fig08_lawnmower_path_error.png", "Fig. 8 analogue: path error, lawn mower, simulation"),
             ("experiment", C, tC, "x", "fig12_experiment_circle_x_error.png", "Fig. 12 analogue: |x_c error|, circle, experiment"),
             ("experiment", C, tC, "y", "fig13_experiment_circle_y_error.png", "Fig. 13 analogue: |y_c error|, circle, experiment"),
             ("experiment", Lw, tL, "path", "fig15_experiment_lawnmower_path_error.png", "Fig. 15 analogue: path error, lawn mower, experiment")]
    for study, run, t, what, name, title in specs:
        fig, ax = plt.subplots(figsize=(6.4, 3.4))
        lab = {"x": "|x_c error| [mm]", "y": "|y_c error| [mm]", "path": "path error [mm]"}[what]
        _error_plot(ax, t, errs(run, study, what), lab)
        if study == "experiment":
            for a, b in _slip_spans(run["scenarios"][1]):
                ax.axvspan(a, b, color="0.85", zorder=0)
        ax.set_title(title + lit, fontsize=10)
        fig.tight_layout()
        _save(fig, out_dir, name, dpi, written)

    # Fig. 10: experiment payload (seed 0) and slip events, both paths
    fig, axs = plt.subplots(2, 1, figsize=(6.4, 4.6), sharex=False)
    for ax, run, t, pname in ((axs[0], C, tC, "circle run"), (axs[1], Lw, tL, "lawn mower run")):
        tt = np.linspace(0.0, t[-1], 2000)
        ax.plot(tt, _payload_series(run["scenarios"][1], tt), color="k", label="payload (6 kg LRF + 3 kg steps)")
        for i, (a, b) in enumerate(_slip_spans(run["scenarios"][1])):
            ax.axvspan(a, b, color="tab:red", alpha=0.25, label="wheel slip event" if i == 0 else None)
        ax.set_xlabel("time t [s]")
        ax.set_ylabel("payload [kg]")
        ax.set_title(f"Fig. 10 analogue: payload variation, experiment ({pname})", fontsize=10)
        ax.legend(fontsize=7, loc="upper left")
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    _save(fig, out_dir, "fig10_experiment_payload.png", dpi, written)

    # Figs. 11 and 14: tracking (experiment); plus the same for the simulation study
    for study, run, name, title in (
            ("experiment", C, "fig11_experiment_circle_tracking.png", "Fig. 11 analogue: circle tracking, experiment"),
            ("experiment", Lw, "fig14_experiment_lawnmower_tracking.png", "Fig. 14 analogue: lawn mower tracking, experiment"),
            ("simulation", C, "sim_circle_tracking.png", "Circle tracking, simulation"),
            ("simulation", Lw, "sim_lawnmower_tracking.png", "Lawn mower tracking, simulation")):
        fig, ax = plt.subplots(figsize=(5.6, 4.8))
        qr = run["ref"]["q"]
        ax.plot(qr[:, 0], qr[:, 1], "k:", lw=2, label="desired")
        for k in keys:
            q = run["traj"][study][k]["q"]
            ax.plot(q[:, 0], q[:, 1], **STYLE[k])
        _finish_xy(fig, ax, title + lit)
        _save(fig, out_dir, name, dpi, written)

    # seed spread of the experiment analogue
    fig, axs = plt.subplots(1, 2, figsize=(8, 3.4))
    for ax, pname, k in ((axs[0], "circle", "avg_x_err_mm"), (axs[1], "lawnmower", "avg_path_err_mm")):
        M = runs[pname]["metrics"]["experiment"]
        n = len(M["smctd"]["seeds"][k])
        width = 0.8 / len(keys)
        for j, c in enumerate(keys):
            ax.bar(np.arange(n) + (j - (len(keys) - 1) / 2) * width, M[c]["seeds"][k], width,
                   color=STYLE[c]["color"], label=STYLE[c]["label"])
        ax.set_yscale("log")
        ax.set_xlabel("experiment-analogue seed [-]")
        ax.set_ylabel({"avg_x_err_mm": "avg |x_c error| [mm]", "avg_path_err_mm": "avg path error [mm]"}[k])
        ax.set_title(pname + lit, fontsize=10)
        ax.set_xticks(np.arange(n))
        ax.grid(True, alpha=0.3, axis="y")
    axs[0].legend(fontsize=7)
    fig.tight_layout()
    _save(fig, out_dir, "experiment_seeds.png", dpi, written)

    if "smctd_tuned" in C["metrics"]["simulation"]:
        _tuned_figure(runs, cfg, out_dir, written)
    return written


def _tuned_figure(runs, cfg, out_dir, written):
    """Average error, paper settings vs both controllers tuned, per path and study."""
    plt = _plt()
    fig, axs = plt.subplots(1, 2, figsize=(8.4, 3.6))
    ctrl = ("smc", "smc_bound", "smctd", "smc_tuned", "smctd_tuned")
    for ax, study in zip(axs, STUDIES):
        x = np.arange(len(PATHS))
        width = 0.8 / len(ctrl)
        for j, c in enumerate(ctrl):
            vals = [runs[p]["metrics"][study][c]["avg_path_err_mm"] for p in PATHS]
            ax.bar(x + (j - (len(ctrl) - 1) / 2) * width, vals, width, color=STYLE[c]["color"],
                   label=STYLE[c]["label"], hatch="//" if "tuned" in c else None)
        ax.set_yscale("log")
        ax.set_xticks(x)
        ax.set_xticklabels(PATHS)
        ax.set_xlabel("reference path [-]")
        ax.set_ylabel("avg path error [mm]")
        ax.set_title(f"{study}{' (paper-literal)' if cfg.literal else ''}", fontsize=10)
        ax.grid(True, alpha=0.3, axis="y")
    axs[0].legend(fontsize=7)
    fig.suptitle("Paper settings vs both controllers tuned with the same tuner", fontsize=10)
    fig.tight_layout()
    _save(fig, out_dir, "tuned_comparison.png", cfg.dpi, written)


# -------------------------------------------------------------------------------- the study
def _tuned_gains(cfg: Config, paths: dict, log, tune=None) -> tuple[dict, dict]:
    """Tune SMC (lam, G, eps) and SMC-TD (lam, psi, eps) with the same tuner, budget and
    training scenarios (the tuner's 'experiment' distribution), per path. Our evaluation
    scenarios (the seeds of ``_scenarios``) are not among the tuner's draws."""
    if tune is None:
        from tuning import tune  # the gain tuner (tuning/api.py)

    gains, info = {}, {}
    for name, (_, t_final) in paths.items():
        gains[name], info[name] = {}, {}
        for c in ("smc", "smctd"):
            t0 = time.time()
            res = tune(path=name, controller=c, payload="experiment", n_scenarios=cfg.tune_scenarios,
                       steps=cfg.tune_steps, method="adam", seed=cfg.seed, t_final=t_final, out=None,
                       n_heldout=cfg.tune_scenarios, n_test=cfg.tune_scenarios, progress=False,
                       plots=False)
            gains[name][c] = res.gains
            rep = res.report
            info[name][c] = {"wall_s": time.time() - t0, "steps_done": rep["steps_done"],
                             "tuner_test_default_avg_path_err_mm": rep["default"]["avg_path_err_mm"],
                             "tuner_test_tuned_avg_path_err_mm": rep["tuned"]["avg_path_err_mm"]}
            log(f"  tuned {c} on {name} in {info[name][c]['wall_s']:.1f} s "
                f"(tuner's test scenarios: {rep['default']['avg_path_err_mm']:.1f} -> "
                f"{rep['tuned']['avg_path_err_mm']:.1f} mm avg path error)")
    return gains, info


def load_tuned(path: str) -> tuple[dict, dict]:
    """The tuned gains (and tuning info) of an earlier ``--tuned`` run's results.json."""
    import wmr_jax
    from wmr_jax.io import read_json

    d = read_json(path, "results file")
    tg = d.get("tuned_gains") if isinstance(d, dict) else None
    if not isinstance(tg, dict) or any(p not in tg for p in PATHS):
        raise ValueError(f"results file {path!r} has no tuned gains (run with --tuned first)")
    try:
        gains = {p: {c: wmr_jax.gains(**{k: tg[p][c][k] for k in ("lam", "psi", "eps", "w")})
                     for c in ("smc", "smctd")} for p in PATHS}
    except (KeyError, TypeError) as e:
        raise ValueError(f"results file {path!r}: malformed tuned gains ({e})") from None
    return gains, d.get("tuning", {})


def reproduce(cfg: Config, out_dir: str, log=print, tuner=None) -> dict:
    """Run everything, write figures, tables.md and results.json into ``out_dir``.

    ``tuner``: the tuning function for ``cfg.tuned`` (default ``tuning.tune``)."""
    import jax

    if not jax.config.jax_enable_x64:
        log("note: running in float32 (pass --dtype float64 for the reference numbers)")
    t_start = time.time()
    os.makedirs(out_dir, exist_ok=True)
    paths = _paths(cfg)
    extra, tune_info = None, None
    if cfg.tuned_from:
        extra, tune_info = load_tuned(cfg.tuned_from)
        log(f"tuned gains from {cfg.tuned_from}")
    elif cfg.tuned:
        log(f"tuning SMC and SMC-TD with the same tuner and budget ({cfg.tune_steps} Adam steps, "
            f"{cfg.tune_scenarios} training scenarios) ...")
        extra, tune_info = _tuned_gains(cfg, paths, log, tuner)
    runs = {}
    timings = {}
    for name, (path, t_final) in paths.items():
        t0 = time.time()
        runs[name] = run_path(cfg, name, path, t_final, None if extra is None else extra[name])
        timings[f"{name}_s"] = time.time() - t0
        log(f"  {name}: {t_final:g} s horizon, {1 + cfg.n_seeds + len(ABLATIONS) - 1} scenarios, {timings[f'{name}_s']:.1f} s")
    metrics = {p: dict(runs[p]["metrics"], size_m=runs[p]["size_m"]) for p in PATHS}
    results = {
        "settings": {
            "literal": cfg.literal, "quick": cfg.quick, "td_s": cfg.td, "lam": cfg.lam,
            "psi_smctd": cfg.psi, "eps": cfg.eps, "G_smc_same": cfg.psi, "eta_bound": cfg.eta,
            "substeps": cfg.substeps, "nominal_mass_kg": 35.0, "sin_payload_amp_kg": 10.0,
            "sin_payload_period_s": 10.0, "n_seeds": cfg.n_seeds, "div_bound_m": cfg.div_bound,
            "t_final_s": {p: paths[p][1] for p in PATHS},
            "G_bound": {p: {s: runs[p]["G_bound"][s].tolist() for s in STUDIES} for p in PATHS},
        },
        "metrics": metrics,
        "paper": {"table1": PAPER_TABLE1, "table2": PAPER_TABLE2, "ratios": PAPER_RATIOS},
        "ablation": {p: runs[p]["ablation"] for p in PATHS},
    }
    results["check"] = {k: check(metrics, k, n_seeds=cfg.n_seeds) for k in SMC_VARIANTS}
    results["ratios"] = {k: ratios(metrics, k) for k in SMC_VARIANTS}
    if extra is not None:
        from wmr_jax.io import gains_to_dict

        results["tuned_gains"] = {p: {c: gains_to_dict(g) for c, g in extra[p].items()} for p in PATHS}
        results["tuning"] = tune_info
        results["check"]["smc_tuned"] = check(metrics, "smc_tuned", "smctd_tuned", n_seeds=cfg.n_seeds)
        results["ratios"]["smc_tuned"] = ratios(metrics, "smc_tuned", "smctd_tuned")
    t0 = time.time()
    fig_dir = os.path.join(out_dir, "figures")
    os.makedirs(fig_dir, exist_ok=True)
    written = figures(runs, cfg, fig_dir)
    timings["figures_s"] = time.time() - t0
    from wmr_jax.io import atomic_write_bytes, write_json

    atomic_write_bytes(os.path.join(out_dir, "tables.md"), tables_md(results, cfg).encode())
    timings["total_s"] = time.time() - t_start
    results["timing"] = timings
    results["files"] = {"figures": len(written)}
    write_json(os.path.join(out_dir, "results.json"), results)
    return results


def finite_numbers(obj, where="results"):
    """All numbers in a JSON-like object, with their location; for checks and tests."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from finite_numbers(v, f"{where}.{k}")
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            yield from finite_numbers(v, f"{where}[{i}]")
    elif isinstance(obj, (int, float)) and not isinstance(obj, bool):
        yield where, obj
