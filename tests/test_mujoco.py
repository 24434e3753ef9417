"""The second engine (docs/mujoco.md): the exported MJCF is the robot (mass properties
measured by MuJoCo, physics against physics), the two engines agree under the same
torques and, closed loop, on the default gains' error; what MuJoCo cannot run is refused.

Skipped without mujoco (the optional extra: pip install "wmr-jax[mujoco]"; CI installs it
through .[dev])."""

from __future__ import annotations

import jax
import numpy as np
import pytest
from helpers import hide_mujoco, one_line_error

import wmr_jax
from wmr_jax.model.scenario import nominal

mujoco = pytest.importorskip("mujoco")

from tuning.studies import mujoco_check as MC  # noqa: E402
from tuning.studies.mujoco_plant import Plant  # noqa: E402
from wmr_jax.io import export_mjcf  # noqa: E402
from wmr_jax.io.export_mjcf import to_mjcf  # noqa: E402

P = wmr_jax.RobotParams.drishti()
TD = 0.1


def _host(sc):
    return jax.tree_util.tree_map(np.asarray, sc)


def _mass_properties(m):
    """(total mass, COM (x, y) relative to the chassis origin Q, yaw inertia about P, spin
    inertia of each wheel with its armature), from MuJoCo's own kinematics at qpos0."""
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    mass, com = m.body_mass, d.xipos
    q = d.xpos[m.body("chassis").id]
    g = (mass @ com) / mass.sum() - q
    return mass.sum(), g[:2], d, q


@pytest.mark.parametrize("robot", ["drishti", "lateral"])
def test_the_mjcf_is_the_robot(robot):
    """MuJoCo's own kinematics of the export give back RobotParams (as its decimals:
    ``to_dict``), and the XML text reads back to the very model the spec compiles."""
    p = P if robot == "drishti" else P._replace(K_y=0.4, K=3.0, I=2.9)
    v = p.to_dict()
    m = mujoco.MjModel.from_xml_string(to_mjcf(p, torque_max=7.5))
    total, g, d, q = _mass_properties(m)
    assert total == pytest.approx(v["m"], rel=1e-12)
    assert mujoco.mj_getTotalmass(m) == pytest.approx(v["m"], rel=1e-12)
    assert g[0] == pytest.approx(v["d"] - v["K"] / v["m"], abs=1e-12)
    assert g[1] == pytest.approx(-v["K_y"] / v["m"], abs=1e-12)
    p_pt = q[:2] + np.array([v["d"], 0.0])
    izz = sum(
        (d.ximat[i].reshape(3, 3) @ np.diag(m.body_inertia[i]) @ d.ximat[i].reshape(3, 3).T)[2, 2]
        + m.body_mass[i] * np.sum((d.xipos[i, :2] - p_pt) ** 2)
        for i in range(1, m.nbody)
    )
    assert izz == pytest.approx(v["I"], rel=1e-12)
    for side in ("right", "left"):
        spin = m.body_inertia[m.body(f"{side}_wheel").id][1]
        spin += m.dof_armature[m.joint(f"{side}_wheel").dofadr[0]]
        assert spin == pytest.approx(v["Iw"], rel=1e-12)
        assert m.geom(f"{side}_tyre").size[0] == v["r"]
        assert m.actuator(f"{side}_wheel").trnid[0] == m.joint(f"{side}_wheel").id
    wr, wl = d.xpos[m.body("right_wheel").id], d.xpos[m.body("left_wheel").id]
    assert wl[1] - wr[1] == pytest.approx(v["b"], rel=1e-12)
    assert m.geom("caster").condim == 1  # frictionless
    np.testing.assert_array_equal(m.actuator_ctrlrange, [[-7.5, 7.5]] * 2)
    np.testing.assert_array_equal(m.actuator_forcerange, [[-7.5, 7.5]] * 2)
    exact = export_mjcf.model(p, torque_max=7.5)
    for f in ("body_mass", "body_inertia", "body_ipos", "body_pos", "geom_size", "geom_pos",
              "dof_armature", "actuator_ctrlrange"):  # fmt: skip
        np.testing.assert_array_equal(getattr(m, f), getattr(exact, f), err_msg=f)


def test_the_robot_file_names_carry_and_attach_without_warnings(tmp_path, monkeypatch):
    """Names from the robot, two casters, the motor line as numerics, default classes; the
    robot file (no option of its own) attaches to another scene with no warning and no
    MUJOCO_LOG.TXT in the current folder, and float32 fields are written as their
    decimals."""
    import warnings

    monkeypatch.chdir(tmp_path)
    joints = {"left": "wheel_left_joint", "right": "wheel_right_joint"}
    text = export_mjcf.robot_xml(
        P, name="tb", wheel_joints=joints, casters=[(-0.177, 0.1), (-0.177, -0.1)],
        motor=(1.5, 6.0), torque_max=1.2, com_z=0.15,
    )  # fmt: skip
    assert "<option" not in text and "floor" not in text and "00000" not in text
    assert 'model="tb"' in text and 'class="wheel"' in text and 'class="motor"' in text
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        scene = mujoco.MjSpec()
        scene.option.timestep = 0.005
        robot = mujoco.MjSpec.from_string(text)
        scene.worldbody.add_frame().attach_body(robot.body("chassis"), "r_", "")
        m = scene.compile()
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    assert m.opt.timestep == 0.005 and m.nu == 2 and m.actuator("r_wheel_right_joint")
    assert m.actuator(0).trnid[0] == m.joint("r_wheel_right_joint").id  # tau_r first
    own = mujoco.MjModel.from_xml_string(text)
    np.testing.assert_array_equal(own.numeric("stall_torque").data, [1.5])
    np.testing.assert_array_equal(own.numeric("no_load_speed").data, [6.0])
    np.testing.assert_array_equal(own.geom("caster1").pos, [-0.177, -0.1, 0.04 - 0.096])
    np.testing.assert_array_equal(own.actuator_forcerange, [[-1.2, 1.2]] * 2)
    d = mujoco.MjData(own)
    mujoco.mj_forward(own, d)
    z = (own.body_mass @ d.xipos[:, 2]) / own.body_mass.sum()
    assert z == pytest.approx(0.15, abs=1e-12)  # the robot's COM height, wheels included
    assert 'size="0.096"' in text and float(np.float32(0.096)) != 0.096  # r: float32
    with pytest.raises(ValueError, match="unknown MJCF option"):
        export_mjcf.robot_xml(P, caster=[(-0.2, 0.0)])
    with pytest.raises(ValueError, match="collinear|casters must be finite"):
        export_mjcf.robot_xml(P, casters=[(0.0, 0.1)])


def test_the_export_command_writes_robot_and_scene(tmp_path, capsys, monkeypatch):
    """--robot keeps the file's name, caster and torque limit; the scene file includes the
    robot file and loads with its floor; --gains of a run tuned with --robot reads the
    run's robot record."""
    from tuning.cli import main
    from tuning.tuners.scenarios import robot_record
    from wmr_jax.model import robot as R

    monkeypatch.chdir(tmp_path)
    root = __import__("pathlib").Path(__file__).resolve().parents[1]
    r70 = str(root / "examples" / "robot_70kg.toml")
    assert main(["export", "--format", "mjcf", "--robot", r70, "--out", "robot.xml"]) == 0
    assert "robot_scene.xml" in capsys.readouterr().out
    m = mujoco.MjModel.from_xml_path(str(tmp_path / "robot_scene.xml"))
    robot = R.load(r70)
    assert mujoco.mj_getTotalmass(m) == pytest.approx(float(robot.params.m), rel=1e-12)
    assert m.geom("floor") and m.opt.timestep == 0.01
    assert m.actuator_forcerange[0, 1] == 6.0  # the file's [limits] torque_max
    assert m.geom("caster").pos[0] == -0.45  # the file's caster_x
    gains = tmp_path / "gains.json"
    wmr_jax.io.save_gains(gains, wmr_jax.gains(), controller="smctd", td=0.1,
                          robot=robot_record(robot))  # fmt: skip
    assert main(["export", "--format", "mjcf", "--gains", str(gains), "--torque-max", "3"]) == 0
    m = mujoco.MjModel.from_xml_string(capsys.readouterr().out)
    assert mujoco.mj_getTotalmass(m) == pytest.approx(float(robot.params.m), rel=1e-12)
    assert m.actuator_forcerange[0, 1] == 3.0
    assert m.names.split(b"\0")[0].decode() == robot.name
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    err = one_line_error(capsys, ["export", "--format", "mjcf"])
    assert "--gains or --robot" in err


def test_the_robot_file_keys_reach_the_export(tmp_path, capsys):
    """casters, com_z, wheel_joints and the motor line of a robot file."""
    from tuning.cli import main

    root = __import__("pathlib").Path(__file__).resolve().parents[1]
    text = (root / "examples" / "robot_20kg.toml").read_text()
    text = text.replace("caster_x = -0.30", "casters = [[-0.3, 0.1], [-0.3, -0.1]]")
    text = text.replace(
        "[robot]", '[robot]\ncom_z = 0.2\nwheel_joints = {left = "l_j", right = "r_j"}'
    )
    path = tmp_path / "two_casters.toml"
    path.write_text(text + "\n[limits]\nstall_torque = 4.0\nno_load_speed = 12.0\n")
    assert main(["export", "--format", "mjcf", "--robot", str(path)]) == 0
    m = mujoco.MjModel.from_xml_string(capsys.readouterr().out)
    assert [m.actuator(i).name for i in range(2)] == ["r_j", "l_j"]
    np.testing.assert_array_equal(m.geom("caster1").pos[:2], [-0.3, -0.1])
    assert m.numeric("stall_torque").data[0] == 4.0 and m.nnumeric == 2
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    assert (m.body_mass @ d.xipos[:, 2]) / m.body_mass.sum() == pytest.approx(0.2, abs=1e-12)


def test_the_cli_names_the_extra_without_mujoco(monkeypatch, capsys):
    hide_mujoco(monkeypatch)
    err = one_line_error(capsys, ["stress", "--engine", "mujoco", "--scenarios", "1"])
    assert 'pip install "wmr-jax[mujoco]"' in err
    err = one_line_error(
        capsys, ["export", "--format", "mjcf", "--robot", "examples/robot_20kg.toml"]
    )
    assert 'MJCF export needs MuJoCo: pip install "wmr-jax[mujoco]"' in err


def _open_loop(tau, t_final):
    """P, phi and the wheel angles at every td under the constant torques ``tau`` from rest
    at the origin, in MuJoCo and in the reduced model (float64), and MuJoCo's rolling
    speed over r x the wheels' mean rate at the end (its contact slip)."""
    n = round(t_final / TD)
    plant = Plant(P, _host(nominal()), TD, 10)
    plant.reset(np.zeros(5), np.zeros(2))
    qs = [plant.observe()[0]]
    for _ in range(n):
        assert plant.advance(tau) is None
        qs.append(plant.observe()[0])
    d = plant.d
    roll = np.hypot(d.qvel[0], d.qvel[1]) / (float(P.r) * (d.qvel[6] + d.qvel[7]) / 2)
    with jax.enable_x64(True):
        r = wmr_jax.simulate_open_loop(P, np.tile(tau, (n, 1)), TD, substeps=10)
        return np.array(qs), np.asarray(r.q), roll


@pytest.mark.slow  # 30 s: the reduced model's open loop compiles in float64
def test_the_same_torques_move_both_engines_alike():
    """3 s from rest. Straight (0.5, 0.5) N m: 0.76 m; MuJoCo's soft tyre contacts roll at
    0.998 x r thd (each tyre sinks ~0.3 mm: measured 0.9978), so P lags by 0.23 mm
    (bound 1 mm) and the heading stays 0. Turn (1.0, 0.3) N m: 0.67 m on an arc through
    2.7 rad; measured 14 mm and 11 mrad apart at most (bound 30 mm, 25 mrad: under 1 % of
    the angle turned), the yaw rate 0.2 % under the reduced model's."""
    mj, red, roll = _open_loop((0.5, 0.5), 3.0)
    assert red[-1, 0] > 0.7
    assert 0.99 < roll < 1.0  # slips: slower than rolling, by under 1 %
    assert np.max(np.hypot(*(mj[:, :2] - red[:, :2]).T)) < 1e-3
    assert np.max(np.abs(mj[:, 2])) < 1e-9
    mj, red, _ = _open_loop((1.0, 0.3), 3.0)
    assert red[-1, 2] > 2.5
    assert np.max(np.hypot(*(mj[:, :2] - red[:, :2]).T)) < 30e-3
    assert np.max(np.abs(mj[:, 2] - red[:, 2])) < 25e-3 < 0.01 * red[-1, 2]


def test_delay_and_lag_reach_the_wheels_as_the_reduced_model_writes_them():
    """The applied torque after one interval from rest: the previous command (0) for the
    delay, then the lag towards the new one, as wmr_jax.model.actuator.response writes it;
    each physics step's torque is that response's mean over the step."""
    from wmr_jax.model.actuator import Actuator, response

    sc = _host(nominal())
    u = np.array([0.8, -0.4])
    for delay, lag in ((0.02, 0.03), (0.0, 0.001), (0.05, 0.0)):
        act = sc.actuator._replace(delay=np.float64(delay), tau_lag=np.float64(lag))
        plant = Plant(P, sc._replace(actuator=act), TD, 10)
        plant.reset(np.zeros(5), np.zeros(2))
        assert plant.advance(u) is None
        with jax.enable_x64(True):
            a = Actuator.make(delay, lag)
            want = np.asarray(response(a, u, np.zeros(2), TD - delay))
            h = plant.m.opt.timestep  # the last step's: from TD - h to TD
            s_mid = TD - delay - h + np.linspace(0, h, 2001)[:, None]
            last = np.mean(np.asarray(response(a, u, np.zeros(2), s_mid)), axis=0)
        np.testing.assert_allclose(plant.applied, want, rtol=1e-12)
        np.testing.assert_allclose(plant.d.actuator_force, last, rtol=1e-6)


def test_payload_bodies_switch_on_and_off():
    sc = _host(nominal())
    pl = sc.payload._replace(
        mass=sc.payload.mass.copy(), t_on=sc.payload.t_on.copy(), t_off=sc.payload.t_off.copy()
    )
    pl.mass[:2], pl.t_on[:2], pl.t_off[:2] = (6.0, 3.0), (0.0, 0.35), (np.inf, 0.55)
    plant = Plant(P, sc._replace(payload=pl), TD, 10)
    plant.reset(np.zeros(5), np.zeros(2))
    seen = []
    for _ in range(7):
        assert plant.advance((0.2, 0.2)) is None
        seen.append(mujoco.mj_getTotalmass(plant.m) - float(P.m))
    np.testing.assert_allclose(seen, [6, 6, 6, 9, 9, 6, 6], atol=1e-9)  # during (0.35, 0.55)
    assert plant.m.body_subtreemass[0] == pytest.approx(float(P.m) + 6.0)


@pytest.mark.slow
def test_the_closed_loops_agree_on_the_default_gains():
    """Default gains, 5 s of the circle, 6 scenarios of the paper distribution with the
    drive's delay and lag ranges but no slip events (MuJoCo has no slip model of its own
    but its contact): measured MuJoCo / reduced 0.91-1.38 per scenario, TV 0.9-1.7x;
    bounds 0.6-1.7 per scenario and 0.8-1.25 on the mean. A run whose error leaves the
    bound is reported as diverged, not as an error."""
    from tuning.autotune import Scenarios
    from wmr_jax.model import distributions as D

    pr = wmr_jax.Problem.build(t_final=5.0, sat="hard")
    dist = D.Distribution(t_final=5.0, slip_prob=0.0, delay=(0, 0.03), tau_lag=(0, 0.03))
    test = Scenarios(dist, n_train=16, n_heldout=32, n_test=6, seed=0).batches(5.0)[2]
    r = MC.evaluate(pr, wmr_jax.gains(), test)
    m, st = wmr_jax.evaluate(pr, wmr_jax.gains(), test, actuator=True)
    assert np.all(r["status"] == 0) and np.all(np.asarray(st) == 0), r["reason"]
    ratio = r["avg_path_err_mm"] / np.asarray(m["avg_path_err_mm"], float)
    assert np.all((ratio > 0.6) & (ratio < 1.7)), ratio
    assert 0.8 < np.mean(r["avg_path_err_mm"]) / np.mean(m["avg_path_err_mm"]) < 1.25
    tight = wmr_jax.Problem.build(t_final=5.0, sat="hard", div_bound=1e-3)
    out = MC.closed_loop(tight, wmr_jax.gains(), *MC.scenario_at(test, 0))
    assert out["status"] == 2 and out["reason"] == "error above bound" and out["t_fail"] < 5


@pytest.mark.parametrize("where", ["ahead", "beside"])
def test_a_robot_that_falls_over_is_tipped(where):
    """30 kg ahead of Drishti's axle (its only caster is behind) pitches it onto its nose;
    30 kg 0.6 m to its left rolls it over the left wheel: both end TIPPED ("fell")."""
    from wmr_jax.simulation.status import TIPPED

    sc = _host(nominal())
    pl = sc.payload._replace(mass=sc.payload.mass.copy(), px=sc.payload.px.copy(),
                             py=sc.payload.py.copy(), t_off=sc.payload.t_off.copy())  # fmt: skip
    pl.mass[0], pl.t_off[0] = 30.0, np.inf
    pl.px[0], pl.py[0] = (0.3, 0.0) if where == "ahead" else (0.0, 0.6)
    plant = Plant(P, sc._replace(payload=pl), TD, 10)
    plant.reset(np.zeros(5), np.zeros(2), settle_s=0.0)
    for _ in range(30):
        bad = plant.advance((0.0, 0.0))
        if bad is not None:
            break
    assert bad is not None and bad[0] == TIPPED and bad[1].startswith("fell"), bad
    plant = Plant(P, sc, TD, 10)  # no payload: it stands
    plant.reset(np.zeros(5), np.zeros(2))
    assert all(plant.advance((0.0, 0.0)) is None for _ in range(10))


def test_the_agreement_band_and_its_flags():
    from tuning.studies import mujoco_band as B

    mj = {"avg_path_err_mm": np.array([1.0, 2.0, 3.0, 9.0]), "status": np.array([0, 0, 0, 4])}
    red = {"avg_path_err_mm": np.array([1.0, 1.0, 1.0, 1.0]), "status": np.zeros(4, int)}
    b = B.band(mj, red, floor_mm=0.6)  # bound 1.5 x 1 + 0.6 = 2.1 mm
    assert b["outside"] == [2] and b["compared"] == 3
    assert b["worst"] == pytest.approx(3.0 / 2.1)
    point = {"summary": {"tuned": {"diverged": 1}}, "band": {"tuned": b},
             "diverged_reasons": {"tuned": ["fell: roll 0.40 rad, pitch 0.01 rad"]}}  # fmt: skip
    why = B.verdict(point, "tuned")
    assert len(why) == 2 and "fell or diverged" in why[0] and "outside the agreement" in why[1]


@pytest.mark.slow  # about 30 s: the reduced model's programs compile
def test_the_check_reports_statuses_band_and_flags():
    from tuning.autotune import Scenarios
    from tuning.studies import stress as ST
    from wmr_jax.model import distributions as D

    pr = wmr_jax.Problem.build(t_final=3.0, sat="hard")
    dist = D.Distribution(t_final=3.0, slip_prob=0.0)
    test = Scenarios(dist, n_train=16, n_heldout=32, n_test=2, seed=0).batches(3.0)[2]
    g = wmr_jax.gains()
    from tuning.cli.stress import _support_model

    rep = MC.run(pr, {"default": g, "tuned": g._replace(lam=g.lam * 1.5)}, test,
                 (ST.Stress("none"),), support=_support_model(None))  # fmt: skip
    p = rep["points"][0]
    agree = p["support"]["tuned"]["agreement"]
    assert sum(p["support"]["tuned"]["status_counts"].values()) == 2
    assert set(agree) == {"both", "reduced_only", "mujoco_only"}
    tips = [ln for ln in MC.table(rep).splitlines() if ln.startswith("  tipped (tuned")]
    assert len(tips) == 1 and ("no scenario" in tips[0] or "at none: both engines" in tips[0])
    assert set(p["status_counts"]) == {"default", "tuned"}
    assert sum(p["status_counts"]["tuned"].values()) == 2
    assert rep["floor_mm"]["tuned"] > 0 and p["band"]["tuned"]["compared"] <= 2
    assert "band" in MC.table(rep) and "agreement band" in MC.table(rep)
