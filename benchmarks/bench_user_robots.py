"""Issue 36's targets on rear-caster robots no test uses: a one-caster and a two-caster
small robot (written here, from the numbers below), each tuned by the default ``wmr
tune --robot``, then checked in MuJoCo over the stress grid; and a payload range ahead of
the axle, refused without ``--allow-tipping`` and run with it in both engines.

    python benchmarks/bench_user_robots.py [--scenarios 8] [--steps N] [--out DIR]

Prints one table: per robot, the worst rest margin of the default distribution's corners
(>= 0: no scenario outside the support polygon), the tuned gains' falls and band
exceedances in MuJoCo over the grid, the tuned/default factor per engine, and, for the
tipping range, the scenarios TIPPED in the reduced model, fallen in MuJoCo, and in one
engine only. Every number comes from the commands' JSON outputs in DIR.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

# two small differential-drive robots with the casters behind the axle; masses, centres
# of mass, inertias and limits of the size of a 1-2 kg research robot (not a product's)
ROBOTS = {
    "two_casters": """[robot]
name = "two_casters"
mass = 1.55
com_x = -0.006
com_z = 0.06
inertia_com = 0.011
wheel_inertia = 2.0e-5
wheel_radius = 0.033
track_width = 0.288
casters = [[-0.177, 0.064], [-0.177, -0.064]]
mu = 0.8

[limits]
torque_max = 1.2
""",
    "one_caster": """[robot]
name = "one_caster"
mass = 1.0
com_x = -0.032
com_z = 0.07
inertia_com = 0.005
wheel_inertia = 1.5e-5
wheel_radius = 0.033
track_width = 0.160
caster_x = -0.081
mu = 0.8

[limits]
torque_max = 0.8
""",
}


def wmr(*args) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    cmd = [sys.executable, "-m", "tuning", *args]
    return subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT)


def _ok(cp, what):
    if cp.returncode != 0:
        raise SystemExit(f"{what} failed ({cp.returncode}):\n{cp.stderr[-2000:]}")
    return cp


def rest_margin(robot_file: str) -> float:
    """The least rest margin [m] over the corners of the robot's default distribution."""
    from wmr_jax.model import placement as PL
    from wmr_jax.model import robot as R

    r = R.load(robot_file)
    return min(mg for mg, _ in PL.corners(R.distribution(r, None, 25.0, actuator=True), r))


def _falls(rep: dict, name: str = "tuned") -> tuple:
    """(falls of set ``name`` over the grid, scenarios outside the band, the factor range
    over the default) of a MuJoCo stress report."""
    falls = outside = 0
    factors = []
    for pt in rep["points"]:
        falls += pt["status_counts"][name]["tipped over"]
        outside += len(((pt.get("band") or {}).get(name) or {}).get("outside", []))
        f = (pt.get("improvement") or {}).get(name, {}).get("factor")
        if f is not None:
            factors.append(f)
    return falls, outside, (min(factors), max(factors)) if factors else None


def one(name: str, text: str, out: str, args) -> dict:
    d = os.path.join(out, name)
    os.makedirs(d, exist_ok=True)
    rf = os.path.join(d, "robot.toml")
    with open(rf, "w") as f:
        f.write(text)
    row = {"robot": name, "rest_margin_m": rest_margin(rf)}
    run = os.path.join(d, "tune")
    steps = [] if args.steps is None else ["--steps", str(args.steps)]
    _ok(wmr("tune", "--robot", rf, "--out", run, "--force", "--no-plots", *steps), "tune")
    rep = json.load(open(os.path.join(run, "report.json")))
    row["reduced_factor"] = rep["improvement"]["factor"]
    row["reduced_tipped"] = rep["test_tuned"].get("tipped", 0)
    g = os.path.join(run, "gains.json")
    mj = os.path.join(d, "mujoco")
    _ok(wmr("stress", "--engine", "mujoco", "--gains", g, "--scenarios", str(args.scenarios),
            "--out", mj, "--no-progress"), "stress --engine mujoco")  # fmt: skip
    srep = json.load(open(os.path.join(mj, "stress_mujoco.json")))
    row["mujoco_falls"], row["outside_band"], row["mujoco_factors"] = _falls(srep)
    # a payload range ahead of the axle: refused, then run with --allow-tipping
    ahead = ["--set", "payload_px=0.02:0.12", "--set", "payload_mass=0.5:1.5"]
    cp = wmr("stress", "--gains", g, *ahead, "--scenarios", str(args.scenarios))
    row["ahead_refused"] = cp.returncode == 2 and "tip the robot over" in cp.stderr
    tip = os.path.join(d, "tipping")
    _ok(wmr("stress", "--engine", "mujoco", "--gains", g, *ahead, "--allow-tipping",
            "--scenarios", str(args.scenarios), "--out", tip, "--no-progress"),
        "stress --allow-tipping")  # fmt: skip
    trep = json.load(open(os.path.join(tip, "stress_mujoco.json")))
    base = trep["points"][0]
    sup = (base.get("support") or {}).get("tuned") or {}
    row["tipping"] = {
        "reduced": sup.get("status_counts"),
        "mujoco": base["status_counts"]["tuned"],
        "agreement": sup.get("agreement"),  # scenario indices: both, reduced/MuJoCo only
    }
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", type=int, default=8)
    ap.add_argument("--steps", type=int, default=None, help="tune steps (default: wmr tune's)")
    ap.add_argument("--out", default=None)
    ap.add_argument("--robots", default=",".join(ROBOTS))
    args = ap.parse_args(argv)
    out = args.out or tempfile.mkdtemp(prefix="wmr-user-robots-")
    rows = [one(n, ROBOTS[n], out, args) for n in args.robots.split(",")]
    for r in rows:
        print(json.dumps(r))
    print(f"{'robot':14s}{'rest margin':>12s}{'tuned x':>9s}{'MJ falls':>10s}{'outside':>9s}"
          f"{'MJ factor':>14s}{'ahead refused':>15s}")  # fmt: skip
    for r in rows:
        f = r["mujoco_factors"]
        fs = "n/a" if f is None else f"{f[0]:.1f}-{f[1]:.1f}"
        ref = str(r["ahead_refused"])
        print(f"{r['robot']:14s}{1000 * r['rest_margin_m']:10.1f}mm{r['reduced_factor']:9.1f}"
              f"{r['mujoco_falls']:10d}{r['outside_band']:9d}{fs:>14s}{ref:>15s}")  # fmt: skip
    print(f"outputs in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
