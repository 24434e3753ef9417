NAME = "04_your_own_robot.ipynb"
CELLS = [
    """md:# Your own robot, your own path

The reason to pick up a tuning tool is to tune *your* system. This notebook describes a
robot in a TOML file and a path in a CSV file (both written here), tunes the SMC-TD gains
for them across payload and actuator scenarios, shows the robot tracking its path with the
default and the tuned gains, stress-tests the result against input delay, torque lag,
model and gain errors, and exports the gains for firmware with golden vectors to check an
embedded implementation against. Everything it writes goes to `runs/notebook4/` (next to
the notebook), so the files are there to look at afterwards.""",
    """# Parameters: WMR_NOTEBOOK_QUICK=1 (set by the tests) selects a small problem.
import os
QUICK = os.environ.get("WMR_NOTEBOOK_QUICK") == "1"
T_FINAL = 4.0 if QUICK else 30.0    # s of the path used
STEPS = 3 if QUICK else 120         # Adam steps
N_TRAIN, N_HELD = (2, 2) if QUICK else (16, 32)""",
    """import numpy as np
import matplotlib.pyplot as plt
import wmr_jax as W
from wmr_jax.io import export
from wmr_jax.io.plots import plot_compare
from tuning import Adam, RunOptions, Scenarios, Stopping, tune
from tuning.studies import stress

work = os.path.join("runs", "notebook4")  # a named folder: each run replaces the last
os.makedirs(work, exist_ok=True)""",
    """md:## The robot

A `[robot]` table in physical quantities (SI units): mass, centre of mass, inertia about
the centre of mass, wheel and reflected rotor inertia, wheel radius, track width, the
tracked point's offset ahead of the axle and the caster position (the centre of mass must
lie inside the support polygon). `W.load_robot` reads the whole file (a `Robot`: the
rigid body, `[limits]`, `[uncertainty]`, the casters); its `params` are the model's
parameters (m, K, I, I_w, d, b, r), converted exactly, and any invalid key is named with
its units.""",
    """robot_toml = os.path.join(work, "robot.toml")
with open(robot_toml, "w") as f:
    f.write('''[robot]
mass = 20.0
com_x = -0.03
com_y = 0.0
inertia_com = 0.604
wheel_inertia = 0.00256
rotor_inertia = 1.0e-5
gear_ratio = 50.0
wheel_radius = 0.08
track_width = 0.35
point_offset = 0.10
caster_x = -0.30
''')
robot = W.load_robot(robot_toml).params
robot.to_dict()""",
    """md:## The path

A CSV of the tracked point's positions over time (columns t, x, y). `paths.from_csv`
fits a smooth spline, takes the heading from the nonholonomic constraint and the wheel
rates from the robot's geometry, and refuses a path the robot cannot follow (a stop, a
cusp, a turn tighter than the point offset allows, a speed above the limit), saying where.""",
    """t = np.arange(0.0, T_FINAL + 0.25, 0.5)
xy = np.stack([0.15 * t, 0.6 * np.sin(2 * np.pi * t / 30.0)], axis=1)
path_csv = os.path.join(work, "path.csv")
np.savetxt(path_csv, np.column_stack([t, xy]), delimiter=",", header="t,x,y", comments="")
path = W.paths.from_csv(path_csv, params=robot)
ref = path.sample(robot, path.t_final, 0.1)
plt.plot(np.asarray(ref.q[:, 0]), np.asarray(ref.q[:, 1]))
plt.gca().set_aspect("equal"); plt.xlabel("x [m]"); plt.ylabel("y [m]"); plt.title("reference");""",
    """md:## Tune

The same call as `wmr tune --robot robot.toml --path path.csv`: the problem is built on
the robot as the controller's nominal model, the scenarios perturb the robot (payloads,
friction, slip, radius errors, pose noise, actuator delay and lag), and the tuner keeps
the torque chatter within its budget.""",
    """problem = W.Problem.build(path, "smctd", sat="hard", nominal=robot)
res = tune(problem, Scenarios("paper", n_train=N_TRAIN, n_heldout=N_HELD, robot=robot),
           tuner=Adam(), stopping=Stopping(steps=STEPS, eval_every=1 if QUICK else 5),
           run=RunOptions(out=os.path.join(work, "run"), force=True, progress=False,
                          plots=False))
print(res.table)""",
    """md:## The robot on its path, before and after tuning

One run with each set of gains on the same scenario (the paper's payload), with the
evaluated controller (hard saturation): the tracked path against the reference, the path
error and the wheel torques against time, on one set of axes each, the metrics in the
legend.""",
    """sc = W.model.scenario.paper()
runs = {
    name: W.simulate(path, "smctd", g, sc, params=robot, nominal=robot, sat="hard")
    for name, g in (("default", res.default_gains), ("tuned", res.gains))
}
fig = plot_compare(runs, "your robot on your path: default and tuned gains")
fig.savefig(os.path.join(work, "tracking.png"), dpi=90)
fig""",
    """md:## Stress test

Default vs tuned gains over the stress grid, on the test batch (as in every tuning run).""",
    """rep = res.report["stress"]
print(stress.table(rep))
stress.plot(rep)""",
    """md:## The same gains in a second engine: MuJoCo

The same law (the NumPy reference of the C export) closes the loop at t_d around MuJoCo's
model of this robot (`wmr export --format mjcf`: a free chassis on soft frictional tyre
contacts, a caster that carries load, payload bodies on the deck), on the same test
scenarios and stress points, beside the reduced model's figures (docs/mujoco.md). Needs
`pip install "wmr-jax[mujoco]"`.""",
    """try:
    from tuning.studies import mujoco_check
    import mujoco  # noqa: F401
except ImportError:
    print('the MuJoCo check needs: pip install "wmr-jax[mujoco]"')
else:
    test = Scenarios("paper", n_train=N_TRAIN, n_heldout=N_HELD, n_test=2 if QUICK else 8,
                     robot=robot).batches(problem.t_final)[2]
    grid = stress.DEFAULT_GRID[:2] if QUICK else stress.DEFAULT_GRID
    mj = mujoco_check.run(problem, {"default": res.default_gains, "tuned": res.gains}, test, grid)
    print(mujoco_check.table(mj))""",
    """md:## Export for firmware

A ROS 2 parameter file and a C header with the gains, t_d, the nominal model and golden
vectors: controller inputs and the torques the JAX controller computes for them.""",
    """gains_json = os.path.join(work, "run", "gains.json")
print(export.export_gains_file(gains_json, "yaml")[:800])
header = export.export_gains_file(gains_json, "c")
print(header.splitlines()[0]); print(len(header.splitlines()), "lines of C")""",
]
