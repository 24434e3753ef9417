NAME = "02_autotuning_gains.ipynb"
CELLS = [
"""md:# Autotuning the SMC-TD gains

The product's main job: tune the per-coordinate gains Λ, ψ, ε of SMC-TD (15 numbers) so
that the path error is small across a batch of payload scenarios, and check that the gains
hold on scenarios the tuner never saw. We use the `tuning` API (the same code as
`wmr tune`), compare Adam with CMA-ES at a similar budget, and look at the tuned
controller's paths and torques against the default's.""",
"""# Parameters: WMR_NOTEBOOK_QUICK=1 (set by the tests) selects a tiny problem.
import os
QUICK = os.environ.get("WMR_NOTEBOOK_QUICK") == "1"
T_FINAL = 4.0 if QUICK else 25.0     # s, horizon of every simulation
N_TRAIN = 2 if QUICK else 16         # training scenarios
N_HELDOUT = 2 if QUICK else 32       # held-out scenarios (early stopping)
STEPS = 3 if QUICK else 60           # optimiser iterations""",
"""import jax
import jax.numpy as jnp
import numpy as np
import matplotlib.pyplot as plt
import wmr_jax as W
import tuning
from tuning import api, optimize, scenarios""",
"""md:## Tune with Adam

`tuning.tune` samples seeded training, held-out and test scenarios (payload mass and
placement, extra inertia, step loads, friction, slip, wheel radius error and sensor noise on
top of the |sin| payload), optimises a log-scaled, bounded parameterisation of the gains
with Adam on the smooth-saturation closed loop, stops early on the held-out batch and
reports default versus tuned on the test batch with the paper's hard saturation.""",
"""adam = tuning.tune(path="circle", controller="smctd", payload="paper", n_scenarios=N_TRAIN,
                   n_heldout=N_HELDOUT, steps=STEPS, method="adam", seed=0, t_final=T_FINAL,
                   progress=False, plots=False)
print(adam.table)
print("tuned Lambda", np.round(np.asarray(adam.gains.lam), 3))
print("tuned psi   ", np.round(np.asarray(adam.gains.psi), 3))
print("tuned eps   ", np.round(np.asarray(adam.gains.eps), 3))""",
"""md:## Loss curves""",
"""cols = {c: i for i, c in enumerate(optimize.HISTORY_COLUMNS)}
h = np.asarray(adam.history)
fig, ax = plt.subplots(figsize=(6, 4))
ax.plot(h[:, cols["step"]], h[:, cols["train_loss"]], label="training batch (smooth sat)")
ok = np.isfinite(h[:, cols["heldout_loss"]])
ax.plot(h[ok, cols["step"]], h[ok, cols["heldout_loss"]], "o-", label="held-out batch (hard sat)")
ax.set(xlabel="step", ylabel="mean path error [mm]", yscale="log"); ax.legend()""",
"""md:## The same problem with CMA-ES

A gradient-free baseline in the same harness (same scenarios, held-out batch and early
stopping). Each CMA-ES step evaluates a population of candidate gains; compare the
held-out error and the number of simulations each method used.""",
"""cma = tuning.tune(path="circle", controller="smctd", payload="paper", n_scenarios=N_TRAIN,
                  n_heldout=N_HELDOUT, steps=max(2, STEPS // 3), method="cma", seed=0,
                  t_final=T_FINAL, progress=False, plots=False)
rows = [("default", adam.report["default"]["avg_path_err_mm"], 0),
        ("adam", adam.report["tuned"]["avg_path_err_mm"], adam.report["simulations"]),
        ("cma-es", cma.report["tuned"]["avg_path_err_mm"], cma.report["simulations"])]
print(f"{'gains':10s}{'test avg path error [mm]':>26s}{'simulations':>14s}")
for name, err, sims in rows:
    print(f"{name:10s}{err:26.3f}{sims:14d}")""",
"""md:## Paths and torques: tuned against default

One test-like scenario from the tuner's distribution, simulated with the hard saturation.
Chattering shows up as torque total variation.""",
"""dist = api.distribution("paper", T_FINAL)
draw = scenarios.sample(dist, jax.random.PRNGKey(123), 1)
one = lambda tree: jax.tree_util.tree_map(lambda x: x[0], tree)
runs = {name: W.simulate("circle", "smctd", g, one(draw.scenario), params=one(draw.params),
                         t_final=T_FINAL, sat="hard")
        for name, g in (("default", adam.default_gains), ("tuned (adam)", adam.gains))}
fig, ax = plt.subplots(1, 3, figsize=(15, 4))
ref = runs["default"].ref
ax[0].plot(ref.q[:, 0], ref.q[:, 1], "k--", label="reference")
for name, r in runs.items():
    e = np.asarray(r.q - r.ref.q)[:, :2] * 1e3
    ax[0].plot(r.q[:, 0], r.q[:, 1], label=name)
    ax[1].plot(r.t, np.hypot(e[:, 0], e[:, 1]), label=name)
    ax[2].step(r.t[:-1], np.asarray(r.tau)[:, 0], where="post",
               label=f"{name}: TV {float(r.metrics['torque_tv']):.1f} N m")
ax[0].set(xlabel="x [m]", ylabel="y [m]", aspect="equal"); ax[0].legend()
ax[1].set(xlabel="time [s]", ylabel="path error [mm]", yscale="log"); ax[1].legend()
ax[2].set(xlabel="time [s]", ylabel="right wheel torque [N m]"); ax[2].legend()
fig.tight_layout()""",
"""md:From the command line the same job is `wmr tune --out runs/default`, which also writes
`gains.json` (for `wmr simulate --gains` and `wmr montecarlo --gains`), `history.csv`,
`report.json` and the plots, checkpoints as it goes and resumes with `--resume`.""",
]
