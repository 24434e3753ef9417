"""Tip-over in both engines: the reduced model's support check of saved runs
(``wmr_jax.simulation.support_check``) against MuJoCo's falls (``tuning.studies.mujoco_check``),
scenario by scenario (docs/model.md §8).

Drishti as a robot file (its caster 0.374 m behind the axle, its centre of mass ``--com-z``
above the floor), the paper distribution without slip events, the default gains on the
circle for ``--t-final`` s, seed 0; payloads at the axle's height in both engines (the
MuJoCo plant's). Prints how many scenarios tip in both, in the reduced model only and in
MuJoCo only.

    python benchmarks/bench_tip_agreement.py --com-z 0.3 --scenarios 128 --tip-s 0.2
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np

import wmr_jax as W
from tuning.studies import mujoco_check as MC
from tuning.studies.mujoco_band import tip_agreement
from wmr_jax.io.export_mjcf import log_to, plant_options
from wmr_jax.model import distributions as D
from wmr_jax.model import robot as R
from wmr_jax.simulation import support_check as SC


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--com-z", type=float, default=0.3, help="COM height [m]")
    ap.add_argument("--scenarios", type=int, default=128)
    ap.add_argument("--t-final", type=float, default=5.0)
    ap.add_argument("--tip-s", type=float, default=SC.TIP_S, help="support_check tip_s [s]")
    a = ap.parse_args(argv)
    p = W.RobotParams.drishti()
    robot = R.Robot(p, caster_x=-0.374, com_z=a.com_z)
    dist = D.Distribution(t_final=a.t_final, slip_prob=0.0)
    batch, _ = D.sample(dist, jax.random.PRNGKey(0), a.scenarios)
    res = W.simulate("circle", "smctd", scenario=batch.scenario, params=batch.params,
                     nominal=p, t_final=a.t_final, save=True, sat="hard")  # fmt: skip
    model = R.support_model(robot)
    red = SC.check(model, batch, res, 0.1, tip_s=a.tip_s)
    problem = W.Problem.build(t_final=a.t_final, sat="hard")
    t0 = time.perf_counter()
    with log_to(None):  # MuJoCo's log nowhere (never MUJOCO_LOG.TXT in the current folder)
        mj = [MC.closed_loop(problem, W.gains(), *MC.scenario_at(batch, i),
                             mjcf=plant_options(robot)) for i in range(a.scenarios)]  # fmt: skip
    agree = tip_agreement([o["status"] for o in mj], red["status"])
    print(f"com_z {a.com_z} m, tip_s {a.tip_s} s, {a.scenarios} scenarios "
          f"(MuJoCo {time.perf_counter() - t0:.0f} s):")  # fmt: skip
    print("  tipped in both", len(agree["both"]), "| reduced only", len(agree["reduced_only"]),
          "| MuJoCo only", len(agree["mujoco_only"]),
          "| reduced TRACTION", int(np.sum(red["status"] == W.Status.TRACTION)))  # fmt: skip


if __name__ == "__main__":
    main()
