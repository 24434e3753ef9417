"""The paper's time-delay-control conditions, checked on simulated runs (section III.B-C).

(27)  ||I - M^-1(q) M_hat(q)|| < 1           nominal inertia close enough to the true one
(32)  ||xi(t) - xi(t - t_d)|| <= delta       the time-delay estimate's error is bounded
(36)  psi >= delta + gamma                   the switching gain dominates that error

What is checked, and why it is not only the printed (27):

- Full form. M(q) is the 5x5 inertia of (9) for the true plant at time t (payload
  included), M_hat(q) the nominal one the controller was built with. ||.|| is the spectral
  norm (largest singular value). M(q) = R(phi)^T M(0) R(phi) with a rotation R of the
  (x, y) block, and M_hat rotates with it, so the norm does not depend on q: the values
  along the trajectory cover "for all q".
- Reduced form. Our SMC-TD never inverts M_hat: it allocates through
  G = S (S^T M_hat S)^-1 = S H_hat^-1 (``alloc='weighted'``), or through the wheel rows
  only, G = B / Iw_hat (``alloc='literal'``). The time-delay recursion that (27) is about
  then lives in wheel space: the wheel-acceleration error after one step is multiplied by
  I - H^-1 H_hat, with H = S^T M S of the true plant (wheel contact radii included).
  That is the condition that decides whether the estimate converges, so it is reported
  next to the printed one. I - H^-1 H_hat has real eigenvalues 1 - lambda_i(H^-1 H_hat);
  its spectral radius is < 1 exactly when 0 < H_hat < 2 H, while its spectral norm
  (basis dependent, >= the radius) is the literal reading of (27). Both are reported;
  ``holds`` uses the spectral norm, as printed. (27) cannot fail by under-estimating the
  inertia (the norm tends to 1 from below as M_hat -> 0): it fails when M_hat > 2 M.
- delta. xi is formed exactly as the controller forms it, from the trajectory:
      xi_k = (qd_k - qd_{k-1}) / t_d - G(q_k) tau_{k-1},        k = 1 .. N
  (the mean acceleration over the last hold interval minus the nominal input's share;
  the controller applies tau_k = tau_{k-1} + alloc(a*_k - qdd_est_k), which is the
  least-squares solution of G tau_k + xi_k = a*_k). The error of the estimate used over
  [t_k, t_k+1) is xi_{k+1} - xi_k; delta_i is its largest magnitude per coordinate.
  Velocities are the true (noise-free) ones; sensor noise of std sigma on qd adds up to
  about 2 sigma / t_d. Samples after a run diverged are excluded.
- (36) is checked per coordinate, psi_i >= delta_i + gamma (psi at the acceleration level,
  like xi). With two torques for five coordinates, a* cannot be met exactly in all five
  rows, so (36) is the paper's sufficient condition, not a proof of convergence here.
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

import wmr_jax
from wmr_jax import payload as _payload
from wmr_jax import scenario as _scenario
from wmr_jax.controllers.allocation import input_map
from wmr_jax.disturbances import contact_at
from wmr_jax.dynamics import mass_matrix, reduced_inertia

from . import scenarios as _dist

COORDS = ("x_c", "y_c", "phi", "theta_r", "theta_l")
NOMINAL_MASS = 35.0


def nominal_params(mass: float | None = None) -> wmr_jax.RobotParams:
    """The controller's model: Drishti, with the chassis scaled to ``mass`` kg.

    Scaling keeps the COM and the radius of gyration (I_com ~ m), so K = m (d - x_G) and
    I scale with m and m I - K^2 stays positive; the wheel/rotor inertia Iw is unchanged.
    """
    base = wmr_jax.RobotParams.drishti()
    if mass is None:
        return base
    if isinstance(mass, bool) or not isinstance(mass, (int, float)) or not math.isfinite(mass) or mass <= 0:
        raise ValueError(f"nominal mass must be a positive number of kg, got {mass!r}")
    s = float(mass) / NOMINAL_MASS
    return base.replace(m=base.m * s, K=base.K * s, I=base.I * s)


# ------------------------------------------------------------------------------ (27)
def _norm_and_radius(X):
    """Spectral norm and spectral radius of a stack of square matrices (numpy)."""
    X = np.asarray(X, dtype=float)
    norm = np.linalg.norm(X, ord=2, axis=(-2, -1))
    rad = np.max(np.abs(np.linalg.eigvals(X)), axis=-1)
    return norm, rad


def _h_hat(nominal, alloc: str):
    if alloc == "literal":
        z = jnp.zeros_like(nominal.Iw)
        return jnp.array([[nominal.Iw, z], [z, nominal.Iw]])
    h11, h12, h22 = reduced_inertia(nominal)
    return jnp.array([[h11, h12], [h12, h22]])


@jax.jit
def _cond27_full_mats(plant, nominal, pl, t, q):
    """I - M^-1 M_hat along one trajectory: (T, 5, 5)."""
    def one(tk, qk):
        p = _payload.apply(plant, pl, tk)
        M, Mh = mass_matrix(p, qk), mass_matrix(nominal, qk)
        return jnp.eye(5, dtype=M.dtype) - jnp.linalg.solve(M, Mh)
    return jax.vmap(one)(t, q)


@jax.jit
def _cond27_reduced_run(plant, sc, t, Hh):
    """I - H^-1 H_hat along one trajectory: (T, 2, 2), H with the contact radii at t."""
    def one(tk):
        p = _payload.apply(plant, sc.payload, tk)
        c = contact_at(plant.r, sc.slip, sc.skid, tk)
        h11, h12, h22 = reduced_inertia(p, c.a_r, c.a_l)
        H = jnp.array([[h11, h12], [h12, h22]])
        return jnp.eye(2, dtype=H.dtype) - jnp.linalg.solve(H, Hh)
    return jax.vmap(one)(t)


def _cond27_reduced_mats(plant, nominal, sc, t, alloc):
    return _cond27_reduced_run(plant, sc, t, _h_hat(nominal, alloc))


def cond27(plant, nominal, sc, t, q, alloc: str = "weighted") -> dict:
    """Condition (27) along one trajectory (unbatched): per-sample norms and radii."""
    fn, fr = _norm_and_radius(_cond27_full_mats(plant, nominal, sc.payload, t, q))
    rn, rr = _norm_and_radius(_cond27_reduced_mats(plant, nominal, sc, t, alloc))
    return {"full_norm": fn, "full_radius": fr, "reduced_norm": rn, "reduced_radius": rr}


# ------------------------------------------------------------------------------ (32)
def xi_series(nominal, q, qd, tau, td: float, alloc: str = "weighted"):
    """xi_k = (qd_k - qd_{k-1}) / td - G(q_k) tau_{k-1}, k = 1..N, as the controller forms
    it (see the module docstring). q, qd: (N+1, 5); tau: (N, 2). Returns (N, 5)."""
    q, qd, tau = (jnp.asarray(a) for a in (q, qd, tau))
    qdd_est = (qd[1:] - qd[:-1]) / td
    if alloc == "literal":
        z = jnp.zeros((tau.shape[0], 3), tau.dtype)
        g_tau = jnp.concatenate([z, tau / nominal.Iw], axis=1)
    else:
        g1, g2 = jax.vmap(lambda phi: input_map(nominal, phi))(q[1:, 2])
        g_tau = g1 * tau[:, :1] + g2 * tau[:, 1:]
    return qdd_est - g_tau


def tde_error(xi, t, t_fail, skip: float = 0.0):
    """|xi_{k+1} - xi_k| per coordinate, (N-1, 5), and a mask of the samples that count:
    both xi's from before the run diverged and the estimate used after ``skip`` seconds."""
    xi = np.asarray(xi, dtype=float)
    t = np.asarray(t, dtype=float)
    err = np.abs(xi[1:] - xi[:-1])
    # err[j] is the error of the estimate xi_{j+1} used over [t_{j+1}, t_{j+2})
    t_used, t_end = t[1:-1], t[2:]
    mask = (t_end <= float(t_fail)) & (t_used >= skip - 1e-9)
    return err, mask


# ------------------------------------------------------------------------------ batch
def _concat_batch(a, b):
    return jax.tree_util.tree_map(lambda x, y: jnp.concatenate([x, y]), a, b)


def _one(tree, i):
    return jax.tree_util.tree_map(lambda x: x[i], tree)


def build_batch(payload: str, n: int, seed: int, t_final: float, dist=None):
    """Scenario 0 is the ``payload`` preset (the default problem); scenarios 1..n-1 are
    draws from the shared scenario distribution (tuning.scenarios), whose base follows
    the preset ('paper' keeps the |sin| profile). Returns (params, scenario, table)."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"number of scenarios must be an integer >= 1, got {n!r}")
    sc0 = _scenario.preset(payload, seed=seed, t_final=t_final)
    p0 = wmr_jax.RobotParams.drishti()
    params = jax.tree_util.tree_map(lambda x: jnp.reshape(x, (1,)), p0)
    scen = jax.tree_util.tree_map(lambda x: x[None], sc0)
    table = {"source": [f"preset:{payload}"]}
    if n > 1:
        if dist is None:
            dist = _dist.Distribution(base="paper" if payload == "paper" else "none",
                                      t_final=t_final)
        s = _dist.sample(dist, jax.random.PRNGKey(seed), n - 1)
        # stacking needs matching leaves: the preset may carry sensing/limits the draws lack
        params = _concat_batch(params, s.params)
        scen = _concat_batch(scen, s.scenario)
        table["source"] += ["distribution"] * (n - 1)
        for k, v in s.table.items():
            table[k] = [None] + [float(x) for x in v]
    return params, scen, table


def check(path: str = "circle", gains=None, *, payload: str = "paper", n_scenarios: int = 8,
          gamma: float = 0.0, nominal_mass: float | None = None, seed: int = 0,
          td: float = 0.1, t_final: float | None = None, controller: str = "smctd",
          sat: str = "hard", alloc: str = "weighted", substeps: int = 10, skip: float = 0.0,
          dist=None, keep_runs: bool = False) -> dict:
    """Simulate a batch and check (27), (32), (36). Returns a JSON-able report
    (``keep_runs`` adds the raw per-sample series under the key '_runs', not JSON-able)."""
    # for 'tdc' the switching gain is zero, so (36) can only hold with delta = gamma = 0
    if controller not in ("smctd", "tdc"):
        raise ValueError(f"check-tdc applies to the time-delay controllers 'smctd' and 'tdc', "
                         f"got {controller!r}")
    if alloc not in ("weighted", "literal"):
        raise ValueError(f"unknown allocation {alloc!r}; choose from ['literal', 'weighted']")
    try:
        gamma = float(gamma)
    except (TypeError, ValueError):
        raise ValueError(f"gamma must be a number, got {gamma!r}") from None
    if not math.isfinite(gamma) or gamma < 0:
        raise ValueError(f"gamma must be a non-negative finite number, got {gamma!r}")
    if not math.isfinite(float(skip)) or skip < 0:
        raise ValueError(f"skip must be a non-negative number of seconds, got {skip!r}")
    pth = wmr_jax.paths.get(path) if isinstance(path, str) else path
    t_final = pth.t_final if t_final is None else float(t_final)
    if not (math.isfinite(td) and td > 0):
        raise ValueError(f"td must be a positive finite number, got {td!r}")
    if not (math.isfinite(t_final) and t_final >= td):
        raise ValueError(f"t_final ({t_final}) must be at least td ({td})")
    g = wmr_jax.gains() if gains is None else wmr_jax.controllers.validate_gains(gains)
    if g.psi.ndim != 1:
        raise ValueError(f"check-tdc takes one set of gains of shape (5,), got {g.psi.shape}")
    nominal = nominal_params(nominal_mass)
    params, scen, table = build_batch(payload, n_scenarios, seed, t_final, dist)
    res = wmr_jax.simulate(pth, controller, g, scen, params=params, nominal=nominal, td=td,
                           t_final=t_final, substeps=substeps, sat=sat, alloc=alloc, save=True)
    psi = np.zeros(5) if controller == "tdc" else np.asarray(g.psi, dtype=float)
    need = psi - gamma  # (36): delta_i must not exceed psi_i - gamma

    t = np.asarray(res.t)
    t = t.reshape(-1, t.shape[-1])[0]  # the time grid (batched outputs repeat it)
    qref = np.asarray(res.ref.q).reshape(-1, t.shape[0], 5)[0]
    rows, runs = [], []
    worst_full, worst_red, worst_red_rad, worst_full_rad = -np.inf, -np.inf, -np.inf, -np.inf
    delta_all = np.full(5, np.nan)
    for i in range(n_scenarios):
        p_i, sc_i = _one(params, i), _one(scen, i)
        q_i, qd_i, tau_i = res.q[i], res.qdot[i], res.tau[i]
        t_fail = float(res.t_fail[i])
        alive = t <= t_fail
        c27 = cond27(p_i, nominal, sc_i, jnp.asarray(t, q_i.dtype), q_i, alloc)
        c27 = {k: v[alive] for k, v in c27.items()}
        xi = xi_series(nominal, q_i, qd_i, tau_i, td, alloc)
        err, mask = tde_error(xi, t, t_fail, skip)
        delta = err[mask].max(axis=0) if mask.any() else np.full(5, np.nan)
        status = int(res.status[i])
        f27, fr27, r27, rr27 = (float(c27[k].max()) for k in
                                ("full_norm", "full_radius", "reduced_norm", "reduced_radius"))
        worst_full, worst_red, worst_red_rad = max(worst_full, f27), max(worst_red, r27), max(worst_red_rad, rr27)
        worst_full_rad = max(worst_full_rad, fr27)
        # samples from before a divergence count too: they are what the estimate saw
        delta_all = np.fmax(delta_all, delta)
        ok36 = [bool(delta[j] <= need[j]) for j in range(5)]
        row = {
            "index": i,
            "source": table["source"][i],
            "status": wmr_jax.STATUS_NAMES[status],
            "t_fail": t_fail if math.isfinite(t_fail) else None,
            "avg_path_err_mm": float(res.metrics["avg_path_err_mm"][i]),
            "max_path_err_mm": float(res.metrics["max_path_err_mm"][i]),
            "cond27_full_norm": f27,
            "cond27_full_radius": fr27,
            "cond27_reduced_norm": r27,
            "cond27_reduced_radius": rr27,
            "holds_27_full": f27 < 1.0,
            "holds_27_reduced": r27 < 1.0,
            "delta": [float(x) for x in delta],
            "holds_36": ok36,
            "holds_all": status == wmr_jax.OK and f27 < 1.0 and r27 < 1.0 and all(ok36),
            "drawn": {k: v[i] for k, v in table.items() if k != "source" and v[i] is not None},
        }
        rows.append(row)
        if keep_runs:
            runs.append({"t": t, "c27": c27, "err": err, "mask": mask,
                         "q": np.asarray(q_i), "ref": qref})

    fail27 = [r["index"] for r in rows if not (r["holds_27_full"] and r["holds_27_reduced"])]
    fail36 = [r["index"] for r in rows if not all(r["holds_36"])]
    diverged = [r["index"] for r in rows if r["status"] != "ok"]
    worst_delta_scen = [None if np.isnan(delta_all[j]) else
                        max(rows, key=lambda r: np.nan_to_num(r["delta"][j], nan=-1.0))["index"]
                        for j in range(5)]
    report = {
        "path": pth.name, "controller": controller, "alloc": alloc, "sat": sat,
        "payload": payload, "scenarios": n_scenarios, "seed": seed, "td": td,
        "t_final": t_final, "skip_s": skip, "gamma": gamma,
        "nominal_mass_kg": float(nominal.m),
        "gains": {k: np.asarray(getattr(g, k), dtype=float).tolist() for k in g._fields},
        "coords": list(COORDS),
        "condition_27": {
            "full_5x5": {"worst_norm": worst_full, "worst_spectral_radius": worst_full_rad,
                         "holds": worst_full < 1.0,
                         "what": "max over scenarios and samples of ||I - M^-1(q) M_hat(q)||_2, "
                                 "true M with payload at t"},
            "reduced_2x2": {"worst_norm": worst_red, "worst_spectral_radius": worst_red_rad,
                            "holds": worst_red < 1.0,
                            "what": "||I - H^-1 H_hat||_2, H = S^T M S (true, contact radii), "
                                    "H_hat the allocation's nominal reduced inertia"},
        },
        "delta": {"per_coordinate": delta_all.tolist(), "worst_scenario": worst_delta_scen,
                  "what": "max_k |xi_{k+1} - xi_k| per coordinate over all scenarios (samples "
                          "before a divergence), "
                          "xi_k = (qd_k - qd_{k-1})/td - G(q_k) tau_{k-1}"},
        "condition_36": {
            "psi": psi.tolist(),
            "margin": (need - delta_all).tolist(),
            "holds_per_coordinate": [bool(delta_all[j] <= need[j]) for j in range(5)],
            "holds": bool(np.all(delta_all <= need)),
        },
        "failing": {"condition_27": fail27, "condition_36": fail36, "diverged": diverged},
        "holds": not (fail27 or fail36 or diverged),
        "per_scenario": rows,
    }
    if keep_runs:
        report["_runs"] = runs
    return report


# ------------------------------------------------------------------------------ output
def summary_lines(rep: dict) -> list[str]:
    c27, c36, d = rep["condition_27"], rep["condition_36"], rep["delta"]
    yes = lambda b: "holds" if b else "FAILS"
    lines = [
        f"check-tdc: {rep['controller']} ({rep['alloc']}) on {rep['path']}, payload "
        f"{rep['payload']}, {rep['scenarios']} scenario(s), td {rep['td']} s, "
        f"{rep['t_final']:g} s, nominal {rep['nominal_mass_kg']:g} kg, gamma {rep['gamma']:g}",
        f"(27) full 5x5   max ||I - M^-1 M_hat||  = {c27['full_5x5']['worst_norm']:.4f}  "
        f"(spectral radius {c27['full_5x5']['worst_spectral_radius']:.4f})  "
        f"{yes(c27['full_5x5']['holds'])}",
        f"(27) reduced    max ||I - H^-1 H_hat||  = {c27['reduced_2x2']['worst_norm']:.4f}  "
        f"(spectral radius {c27['reduced_2x2']['worst_spectral_radius']:.4f})  "
        f"{yes(c27['reduced_2x2']['holds'])}",
        f"{'':14s}" + "".join(f" {c:>9s}" for c in rep["coords"]),
        f"{'delta (32)':14s}" + "".join(f" {x:9.4g}" for x in d["per_coordinate"]),
        f"{'psi':14s}" + "".join(f" {x:9.4g}" for x in c36["psi"]),
        f"{'margin (36)':14s}" + "".join(f" {x:9.4g}" for x in c36["margin"]),
        f"(36) psi >= delta + gamma: {yes(c36['holds'])}"
        + ("" if c36["holds"] else "  (fails for " + ", ".join(
            c for c, ok in zip(rep["coords"], c36["holds_per_coordinate"]) if not ok) + ")"),
    ]
    for r in rep["per_scenario"]:
        if r["status"] != "ok":
            lines.append(f"scenario {r['index']} diverged ({r['status']}) at t = {r['t_fail']:g} s")
    f = rep["failing"]
    for name, key in (("failing (27)", "condition_27"), ("failing (36)", "condition_36"),
                      ("that diverged", "diverged")):
        if f[key]:
            lines.append(f"scenarios {name}: {f[key]}")
    lines.append("all conditions hold" if rep["holds"] else "some conditions FAIL")
    return lines


def plot(rep: dict):
    """Figure: (27) over time, the TDE error per coordinate over time for the worst
    scenario, and delta against psi - gamma per coordinate. Needs ``keep_runs``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = rep["_runs"]
    fig, ax = plt.subplots(1, 3, figsize=(16, 4.5))
    for i, r in enumerate(runs):
        lab = (lambda s: s if i == 0 else None)
        t = r["t"][: r["c27"]["full_norm"].shape[0]]
        ax[0].plot(t, r["c27"]["full_norm"], color="C0", alpha=0.6, label=lab("full ||I - M^-1 M_hat||"))
        ax[0].plot(t, r["c27"]["reduced_norm"], color="C1", alpha=0.6, label=lab("reduced ||I - H^-1 H_hat||"))
    ax[0].axhline(1.0, color="k", ls="--", lw=1, label="bound (27)")
    ax[0].set_xlabel("time [s]")
    ax[0].set_ylabel("norm [-]")
    ax[0].set_title("condition (27), all scenarios")
    ax[0].legend(fontsize=8)
    need = np.asarray(rep["condition_36"]["psi"]) - rep["gamma"]
    worst = rep["delta"]["worst_scenario"]
    for j, c in enumerate(rep["coords"]):
        if worst[j] is None:
            continue
        r = runs[worst[j]]
        t = r["t"][1:-1]
        e = np.where(r["mask"], r["err"][:, j], np.nan)
        ax[1].semilogy(t, np.maximum(e, 1e-9), color=f"C{j}", lw=0.8, label=f"{c} (scen. {worst[j]})")
        ax[1].axhline(max(need[j], 1e-9), color=f"C{j}", ls=":", lw=1)
    ax[1].set_xlabel("time [s]")
    ax[1].set_ylabel("|xi(t) - xi(t - td)| [m/s^2, rad/s^2]")
    ax[1].set_title("TDE error (32); dotted: psi - gamma")
    ax[1].legend(fontsize=8)
    x = np.arange(5)
    ax[2].bar(x - 0.2, rep["delta"]["per_coordinate"], 0.4, label="delta (worst)")
    ax[2].bar(x + 0.2, need, 0.4, label="psi - gamma")
    ax[2].set_xticks(x, rep["coords"])
    ax[2].set_yscale("log")
    ax[2].set_ylabel("[m/s^2, rad/s^2]")
    ax[2].set_title("(36): need delta <= psi - gamma")
    ax[2].legend(fontsize=8)
    fig.suptitle(f"check-tdc: {rep['controller']} on {rep['path']}, payload {rep['payload']}, "
                 f"nominal {rep['nominal_mass_kg']:g} kg — {'holds' if rep['holds'] else 'FAILS'}")
    fig.tight_layout()
    return fig
