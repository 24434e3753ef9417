NAME = "02_autotuning_gains.ipynb"
CELLS = [
    """md:# Autotuning the SMC-TD gains

The product's main job: tune the per-coordinate gains Λ, ψ, ε of SMC-TD (15 numbers) so
that the path error is small across a batch of payload scenarios, and check that the gains
hold on scenarios the tuner never saw. We use the `tuning` API (the same code as
`wmr tune`), compare Adam with CMA-ES at a similar budget, and look at the tuned
controller's paths and torques against the default's.

The API is one call with a few configuration objects:
`tune(problem, Scenarios(...), tuner=Adam(), stopping=Stopping(...), run=RunOptions(...))`,
where the `problem` (`wmr_jax.Problem.build`) fixes what is simulated and `Scenarios` the
scenario distribution and the sizes of the training, held-out and test batches.""",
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
from wmr_jax.model import distributions
from tuning import CMA, Adam, RunOptions, Scenarios, Stopping, tune
from tuning.tuners.harness import HISTORY_COLUMNS""",
    """md:## Tune with Adam

`tuning.tune` draws seeded training, held-out and test scenarios from the 'paper'
distribution (payload mass and placement, extra inertia, step loads, friction, slip, wheel
radius error and sensor noise on top of the |sin| payload): scenarios number 0 .. N_TRAIN-1
of one seeded sequence train, the next N_HELDOUT are held out, the next N_HELDOUT test.
It optimises a log-scaled, bounded parameterisation of the gains with Adam on the
smooth-saturation closed loop, under the default `Objective`'s chatter budget (the training
batch's mean torque total variation may be at most 1.8x the starting gains'), stops early
on the held-out batch and reports default versus tuned on the test batch with the paper's
hard saturation (diverged scenarios are excluded from the statistics and counted). The
report also re-runs the test batch under a grid of stresses the tuner did not see (input
delay, torque lag, nominal-model and gain errors); that costs a few compilations, so the
quick run leaves it out.

`wmr tune` differs from this cell in two defaults (docs/robustness.md): it trains with the
hard saturation (`Problem.build(..., sat="hard")`) and it also draws an actuator delay and
lag per scenario (`Scenarios(distributions.preset("paper", T, actuator=True))`).""",
    """problem = W.Problem.build("circle", "smctd", t_final=T_FINAL, sat="smooth")   # training
scenarios = Scenarios("paper", n_train=N_TRAIN, n_heldout=N_HELDOUT, seed=0)
# RunOptions(out=...) writes a run directory (gains.json, report.json, history.csv, plots)
quiet = RunOptions(progress=False, plots=False, **({"stress": None} if QUICK else {}))
adam = tune(problem, scenarios, tuner=Adam(lr=0.1), stopping=Stopping(steps=STEPS),
           run=quiet)
print(adam.table)
print("tuned Lambda", np.round(np.asarray(adam.gains.lam), 3))
print("tuned psi   ", np.round(np.asarray(adam.gains.psi), 3))
print("tuned eps   ", np.round(np.asarray(adam.gains.eps), 3))""",
    """md:## Loss curves""",
    """cols = {c: i for i, c in enumerate(HISTORY_COLUMNS)}   # then one column per tuned gain
h = np.asarray(adam.history)
fig, ax = plt.subplots(figsize=(6, 4))
ax.plot(h[:, cols["step"]], h[:, cols["train_loss"]], label="training batch (smooth sat)")
ok = np.isfinite(h[:, cols["heldout_loss"]])
ax.plot(h[ok, cols["step"]], h[ok, cols["heldout_loss"]], "o-", label="held-out batch (hard sat)")
ax.set(xlabel="step", ylabel="loss: mean path error + chatter penalty [mm]", yscale="log")
ax.legend()""",
    """md:## The same problem with CMA-ES

A gradient-free baseline in the same harness (same scenarios, held-out batch and early
stopping). Each CMA-ES step evaluates a population of candidate gains; compare the
held-out error and the number of simulations each method used.""",
    """cma = tune(problem, scenarios, tuner=CMA(), stopping=Stopping(steps=max(2, STEPS // 3)),
           run=RunOptions(progress=False, plots=False, stress=None))
rows = [("default", adam.report["test_default"], 0),
        ("adam", adam.report["test_tuned"], adam.report["simulations"]),
        ("cma-es", cma.report["test_tuned"], cma.report["simulations"])]
print(f"{'gains':10s}{'test avg path error [mm]: mean':>32s}{'p95':>9s}{'diverged':>10s}"
      f"{'simulations':>13s}")
for name, s, sims in rows:
    e = s["avg_path_err_mm"]
    print(f"{name:10s}{e['mean']:32.3f}{e['p95']:9.3f}{s['diverged']:10d}{sims:13d}")""",
    """md:## Paths and torques: tuned against default

The first scenario of the test batch, drawn again from the seeded sequence (scenario number
N_TRAIN + N_HELDOUT for seed 0: the sampler gives every consumer the same scenario for the
same seed and index), simulated with the hard saturation and the trajectory kept.
Chattering shows up as torque total variation.""",
    """dist = distributions.preset("paper", T_FINAL)
index = distributions.index_array([N_TRAIN + N_HELDOUT])
batch, table = distributions.sample(dist, jax.random.PRNGKey(scenarios.seed), index)
print({k: round(float(v[0]), 3) for k, v in table.items()})
run = jax.jit(W.simulate_batch)
first = lambda tree: jax.tree_util.tree_map(lambda x: x[0], tree)
hard = problem.with_spec(sat="hard", save=True).for_batch(batch)
runs = {name: first(run(hard, g, batch))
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
