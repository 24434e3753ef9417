NAME = "03_monte_carlo_payload_study.ipynb"
CELLS = [
    """md:# A Monte-Carlo payload study

"With these gains, how does the path error spread over many payload scenarios, and which
scenarios break them?" `tuning.studies.montecarlo` runs a seeded, chunked, resumable study
(the same code as `wmr montecarlo`); here we run one with the default gains and one with
gains tuned on a small batch, and compare their error distributions and tails.""",
    """# Parameters: WMR_NOTEBOOK_QUICK=1 (set by the tests) selects a small study.
import os
QUICK = os.environ.get("WMR_NOTEBOOK_QUICK") == "1"
N = 64 if QUICK else 4096          # scenarios per study
CHUNK = 32 if QUICK else 1024      # scenarios per compiled chunk
BLOCK = 32 if QUICK else 256       # scenarios per vectorised program (a chunk is whole blocks)
T_FINAL = 4.0 if QUICK else 25.0   # s
TUNE_STEPS = 3 if QUICK else 40""",
    """import tempfile
import jax
import numpy as np
import matplotlib.pyplot as plt
import wmr_jax as W
from wmr_jax.model import distributions
from tuning.store.files import load_npz
from tuning.studies import montecarlo as mc
from tuning.studies.mc_outputs import worst_indices
from tuning import Adam, RunOptions, Scenarios, Stopping, tune""",
    """md:## Gains to compare

The default gains (Λ = 2 like the paper, ψ = ε = 0.5) and gains tuned with Adam on a few
training scenarios from the tuner's distribution.""",
    """# trained with the hard saturation, like wmr tune
tuned = tune(W.Problem.build("circle", "smctd", t_final=T_FINAL, sat="hard"),
             Scenarios("paper", n_train=4 if QUICK else 16, n_heldout=4 if QUICK else 32),
             tuner=Adam(), stopping=Stopping(steps=TUNE_STEPS),
             run=RunOptions(progress=False, plots=False, stress=None))
gains = {"default": W.gains(), "tuned": tuned.gains}""",
    """md:## Run the studies

Each study draws scenario *i* from `fold_in(PRNGKey(seed), i)`, so the two studies see
exactly the same scenarios (and the same as any other consumer of the sampler with that
seed). The scenario distribution is the tuner's 'paper' preset placed on this horizon; the
evaluation uses the paper's hard saturation. Results are written chunk by chunk to the
output directory (a killed study resumes with `resume=True`; a directory that holds a
finished study is only overwritten with `force=True`). The summary excludes diverged
scenarios from the statistics and counts them.""",
    """dist = distributions.preset("paper", T_FINAL)
out = {name: tempfile.mkdtemp(prefix=f"mc-{name}-") for name in gains}
summary = {}
for name, g in gains.items():
    study = mc.Study(path="circle", gains=mc.gains_tuple(g), n=N, chunk=CHUNK, block=BLOCK,
                     seed=0, t_final=T_FINAL, dist=dist)
    summary[name] = mc.run_study(study, out[name], progress=False, plots=False, sens_n=32)
    s = summary[name]
    a = s["avg_path_err_mm"]
    lo, hi = a["mean_ci95"]
    print(f"{name:8s} avg path error: mean {a['mean']:7.2f} mm (95 % CI {lo:.2f}-{hi:.2f})"
          f"   p95 {a['p95']:7.2f} mm   worst max {s['max_path_err_mm']['max']:8.2f} mm"
          f"   diverged {s['diverged']} of {s['n']}")
res = {name: load_npz(os.path.join(out[name], "scenarios.npz")) for name in gains}""",
    """md:## The error distribution and its tail""",
    """fig, ax = plt.subplots(1, 2, figsize=(12, 4))
for name, r in res.items():
    ok = r["status"] == W.OK
    v = np.sort(r["avg_path_err_mm"][ok])
    ax[0].hist(v, bins=40, alpha=0.6, label=name)
    ax[1].plot(v, 1 - np.arange(v.size) / v.size, label=name)
ax[0].set(xlabel="average path error [mm]", ylabel="scenarios"); ax[0].legend()
ax[1].set(xlabel="average path error [mm]", ylabel="fraction of scenarios above", xscale="log",
          yscale="log"); ax[1].legend()
fig.tight_layout()""",
    """md:## Which scenarios are hard?

Error against the drawn payload mass and friction, and the worst scenarios' parameters.""",
    """r = res["default"]
fig, ax = plt.subplots(1, 2, figsize=(12, 4), sharey=True)
ax[0].scatter(r["param_payload_mass"], r["avg_path_err_mm"], s=6)
ax[0].set(xlabel="payload mass [kg]", ylabel="average path error [mm]")
ax[1].scatter(r["param_coulomb"], r["avg_path_err_mm"], s=6)
ax[1].set(xlabel="Coulomb friction per wheel [N m]")
worst = worst_indices(r, 5)   # diverged first, then by max path error
print("worst scenarios (default gains):")
for i in worst:
    print(f"  #{int(r['index'][i]):6d}  max err {float(r['max_path_err_mm'][i]):8.2f} mm  "
          f"mass {float(r['param_payload_mass'][i]):5.2f} kg  "
          f"slip {float(r['param_slip_kappa'][i]):.2f}  "
          f"coulomb {float(r['param_coulomb'][i]):.2f} N m")""",
    """md:## Sensitivity of the mean error to the scenario parameters

Forward-mode derivatives of the mean average path error with respect to a common shift of
every scenario's payload mass, its placement and the true wheel radius.""",
    """for name in gains:
    print(name, {k: (round(v, 4) if isinstance(v, float) else v)
                 for k, v in summary[name]["sensitivity"].items()})""",
]
