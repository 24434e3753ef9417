"""The user's robot first-class (docs/your_robot.md): [limits] and [uncertainty] in the
robot file, the default distribution scaled to the robot, and the same numbers from
tune, simulate, stress and montecarlo given only the gains file."""

import dataclasses
import json
import math
import os

import numpy as np
import pytest
from helpers import run_cli

import wmr_jax as W
from tuning.autotune import Scenarios
from wmr_jax.model import distributions as D
from wmr_jax.model import robot as R

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ROBOT_70 = os.path.join(ROOT, "examples", "robot_70kg.toml")


def _write(tmp_path, text, name="r.toml"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


BODY = """[robot]
mass = 70.0
com_x = -0.08
inertia_com = 4.2
wheel_inertia = 0.012
wheel_radius = 0.10
track_width = 0.50
point_offset = 0.15
caster_x = -0.45
"""


def test_limits_and_uncertainty_read(tmp_path):
    f = _write(
        tmp_path,
        BODY + "[limits]\ntorque_max = 6.0\nv_max = 1\n[uncertainty]\npayload_mass = [0, 30]\n",
    )
    r = R.load(f)
    assert r.limits == R.Limits(torque_max=6.0, v_max=1.0)
    assert math.isinf(r.limits.wheel_speed_max)
    assert dict(r.uncertainty) == {"payload_mass": (0.0, 30.0)}
    d = R.distribution(r, None, 10.0)
    assert d.payload_mass == (0.0, 30.0) and d.torque_limit == 6.0
    # an explicit preset is the preset scaled (the [uncertainty] keys are the default's)
    assert R.distribution(r, "paper", 10.0).payload_mass == (0.0, 24.0)


@pytest.mark.parametrize(
    "extra,needle",
    [
        ("[limits]\ntorque = 6\n", "unknown key 'torque'; did you mean torque_max"),
        ("[limits]\ntorque_max = 0\n", "torque_max must be positive"),
        ("[limits]\nv_max = 'fast'\n", "v_max must be a number"),
        (
            "[uncertainty]\npayload_mas = [0, 1]\n",
            "unknown key 'payload_mas'; did you mean payload_mass",
        ),
        ("[uncertainty]\nt_final = 3\n", "t_final is not a key of [uncertainty]"),
        ("[uncertainty]\ntorque_limit = 3\n", "[limits] torque_max"),
        ("[uncertainty]\npayload_mass = [5, 1]\n", "lo > hi"),
    ],
)
def test_bad_tables_refused_naming_the_key(tmp_path, extra, needle):
    with pytest.raises(ValueError) as e:
        R.load(_write(tmp_path, BODY + extra))
    assert needle in str(e.value) and "r.toml" in str(e.value)


def test_drishti_scales_to_the_presets_exactly():
    """Every factor is 1 for Drishti: as a robot file its studies are the presets, with
    the payload placed where the loaded robot stands (placement.shrunk, 0.02 m)."""
    from wmr_jax.model import placement

    drishti = R.Robot(W.RobotParams.drishti(), caster_x=-0.374)
    assert placement.margin_for(drishti, 1.0) == 0.02
    for name in D.PRESETS:
        for act in (False, True):
            want = placement.shrunk(D.preset(name, 12.0, actuator=act), drishti, 0.02)
            assert R.distribution(drishti, name, 12.0, actuator=act) == want
    # and from a RobotParams alone (no caster: the length scale is the track's)
    assert R.distribution(W.RobotParams.drishti(), "paper", 12.0) == D.preset("paper", 12.0)


def test_scaling_keeps_payload_fraction_and_footprint():
    """Twice the mass carries twice the payload (the same fraction of the robot); the
    placement range stays within the same fraction of the wheel/caster footprint; a
    caster ahead of the axle mirrors it; wheel friction scales with the wheel load times
    the radius."""
    r = R.load(ROBOT_70)
    ref = D.preset("paper", 10.0)
    d = R.distribution(r, "paper", 10.0)
    p = r.params.to_dict()
    assert d.payload_mass[1] / p["m"] == pytest.approx(ref.payload_mass[1] / 35.0)
    assert d.payload_px[0] / r.caster_x == pytest.approx(ref.payload_px[0] / -0.374)
    assert d.payload_py[1] / p["b"] == pytest.approx(ref.payload_py[1] / 0.414)
    assert d.coulomb[1] / (p["m"] * p["r"]) == pytest.approx(ref.coulomb[1] / (35.0 * 0.096))
    assert d.torque_limit == 6.0  # the robot's own limit, stated in its file
    ahead = dataclasses.replace(r, caster_x=0.45)  # (its own COM behind: not shrunk)
    da, d0 = R.distribution(ahead, "paper", 10.0), R.scaled(ref, r)
    assert da.payload_px == pytest.approx((-d0.payload_px[1], -d0.payload_px[0]))
    # the experiment preset's 25 N m is Drishti's: scaled when the robot states no limit
    free = dataclasses.replace(r, limits=R.Limits())
    ex = R.distribution(free, "experiment", 10.0)
    assert ex.torque_limit == pytest.approx(25.0 * p["m"] * p["r"] / (35.0 * 0.096))


def test_a_given_distribution_keeps_the_robots_torque_limit():
    """A distribution of the user's own (--dist, or a Distribution in the API) is used as it
    is, but the motors' limit is the robot's: the lower of the two."""
    r = R.load(ROBOT_70)
    assert Scenarios(W.Distribution(), robot=r).resolve(10.0).torque_limit == 6.0
    tight = W.Distribution(torque_limit=4.0)
    assert Scenarios(tight, robot=r).resolve(10.0).torque_limit == 4.0
    assert math.isinf(Scenarios(W.Distribution()).resolve(10.0).torque_limit)  # Drishti


def test_torque_limit_binds_in_the_plant():
    """The robot's torque_max reaches every scenario (Scenario.tau_max) and the closed
    loop never commands more; on this heavy robot it binds."""
    r = R.load(ROBOT_70)
    train = Scenarios(robot=r, n_train=4, n_heldout=1, n_test=1).batches(25.1)[0]
    assert np.all(np.asarray(train.scenario.tau_max) == 6.0)
    res = W.simulate(
        "circle", params=train.params, nominal=r.params, scenario=train.scenario, t_final=4.0
    )
    peak = np.abs(np.asarray(res.tau)).max()
    assert peak == pytest.approx(6.0, rel=1e-6)


def test_api_simulate_nominal_defaults_to_the_robot():
    """As the CLI's --nominal defaults to --robot: W.simulate(params=robot) controls with
    the robot's own model (the error equals the one with nominal given)."""
    r = R.load(ROBOT_70).params
    a = W.simulate("circle", params=r, t_final=3.0)
    b = W.simulate("circle", params=r, nominal=r, t_final=3.0, sat="hard")
    assert float(a.metrics["avg_path_err_mm"]) == float(b.metrics["avg_path_err_mm"])
    batched = W.RobotParams(*(np.full(2, v, np.float32) for v in r.to_dict().values()))
    with pytest.raises(ValueError, match="batched params need nominal="):
        W.simulate("circle", params=batched, t_final=1.0)


def test_api_tune_nominal_defaults_to_the_scenarios_robot():
    """tuning.tune without a problem controls the scenarios' robot with its own model, as
    wmr tune --robot does (Drishti when the scenarios have no robot)."""
    from tuning.autotune import default_problem

    robot = R.load(ROBOT_70)
    p = default_problem(Scenarios(robot=robot))
    assert p.nominal == robot.params and p.spec.sat == "hard"
    assert default_problem(Scenarios()).nominal == W.RobotParams.drishti()
    with pytest.raises(ValueError, match="scenarios must be a tuning.Scenarios"):
        default_problem("paper")


def test_a_path_faster_than_v_max_refused(tmp_path, capsys):
    lim = tmp_path / "slow.toml"
    lim.write_text(BODY + "[limits]\nv_max = 0.1\n")
    csv = os.path.join(ROOT, "examples", "path_s_curve.csv")
    rc, _, err = run_cli(["simulate", "--robot", str(lim), "--path", csv], capsys)
    assert rc == 2 and "above v_max = 0.1 m/s" in err


@pytest.mark.slow
def test_same_numbers_everywhere(tmp_path, capsys):
    """tune on the 70 kg robot, then simulate / stress / montecarlo given only --gains:
    simulate reproduces the tune run's test scenario 0, stress its test batch, montecarlo
    draws from the recorded distribution; a contradicting --robot is refused."""
    out = tmp_path / "run"
    argv = ["tune", "--robot", ROBOT_70, "--out", str(out), "--t-final", "6", "--steps", "2"]
    argv += ["--scenarios", "2", "--heldout", "3", "--no-plots", "--quiet"]
    rc, _, err = run_cli(argv, capsys)
    assert rc == 0, err
    g = str(out / "gains.json")
    rec = json.load(open(g))
    assert rec["robot"]["limits"]["torque_max"] == 6.0
    assert rec["distribution"]["payload_mass"] == [0.0, 24.0]
    z = np.load(out / "test_metrics.npz")

    rc, so, err = run_cli(["simulate", "--gains", g, "--json"], capsys)
    assert rc == 0, err
    assert json.loads(so)["avg_path_err_mm"] == pytest.approx(
        float(z["tuned_avg_path_err_mm"][0]), rel=1e-4
    )

    # the stress report of the tune run (its test batch), point by point
    rc, so, err = run_cli(["stress", "--gains", g, "--json"], capsys)
    assert rc == 0, err
    mine, theirs = json.loads(so)["points"], json.load(open(out / "stress.json"))["points"]
    assert [p["stress"] for p in mine] == [p["stress"] for p in theirs]
    for a, b in zip(mine, theirs, strict=True):
        for who in ("default", "tuned"):
            assert a["summary"][who]["avg_path_err_mm"]["mean"] == pytest.approx(
                b["summary"][who]["avg_path_err_mm"]["mean"], rel=1e-4
            )

    mc = tmp_path / "mc"
    rc, so, err = run_cli(
        ["montecarlo", "--gains", g, "--n", "4", "--sens-n", "0", "--no-plots", "--out", str(mc)],
        capsys,
    )
    assert rc == 0, err
    cfg = json.load(open(mc / "run.json"))["config"]
    assert cfg["dist"]["payload_mass"] == [0.0, 24.0] and cfg["dist"]["torque_limit"] == 6.0
    assert cfg["robot"]["m"] == 70.0

    other = tmp_path / "other.toml"
    other.write_text(BODY.replace("mass = 70.0", "mass = 50.0"))
    rc, _, err = run_cli(["simulate", "--gains", g, "--robot", str(other)], capsys)
    assert rc == 2 and "--robot contradicts the gains file" in err and "--force" in err
    rc, _, err = run_cli(["simulate", "--gains", g, "--robot", str(other), "--force"], capsys)
    assert rc == 0, err
