NAME = "01_differentiating_the_tracking_cost.ipynb"
CELLS = [
    """md:# Differentiating the tracking cost

The closed loop of `wmr_jax` (plant, SMC-TD controller, zero-order hold, RK4) is a pure JAX
function, so `jax.grad` gives the exact derivative of a tracking cost with respect to the
controller gains Λ, ψ, ε and to plant parameters such as the payload mass and its position.
This notebook simulates the paper's circle, defines a cost, differentiates it, checks the
gradient against finite differences, and shows what smooth versus hard saturation does to it.""",
    """# Parameters: WMR_NOTEBOOK_QUICK=1 (set by the tests) selects short horizons.
import os
QUICK = os.environ.get("WMR_NOTEBOOK_QUICK") == "1"
T_FINAL = 5.0 if QUICK else 25.0      # s
N_SWEEP = 5 if QUICK else 41          # points in the saturation sweep""",
    """import functools
import jax
jax.config.update("jax_enable_x64", True)   # float64 for the finite-difference comparison
import jax.numpy as jnp
import numpy as np
import matplotlib.pyplot as plt
import wmr_jax as W
from wmr_jax.model import payload, scenario""",
    """md:## One run on the circle

The section IV setting: Λ = 2 on all coordinates, t_d = 0.1 s, 35 kg nominal mass and the
|sin| payload variation. `simulate` samples the constraint-consistent circle and returns
the trajectory with the Tables I/II metrics.""",
    """res = W.simulate("circle", "smctd", W.gains(), scenario.paper(), t_final=T_FINAL)
e = np.asarray(res.q - res.ref.q)[:, :2] * 1e3
fig, ax = plt.subplots(1, 2, figsize=(11, 4))
ax[0].plot(res.ref.q[:, 0], res.ref.q[:, 1], "k--", label="reference")
ax[0].plot(res.q[:, 0], res.q[:, 1], label="SMC-TD")
ax[0].set(xlabel="x [m]", ylabel="y [m]", aspect="equal"); ax[0].legend()
ax[1].plot(res.t, np.hypot(e[:, 0], e[:, 1]))
ax[1].set(xlabel="time [s]", ylabel="path error [mm]")
print({k: round(float(v), 3) for k, v in res.metrics.items() if k.endswith("_mm")})""",
    """md:## A differentiable cost

`Problem.build` fixes everything about a closed loop that is neither tuned nor sampled: the
reference sampled on the control grid, the controller and its options (smooth saturation,
t_d = 0.1 s, 10 RK4 substeps), the nominal model and the initial state. `simulate_batch` is
the batched closed loop that the tuners and studies use: it runs one set of gains over a
`Batch` of true plants and scenarios, and it can be traced (jit, vmap and differentiate it).
We use a batch of one scenario and make the mean path error (mm) a function of the three
gain vectors. The smooth saturation (tanh) keeps the cost differentiable everywhere.""",
    """p = W.RobotParams.drishti()     # the true plant (here equal to the controller's model)
sc = scenario.paper()
batch_of_one = lambda tree: jax.tree_util.tree_map(lambda x: x[None], tree)
# for_batch compiles only the effects this scenario has (no sensor noise, no actuator model)
problem = W.Problem.build("circle", "smctd", t_final=T_FINAL, sat="smooth").for_batch(
    W.Batch(batch_of_one(p), batch_of_one(sc)))

def cost(lam, psi, eps, sc=sc, problem=problem):
    g = W.gains()._replace(lam=lam, psi=psi, eps=eps)
    out = W.simulate_batch(problem, g, W.Batch(batch_of_one(p), batch_of_one(sc)))
    return out.metrics["avg_path_err_mm"][0]

x0 = (jnp.full(5, 2.0), jnp.full(5, 0.5), jnp.full(5, 0.5))
value_and_grad = jax.jit(jax.value_and_grad(cost, argnums=(0, 1, 2)))
J0, (g_lam, g_psi, g_eps) = value_and_grad(*x0)
print(f"cost {float(J0):.4f} mm")
print("dJ/dLambda", np.round(np.asarray(g_lam), 5))
print("dJ/dpsi   ", np.round(np.asarray(g_psi), 5))
print("dJ/deps   ", np.round(np.asarray(g_eps), 5))""",
    """md:## Check against central finite differences""",
    """f = lambda *x: value_and_grad(*x)[0]   # reuses the compiled function (no recompilation)
rows = []
for a, name in enumerate(["lam", "psi", "eps"]):
    for i in range(5):
        h = 1e-4   # central differences: truncation O(h^2), round-off O(1e-16 / h)
        xp = list(x0); xm = list(x0)
        xp[a] = x0[a].at[i].add(h); xm[a] = x0[a].at[i].add(-h)
        fd = float((f(*xp) - f(*xm)) / (2 * h))
        ad = float((g_lam, g_psi, g_eps)[a][i])
        rows.append((name, i, ad, fd, abs(ad - fd) / max(abs(fd), 1e-12)))
print(f"{'gain':5s}{'coord':>6s}{'autodiff':>14s}{'finite diff':>14s}{'rel err':>10s}")
for r in rows:
    print(f"{r[0]:5s}{r[1]:6d}{r[2]:14.6e}{r[3]:14.6e}{r[4]:10.1e}")
worst = max(r[4] for r in rows if abs(r[3]) > 1e-6)
print("worst relative error:", worst)
assert worst < 1e-4""",
    """md:## Sensitivity to the plant: payload mass and COM offset

The payload is a pytree too: a point mass carried at (p_x, p_y) on the deck. Here a 6 kg
load (the paper's laser range finder) sits 0.15 m ahead of the axle, and we differentiate
the cost with respect to its mass and its position.""",
    """def cost_payload(mass, px):
    pl = payload.items([mass], [px], [0.0], [0.0], [jnp.inf])
    return cost(*x0, sc=sc._replace(payload=pl))

vg_payload = jax.jit(jax.value_and_grad(cost_payload, argnums=(0, 1)))
gm, gpx = vg_payload(6.0, 0.15)[1]
fcp = lambda mass, px: vg_payload(mass, px)[0]
fd_m = (fcp(6.0 + 1e-5, 0.15) - fcp(6.0 - 1e-5, 0.15)) / 2e-5
fd_px = (fcp(6.0, 0.15 + 1e-6) - fcp(6.0, 0.15 - 1e-6)) / 2e-6
print(f"dJ/dmass = {float(gm):.6e} mm/kg   (finite difference {float(fd_m):.6e})")
print(f"dJ/dpx   = {float(gpx):.6e} mm/m    (finite difference {float(fd_px):.6e})")""",
    """fig, ax = plt.subplots(1, 2, figsize=(11, 3.8))
coords = ["x", "y", "phi", "theta_r", "theta_l"]
w = 0.27
for k, (gv, lab) in enumerate([(g_lam, "Lambda"), (g_psi, "psi"), (g_eps, "eps")]):
    ax[0].bar(np.arange(5) + (k - 1) * w, np.asarray(gv), w, label=lab)
ax[0].set_xticks(range(5), coords)
ax[0].set(ylabel="dJ/dgain [mm per unit gain]", title="gain sensitivity"); ax[0].legend()
ax[1].bar(["payload mass [per kg]", "payload p_x [per m]"], [float(gm), float(gpx)])
ax[1].set(ylabel="dJ/dparameter [mm per unit]", title="plant sensitivity")
fig.tight_layout()""",
    """md:## Smooth versus hard saturation

With the hard saturation of the paper the cost is only piecewise smooth in ε: autodiff
returns the derivative of the branch it is on, and kinks appear where a sliding variable
crosses the boundary layer. The smooth tanh makes the cost (and its gradient) smooth. The
hard saturation is Lipschitz, though, so its gradient exists almost everywhere and Adam can
follow it: `wmr tune` trains with it by default (docs/robustness.md). Results are always
reported with the hard sat.""",
    """hard = problem.with_spec(sat="hard")   # the same problem with the paper's saturation
vg_hard = jax.jit(jax.value_and_grad(functools.partial(cost, problem=hard), argnums=(0, 1, 2)))
eps_grid = np.linspace(0.05, 1.0, N_SWEEP)
def sweep(vg):
    # eps = e on all five coordinates: dJ/de is the sum of the five partial derivatives
    rows = []
    for e in eps_grid:
        J, (_, _, g_eps) = vg(x0[0], x0[1], jnp.full(5, e))
        rows.append((float(J), float(jnp.sum(g_eps))))
    return np.array(rows).T
J_s, dJ_s = sweep(value_and_grad)   # the smooth-sat function compiled above
J_h, dJ_h = sweep(vg_hard)
fig, ax = plt.subplots(1, 2, figsize=(11, 3.8))
ax[0].plot(eps_grid, J_s, label="smooth (tanh)"); ax[0].plot(eps_grid, J_h, label="hard (clip)")
ax[0].set(xlabel="eps (all coordinates)", ylabel="mean path error [mm]"); ax[0].legend()
ax[1].plot(eps_grid, dJ_s, label="smooth"); ax[1].plot(eps_grid, dJ_h, label="hard")
ax[1].set(xlabel="eps (all coordinates)", ylabel="dJ/deps [mm per unit]"); ax[1].legend()
fig.tight_layout()
print("gradients finite everywhere:", np.all(np.isfinite(dJ_s)), np.all(np.isfinite(dJ_h)))""",
    """md:## Where to go next

`notebooks/02_autotuning_gains.ipynb` uses these gradients to tune the gains over a batch
of payload scenarios; `notebooks/03_monte_carlo_payload_study.ipynb` studies how the error
spreads over many scenarios.""",
]
