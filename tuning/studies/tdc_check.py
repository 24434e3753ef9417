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

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

import wmr_jax
from wmr_jax._util import check_number
from wmr_jax.controllers.allocation import input_map
from wmr_jax.model import distributions as _dists
from wmr_jax.model import payload as _payload
from wmr_jax.model import scenario as _scenario
from wmr_jax.model.disturbances import contact_at
from wmr_jax.model.dynamics import mass_matrix, reduced_inertia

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
    check_number("nominal mass", mass, positive=True, noun="number of kg")
    s = float(mass) / NOMINAL_MASS
    return base._replace(m=base.m * s, K=base.K * s, I=base.I * s)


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
@dataclasses.dataclass(frozen=True)
class CheckBatch:
    """The scenarios checked: scenario 0 is the ``payload`` preset (the default problem);
    scenarios 1..n-1 are draws from ``dist`` (default: the shared distribution whose base
    follows the preset, 'paper' keeping the |sin| profile)."""

    payload: str = "paper"
    n: int = 8
    seed: int = 0
    dist: object = None  # a wmr_jax.Distribution or None
    robot: object = None  # the true robot (a RobotParams; None: Drishti)

    def __post_init__(self):
        if isinstance(self.n, bool) or not isinstance(self.n, (int, np.integer)) or self.n < 1:
            raise ValueError(f"number of scenarios must be an integer >= 1, got {self.n!r}")
        _scenario.preset(self.payload)  # names an unknown preset

    def build(self, t_final: float):
        """(Batch, table) with a leading axis of n."""
        sc0 = _scenario.preset(self.payload, seed=self.seed, t_final=t_final)
        p0 = self.robot or wmr_jax.RobotParams.drishti()
        batch = wmr_jax.Batch(
            jax.tree_util.tree_map(lambda x: jnp.reshape(x, (1,)), p0),
            jax.tree_util.tree_map(lambda x: x[None], sc0),
        )
        table = {"source": [f"preset:{self.payload}"]}
        if self.n > 1:
            dist = self.dist or _dists.Distribution(
                base="paper" if self.payload == "paper" else "none", t_final=t_final
            )
            drawn, tab = _dists.sample(dist, jax.random.PRNGKey(self.seed), self.n - 1, p0)
            batch = jax.tree_util.tree_map(lambda x, y: jnp.concatenate([x, y]), batch, drawn)
            table["source"] += ["distribution"] * (self.n - 1)
            for k, v in tab.items():
                table[k] = [None] + [float(x) for x in np.asarray(v)]
        return batch, table


def _check_args(problem, gains, gamma, skip):
    if problem.spec.controller_name not in ("smctd", "tdc"):
        raise ValueError(
            "check-tdc applies to the time-delay controllers 'smctd' and 'tdc', "
            f"got {problem.spec.controller_name!r}"
        )
    check_number("gamma", gamma, noun="finite number")
    check_number("skip", skip, noun="number of seconds")
    g = wmr_jax.gains() if gains is None else wmr_jax.controllers.validate_gains(gains)
    if g.psi.ndim != 1:
        raise ValueError(f"check-tdc takes one set of gains of shape (5,), got {g.psi.shape}")
    return g


@jax.jit
def _runs(problem, gains, batch):
    return wmr_jax.simulate_batch(problem, gains, batch)


def _scenario_row(i, res, batch, table, problem, t, need, skip):
    """The per-scenario part of the report and its raw series."""
    nominal, alloc, td = problem.nominal, problem.spec.alloc, problem.spec.td
    sc_i = jax.tree_util.tree_map(lambda x: x[i], batch.scenario)
    p_i = jax.tree_util.tree_map(lambda x: x[i], batch.params)
    q_i, qd_i, tau_i = res.q[i], res.qdot[i], res.tau[i]
    t_fail = float(res.t_fail[i])
    alive = t <= t_fail
    c27 = cond27(p_i, nominal, sc_i, jnp.asarray(t, q_i.dtype), q_i, alloc)
    c27 = {k: v[alive] for k, v in c27.items()}
    err, mask = tde_error(xi_series(nominal, q_i, qd_i, tau_i, td, alloc), t, t_fail, skip)
    delta = err[mask].max(axis=0) if mask.any() else np.full(5, np.nan)
    status = int(res.status[i])
    worst = {k: float(c27[k].max()) for k in c27}
    ok36 = [bool(delta[j] <= need[j]) for j in range(5)]
    row = {
        "index": i,
        "source": table["source"][i],
        "status": wmr_jax.STATUS_NAMES[status],
        "t_fail": t_fail if math.isfinite(t_fail) else None,
        "avg_path_err_mm": float(res.metrics["avg_path_err_mm"][i]),
        "max_path_err_mm": float(res.metrics["max_path_err_mm"][i]),
        **{f"cond27_{k}": v for k, v in worst.items()},
        "holds_27_full": worst["full_norm"] < 1.0,
        "holds_27_reduced": worst["reduced_norm"] < 1.0,
        "delta": [float(x) for x in delta],
        "holds_36": ok36,
        "holds_all": status == wmr_jax.OK
        and worst["full_norm"] < 1.0
        and worst["reduced_norm"] < 1.0
        and all(ok36),
        "drawn": {k: v[i] for k, v in table.items() if k != "source" and v[i] is not None},
    }
    run = {
        "t": t,
        "c27": c27,
        "err": err,
        "mask": mask,
        "q": np.asarray(q_i),
        "ref": np.asarray(problem.ref.q),
    }
    return row, run


def check(
    problem: wmr_jax.Problem | None = None,
    gains=None,
    batch: CheckBatch | None = None,
    *,
    gamma: float = 0.0,
    skip: float = 0.0,
    keep_runs: bool = False,
) -> dict:
    """Simulate a batch and check (27), (32), (36). Returns a JSON-able report
    (``keep_runs`` adds the raw per-sample series under the key '_runs', not JSON-able).

    problem  default: SMC-TD on the circle, hard sat; its ``nominal`` is the controller's
             model (``nominal_params(mass)`` scales Drishti's chassis)."""
    problem = wmr_jax.Problem.build(sat="hard") if problem is None else problem
    batch = CheckBatch() if batch is None else batch
    g = _check_args(problem, gains, gamma, skip)
    scen_batch, table = batch.build(problem.t_final)
    res = _runs(problem.with_spec(save=True), g, scen_batch)
    # for 'tdc' the switching gain is zero, so (36) can only hold with delta = gamma = 0
    psi = np.zeros(5) if problem.spec.controller_name == "tdc" else np.asarray(g.psi, dtype=float)
    need = psi - gamma  # (36): delta_i must not exceed psi_i - gamma
    t = np.asarray(problem.ref.t)
    rows, runs = zip(
        *[_scenario_row(i, res, scen_batch, table, problem, t, need, skip) for i in range(batch.n)],
        strict=True,
    )
    report = _report(problem, g, batch, list(rows), psi, need, gamma, skip)
    if keep_runs:
        report["_runs"] = list(runs)
    return report


def _report(problem, g, batch, rows, psi, need, gamma, skip) -> dict:
    delta_all, delta = _delta(rows)
    fail27 = [r["index"] for r in rows if not (r["holds_27_full"] and r["holds_27_reduced"])]
    fail36 = [r["index"] for r in rows if not all(r["holds_36"])]
    diverged = [r["index"] for r in rows if r["status"] != "ok"]
    spec = problem.spec
    return {
        "path": problem.path_name,
        "controller": spec.controller_name,
        "alloc": spec.alloc,
        "sat": spec.sat,
        "payload": batch.payload,
        "scenarios": batch.n,
        "seed": batch.seed,
        "td": spec.td,
        "t_final": problem.t_final,
        "skip_s": skip,
        "gamma": gamma,
        "nominal_mass_kg": float(problem.nominal.m),
        "gains": {k: np.asarray(getattr(g, k), dtype=float).tolist() for k in g._fields},
        "coords": list(COORDS),
        "condition_27": _condition_27(rows),
        "delta": delta,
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


def _condition_27(rows) -> dict:
    """(27) in the printed 5x5 form and the reduced 2x2 form: the worst over the rows."""
    worst = {
        k: max(r[f"cond27_{k}"] for r in rows)
        for k in ("full_norm", "full_radius", "reduced_norm", "reduced_radius")
    }
    return {
        "full_5x5": {
            "worst_norm": worst["full_norm"],
            "worst_spectral_radius": worst["full_radius"],
            "holds": worst["full_norm"] < 1.0,
            "what": "max over scenarios and samples of ||I - M^-1(q) M_hat(q)||_2, "
            "true M with payload at t",
        },
        "reduced_2x2": {
            "worst_norm": worst["reduced_norm"],
            "worst_spectral_radius": worst["reduced_radius"],
            "holds": worst["reduced_norm"] < 1.0,
            "what": "||I - H^-1 H_hat||_2, H = S^T M S (true, contact radii), "
            "H_hat the allocation's nominal reduced inertia",
        },
    }


def _delta(rows):
    """(the TDE error delta (32) per coordinate, worst over the rows; its report entry)."""
    # samples from before a divergence count too: they are what the estimate saw
    delta_all = np.full(5, np.nan)
    for r in rows:
        delta_all = np.fmax(delta_all, np.asarray(r["delta"]))
    worst_delta_scen = [
        None
        if np.isnan(delta_all[j])
        else max(rows, key=lambda r: np.nan_to_num(r["delta"][j], nan=-1.0))["index"]
        for j in range(5)
    ]
    return delta_all, {
        "per_coordinate": delta_all.tolist(),
        "worst_scenario": worst_delta_scen,
        "what": "max_k |xi_{k+1} - xi_k| per coordinate over all scenarios (samples "
        "before a divergence), xi_k = (qd_k - qd_{k-1})/td - G(q_k) tau_{k-1}",
    }
