"""Monte-Carlo studies: chunked = unchunked, resume = uninterrupted (bit for bit, at the
same block size), sharded over 4 devices = 1 device at block 2 (bit for bit; not in general
at wider blocks, see docs/distributed.md), run directories locked and identified, bad input
exits 2, statistics exclude and count diverged scenarios; the JAX closed loop against an
independent NumPy implementation."""

from __future__ import annotations

import dataclasses
import json
import os
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import python_json, run_cli

import wmr_jax
from tuning.store.files import load_npz
from tuning.studies import mc_outputs
from tuning.studies import montecarlo as MC
from wmr_jax.model import distributions as TS

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DTYPE = "float64" if jax.config.jax_enable_x64 else "float32"
# short horizon, strong perturbations so that the scenarios differ visibly
DIST = TS.Distribution(t_final=1.5, slip_prob=1.0, step_prob=1.0)


def study(n=6, chunk=4, **kw):
    kw = {"t_final": 1.5, "dist": DIST, "dtype": DTYPE, "block": 2, **kw}
    return MC.Study(n=n, chunk=chunk, **kw)


def run(s, out=None, **kw):
    kw = {"progress": False, "sens_n": 0, "plots": False, **kw}
    return MC.run_study(s, out, **kw)


@pytest.fixture(scope="module")
def chunked(tmp_path_factory):
    """n = 6 in chunks of 4 (the last one padded), written to a directory."""
    d = str(tmp_path_factory.mktemp("mc") / "chunked")
    summary = run(study(), d)
    return d, summary, load_npz(os.path.join(d, "scenarios.npz"))


# ------------------------------------------------------------------------ sampling
def test_indexed_sampler_depends_on_the_index_only():
    key = jax.random.PRNGKey(3)
    (_, sc_a), tab_a = TS.sample(DIST, key, jnp.arange(2, 5))
    (_, sc_b), tab_b = TS.sample(DIST, key, jnp.arange(0, 7))
    for k in tab_a:
        np.testing.assert_array_equal(tab_a[k], tab_b[k][2:5])
    same = jax.tree_util.tree_map(lambda a, b: bool(np.array_equal(a, b[2:5])), sc_a, sc_b)
    assert all(jax.tree_util.tree_leaves(same))
    # and scenarios differ from one index to the next
    assert len(np.unique(np.asarray(tab_b["payload_mass"]))) == 7
    # drawn in blocks of DRAW_BLOCK (the last padded): a draw across a block boundary
    # is the draw of each index alone, and inside a trace (one program of its own size)
    n = TS.DRAW_BLOCK + 3
    (_, sc_c), tab_c = TS.sample(DIST, key, jnp.arange(n))
    (_, sc_t), tab_t = jax.jit(lambda i: TS.sample(DIST, key, i))(jnp.arange(n))
    for k in tab_a:
        np.testing.assert_array_equal(tab_c[k][2:5], tab_a[k])
        np.testing.assert_array_equal(tab_c[k], tab_t[k])
    assert np.shape(tab_c["payload_mass"]) == (n,)
    same = jax.tree_util.tree_map(lambda a, b: bool(np.array_equal(a, b)), sc_c, sc_t)
    assert all(jax.tree_util.tree_leaves(same))


def test_shift_moves_the_carried_payload_and_wheel_radius():
    b, tab = TS.sample(DIST, jax.random.PRNGKey(0), 3)
    p, sc = b
    p2, sc2 = TS.shift(b, mass=1.0, px=0.1, py=-0.05, r=0.002)
    np.testing.assert_allclose(sc2.payload.mass[:, 0] - sc.payload.mass[:, 0], 1.0, rtol=1e-6)
    np.testing.assert_allclose(sc2.payload.px[:, :2] - sc.payload.px[:, :2], 0.1, rtol=1e-5)
    np.testing.assert_allclose(sc2.payload.py[:, 0] - sc.payload.py[:, 0], -0.05, rtol=1e-5)
    np.testing.assert_allclose(p2.r - p.r, 0.002, rtol=1e-4)
    np.testing.assert_array_equal(sc2.payload.mass[:, 2:], sc.payload.mass[:, 2:])


# ---------------------------------------------------------------------- statistics
def test_summary_excludes_and_counts_diverged():
    res = {
        "status": np.array([0, 0, 1, 0, 2]),
        "avg_path_err_mm": np.array([1.0, 2.0, 1e9, 3.0, 1e9]),
        "max_path_err_mm": np.array([2.0, 4.0, 1e9, 6.0, 1e9]),
    }
    s = mc_outputs.summarize(res)
    assert (s["n"], s["diverged"], s["nonfinite"], s["error_bound"]) == (5, 2, 1, 1)
    assert s["avg_path_err_mm"]["mean"] == pytest.approx(2.0)
    assert s["max_path_err_mm"]["median"] == pytest.approx(4.0)
    assert s["max_path_err_mm"]["max"] == pytest.approx(6.0)
    assert s["avg_path_err_mm"]["p95"] == pytest.approx(np.percentile([1.0, 2.0, 3.0], 95))
    assert s["max_path_err_mm"]["p99"] == pytest.approx(np.percentile([2.0, 4.0, 6.0], 99))
    assert list(mc_outputs.worst_indices(res, 3)) == [2, 4, 3]
    all_div = mc_outputs.summarize({**res, "status": np.ones(5, int)})
    assert all_div["diverged"] == 5 and all_div["avg_path_err_mm"]["mean"] is None


def test_status_fractions_of_every_failure_with_wilson_intervals(tmp_path):
    """Each failure status' fraction of a synthetic status array (the codes the closed
    loop will give once tip-over and traction are in it): the count, count / n and the
    Wilson interval of that count; diverged = non-finite + error bound; "failed" every
    code but OK; the printed table and the bar figure of them."""
    from wmr_jax.simulation.status import Status
    from wmr_jax.simulation.summary import status_fractions, wilson

    codes = [Status.OK] * 9 + [Status.NONFINITE, Status.ERROR_BOUND, Status.ERROR_BOUND]
    codes += [Status.UNSIMULATED, Status.TIPPED, Status.TIPPED, Status.TRACTION]
    status = np.array([int(c) for c in codes])  # n = 16
    want = {"tipped": 2, "traction": 1, "diverged": 3, "unsimulated": 1, "failed": 7}
    fr = status_fractions(status)
    assert set(fr) == set(want)
    for k, c in want.items():
        assert fr[k] == {"count": c, "fraction": c / 16, "ci95": wilson(c, 16)}, k
    res = {"status": status, "avg_path_err_mm": np.ones(16), "max_path_err_mm": np.ones(16)}
    s = mc_outputs.summarize(res)
    assert s["status_fractions"] == fr and s["diverged"] == 7  # the old key: every non-OK
    assert s["status_counts"] == {"ok": 9, "non-finite state": 1, "error above bound": 2,
                                  "effect beyond spec.slots, not simulated": 1,
                                  "tipped over": 2, "lost traction": 1}  # fmt: skip
    lines = mc_outputs.fraction_lines(fr)
    assert lines[1].split()[:3] == ["tipped", "2", "0.1250"]
    assert lines[1].endswith(f"{wilson(2, 16)[0]:.4f}-{wilson(2, 16)[1]:.4f}")
    assert status_fractions(np.zeros(0, int))["tipped"] == {"count": 0, "fraction": None,
                                                            "ci95": None}  # fmt: skip
    mc_outputs._plot_status(str(tmp_path / "status.png"), res)
    assert (tmp_path / "status.png").stat().st_size > 0


def test_stress_status_lines_name_each_failure_fraction():
    from tuning.studies.stress import status_lines
    from wmr_jax.simulation.summary import status_fractions

    ok = {"stress": {"name": "none"}, "status_fractions": {"tuned": status_fractions([0, 0])}}
    assert status_lines({"points": [ok]}) == [
        "status: no scenario tipped, lost traction, diverged or went unsimulated"
    ]
    bad = {"stress": {"name": "delay 50 ms"},
           "status_fractions": {"tuned": status_fractions([0, 4, 5, 1])}}  # fmt: skip
    (line,) = status_lines({"points": [ok, bad]})
    assert line.startswith("  status at delay 50 ms, tuned: tipped 1 (25.0 %")
    assert "lost" not in line and "traction 1" in line and "diverged 1" in line
    assert "unsimulated" not in line


@pytest.mark.slow
def test_studies_of_other_gains_and_seeds_share_one_compiled_program(compiles):
    """Gains, seed and problem are arguments of the chunk and sensitivity programs: a
    study of other gains and another seed compiles neither again, and each study gives
    the numbers of its own first run."""
    from tuning.studies import mc_program

    tuned = wmr_jax.gains()._replace(lam=wmr_jax.gains().lam * 1.5)
    b = study(n=4, chunk=4, t_final=1.3, gains=MC.gains_tuple(tuned), seed=5)
    mc_program._EXECUTABLES.clear()
    compiles.clear()
    fresh = run(b, sens_n=4)
    other = run(study(n=4, chunk=4, t_final=1.3), sens_n=4)
    again = run(b, sens_n=4)
    assert compiles["jit(local)"] == 1 and compiles["jit(_mean_err)"] == 1, compiles
    assert other["timing"]["compile_s"] < 0.5 * fresh["timing"]["compile_s"]
    for k in ("avg_path_err_mm", "max_path_err_mm", "sensitivity"):
        assert again[k] == fresh[k], k
        assert other[k] != fresh[k], k  # other gains and scenarios: other numbers


@pytest.mark.slow
# ------------------------------------------------------------------ chunk / resume
def test_chunked_equals_unchunked(chunked, tmp_path):
    _, s_chunked, r_chunked = chunked
    d = str(tmp_path / "one")
    s_one = run(study(chunk=64), d)
    r_one = load_npz(os.path.join(d, "scenarios.npz"))
    assert s_one["timing"]["chunks_computed"] == 1 and s_chunked["timing"]["chunks_computed"] == 2
    np.testing.assert_array_equal(r_chunked["index"], np.arange(6))
    for k in r_one:
        np.testing.assert_array_equal(r_chunked[k], r_one[k], err_msg=k)
    for k in ("avg_path_err_mm", "max_path_err_mm", "diverged"):
        assert s_one[k] == s_chunked[k]
    assert len(np.unique(r_chunked["avg_path_err_mm"])) == 6  # the scenarios differ


@pytest.mark.slow
def test_resume_equals_uninterrupted(chunked, tmp_path):
    d_full, s_full, r_full = chunked
    d = str(tmp_path / "killed")
    assert run(study(), d, stop_after=1) is None  # "killed" after one chunk
    assert sorted(os.listdir(os.path.join(d, "chunks"))) == ["chunk_000000.npz"]
    with pytest.raises(ValueError, match="--resume"):
        run(study(), d)  # no silent overwrite
    with pytest.raises(ValueError, match="differs in: seed"):
        run(study(seed=1), d, resume=True)
    s = run(study(), d, resume=True)
    assert s["timing"]["chunks_computed"] == 1
    r = load_npz(os.path.join(d, "scenarios.npz"))
    assert set(r) == set(r_full)
    for k in r:
        np.testing.assert_array_equal(r[k], r_full[k], err_msg=k)
    with (
        open(os.path.join(d, "summary.json")) as f1,
        open(os.path.join(d_full, "summary.json")) as f2,
    ):
        assert json.load(f1) == json.load(f2)
    # a chunk of another study (e.g. copied in) is recomputed, never mixed in
    other = str(tmp_path / "other")
    run(study(seed=1), other)
    import shutil

    d2 = str(tmp_path / "mixed")
    assert run(study(), d2, stop_after=1) is None
    shutil.copy(os.path.join(other, "chunks", "chunk_000001.npz"), os.path.join(d2, "chunks"))
    s2 = run(study(), d2, resume=True)
    assert s2["timing"]["chunks_computed"] == 1  # the foreign chunk was redone
    r2 = load_npz(os.path.join(d2, "scenarios.npz"))
    np.testing.assert_array_equal(r2["avg_path_err_mm"], r_full["avg_path_err_mm"])
    # a finished study resumes without computing anything
    assert run(study(), d, resume=True)["timing"]["chunks_computed"] == 0


def test_chunk_files_are_plain_npz(chunked):
    d, _, _ = chunked
    z = load_npz(os.path.join(d, "chunks", "chunk_000001.npz"))  # allow_pickle=False
    assert z["index"].tolist() == [4, 5] and z["status"].dtype.kind == "i"
    assert all(v.dtype != object for v in z.values())
    run_json = json.load(open(os.path.join(d, "run.json")))
    assert str(z["identity"]) == run_json["identity"] and run_json["kind"] == "montecarlo"
    header = open(os.path.join(d, "scenarios.csv")).readline().strip().split(",")
    assert header[:3] == ["index", "status", "t_fail"] and "param_payload_mass" in header


# ---------------------------------------------------------------------- sharding
SHARD_SCRIPT = textwrap.dedent("""
    import json, sys
    import jax, numpy as np
    from tuning.studies import montecarlo as MC
    import wmr_jax
    assert len(jax.devices()) == 4, jax.devices()
    dist = wmr_jax.Distribution(t_final=1.5, slip_prob=1.0, step_prob=1.0)
    s = MC.Study(n=16, chunk=8, block=2, t_final=1.5, dist=dist, dtype="float32")
    out = {}
    for name, devs, size in (("one", jax.devices()[:1], 16), ("four", jax.devices(), 8)):
        mesh = MC.mesh_for(devs)
        prob, fn, _ = MC.compile_chunk(s, mesh, size)
        parts = [MC.run_chunk(fn, start, size, 2, mesh) for start in range(0, 16, size)]
        out[name] = {k: np.concatenate([p[k] for p in parts]).tolist()
                     for k in ("avg_path_err_mm", "max_path_err_mm", "status", "index")}
        out[name + "_sharding"] = str(fn(MC.index_array(0, size, 2, mesh))["status"].sharding)
    print(json.dumps(out))
""")


@pytest.mark.slow
def test_sharded_over_four_host_devices_equals_one_device():
    env = dict(
        os.environ,
        XLA_FLAGS="--xla_force_host_platform_device_count=4",
        JAX_ENABLE_X64="0",
        JAX_PLATFORMS="cpu",
    )
    out = python_json(SHARD_SCRIPT, cwd=ROOT, env=env, timeout=600)
    assert "'s': 4" in out["four_sharding"], out["four_sharding"]
    assert out["one"]["index"] == list(range(16))
    for k in ("avg_path_err_mm", "max_path_err_mm", "status"):
        assert out["one"][k] == out["four"][k], k  # bitwise identical
    assert len(set(out["one"]["avg_path_err_mm"])) == 16


# ------------------------------------------------------------------------- CLI
@pytest.mark.parametrize(
    "argv, words",
    [
        (["--n", "0"], "--n must be >= 1"),
        (["--n", "5", "--chunk", "-3"], "--chunk must be >= 1"),
        (["--n", "5", "--chunk", "0"], "--chunk must be >= 1"),
        (["--n", "five"], "--n must be an integer"),
        (["--n", "5", "--resume"], "resume needs an output directory"),
        (["--n", "5000000000"], "exceed the sampler's range"),
        (["--n", "4000000000", "--t-final", "1"], "GiB for its results"),
        (["--n", "5", "--seed", "1180591620717411303424"], "--seed must be <="),
        (["--n", "5", "--td", "1e-9", "--t-final", "1"], "control steps exceeds"),
        (["--n", "5", "--gains", "/nonexistent/gains.json"], "cannot read gains file"),
    ],
)
def test_cli_bad_arguments_exit_2_with_one_line(argv, words, capsys):
    rc, out, err = run_cli(["montecarlo", *argv], capsys)
    assert rc == 2 and out == ""
    assert len(err.strip().splitlines()) == 1, err
    assert words in err


@pytest.mark.parametrize(
    "text, words",
    [
        ("payload_mas = [0.0, 1.0]\n", "unknown key 'payload_mas'; did you mean payload_mass"),
        ("[distribution]\nwarp_drive = 1\n", "unknown key 'warp_drive'"),
        ("payload_mass = [0.0, \n", "not valid TOML"),
        ("payload_mass = 5\n", "payload_mass must be a finite (lo, hi) pair"),
        ('payload_mass = ["a", 2]\n', "payload_mass must be a finite (lo, hi) pair (kg)"),
        ("slip_prob = 2.0\n", "slip_prob must be in [0, 1]"),
        ('step_prob = "abc"\n', "step_prob must be a number (-)"),
        ('t_final = "abc"\n', "t_final must be a number (s)"),
        ("distribution = 5\n", "must be a table of keys"),
        ("encoders = 1\n", "encoders must be true or false"),
        ("base = 3\n", "base must be one of 'paper', 'none'"),
    ],
)
def test_cli_bad_distribution_exits_2(text, words, tmp_path, capsys):
    f = tmp_path / "dist.toml"
    f.write_text(text)
    rc, out, err = run_cli(["montecarlo", "--n", "4", "--dist", str(f)], capsys)
    assert rc == 2 and out == ""
    assert len(err.strip().splitlines()) == 1, err
    assert words in err


def test_cli_missing_distribution_file(tmp_path, capsys):
    rc, _, err = run_cli(["montecarlo", "--n", "4", "--dist", str(tmp_path / "nope.toml")], capsys)
    assert rc == 2 and "cannot read distribution file" in err


@pytest.mark.slow
def test_cli_full_study_json_files_plots_sensitivity(tmp_path, capsys):
    """End to end: JSON keys, files, plots, and the sensitivity against finite differences."""
    d = tmp_path / "study"
    toml = tmp_path / "dist.toml"
    toml.write_text(
        "[distribution]\nslip_prob = 1.0\nstep_prob = 1.0\npayload_mass = [0.0, 12.0]\n"
    )
    rc, out, err = run_cli(
        [
            "montecarlo",
            "--n",
            "12",
            "--chunk",
            "8",
            "--t-final",
            "3",
            "--dist",
            str(toml),
            "--sens-n",
            "6",
            "--out",
            str(d),
            "--json",
        ],
        capsys,
    )
    assert rc == 0, err
    s = json.loads(out)
    for k in ("n", "diverged", "divergence_rate_ci95", "avg_path_err_mm", "max_path_err_mm"):
        assert k in s
    fr = s["status_fractions"]
    assert fr["failed"]["count"] == s["diverged"] and sum(s["status_counts"].values()) == 12
    assert fr["failed"]["ci95"] == pytest.approx(s["divergence_rate_ci95"])
    a = s["avg_path_err_mm"]
    assert s["n"] == 12 and 0 < a["mean"] <= a["max"]
    assert a["mean_ci95"][0] < a["mean"] < a["mean_ci95"][1] and a["cvar"] >= a["mean"]
    assert "montecarlo [" in err  # progress on stderr
    for f in (
        "summary.json",
        "run.json",
        "scenarios.npz",
        "scenarios.csv",
        "errors.png",
        "error_vs_payload.png",
        "worst_paths.png",
        "status.png",
    ):
        assert (d / f).stat().st_size > 0, f
    sens = s["sensitivity"]
    assert sens["n"] == 6 and all(np.isfinite(sens[k]) for k in MC.SENS_PARAMS)
    # finite difference of the same mean w.r.t. the payload mass and the wheel radius
    st = MC.Study(
        n=12,
        chunk=8,
        t_final=3.0,
        dtype=DTYPE,
        dist=dataclasses.replace(TS.from_toml(str(toml)), t_final=3.0),
    )
    prob = MC.StudyProblem(st)
    res = load_npz(str(d / "scenarios.npz"))
    idx = TS.index_array(res["index"][res["status"] == 0][:6])
    batch, _ = prob.sample(idx)
    f = jax.jit(
        lambda dm, dr: jnp.mean(prob.run(TS.shift(batch, mass=dm, r=dr)).metrics["avg_path_err_mm"])
    )
    for name, h, args in (
        ("payload_mass_kg", 0.5, lambda e: (e, 0.0)),
        ("wheel_radius_m", 2e-4, lambda e: (0.0, e)),
    ):
        fd = (float(f(*args(h))) - float(f(*args(-h)))) / (2 * h)
        assert sens[name] == pytest.approx(fd, rel=0.2, abs=0.02 * abs(fd) + 1e-3), name


@pytest.mark.slow
# ------------------------------------------------------- independent NumPy closed loop
def test_jax_closed_loop_agrees_with_plain_numpy_implementation(x64):
    """benchmarks/numpy_reference.py shares no code with wmr_jax: payload items, a slip
    and a skid event, friction, encoder quantisation and torque limits, 3 s of SMC-TD."""
    import numpy_reference as NR  # tests/numpy_reference.py

    sc = wmr_jax.model.scenario.experiment(2, 3.0)
    sc = sc._replace(
        sensing=sc.sensing._replace(
            noise_q=jnp.zeros_like(sc.sensing.noise_q), noise_qd=jnp.zeros_like(sc.sensing.noise_qd)
        ),
        skid=sc.skid._replace(
            t0=sc.skid.t0.at[0].set(1.0),
            dur=sc.skid.dur.at[0].set(0.8),
            v=sc.skid.v.at[0].set(0.05),
        ),
        tau_max=jnp.full_like(sc.tau_max, 2.5),
    )
    assert float(jnp.max(sc.slip.kappa_r + sc.slip.kappa_l)) > 0
    nom = wmr_jax.RobotParams.drishti()
    r = wmr_jax.simulate("circle", "smctd", None, sc, t_final=3.0, sat="smooth")
    g = wmr_jax.gains()
    m, status, qs = NR.closed_loop(
        NR.params_dict(nom),
        NR.params_dict(nom),
        {k: np.asarray(getattr(g, k)) for k in g._fields},
        NR.scenario_dict(sc),
        r.ref.t,
        r.ref.q,
        r.ref.qd,
        r.ref.qdd,
        0.1,
        10,
    )
    assert status == int(r.status) == 0
    scale = float(np.max(np.abs(qs)))
    tol = 1e-10  # float64 (x64 fixture)
    np.testing.assert_allclose(np.asarray(r.q), qs, rtol=0, atol=tol * scale)
    assert float(r.metrics["avg_path_err_mm"]) == pytest.approx(m["avg_path_err_mm"], rel=10 * tol)
    assert float(r.metrics["max_path_err_mm"]) == pytest.approx(m["max_path_err_mm"], rel=10 * tol)
    # torque saturation was active at some point (the limit is exercised)
    assert float(jnp.max(jnp.abs(r.tau))) == pytest.approx(2.5)


@pytest.mark.slow
# ------------------------------------------------------ nested checkpointing (hot path)
def test_nested_checkpointed_scan_equals_plain_scan():
    """Long horizons are scanned in sqrt(N) blocks (the last one padded with masked
    steps): same trajectory, metrics and gradient as the single checkpointed scan."""
    nom = wmr_jax.RobotParams.drishti()
    ref = wmr_jax.paths.get("lawnmower").sample(nom, 5.0, 0.1)  # 50 steps
    sc = wmr_jax.model.scenario.experiment(1, 5.0)

    def make(nest_min=1024):
        spec = wmr_jax.Spec(save=True, nest_min=nest_min)

        def f(lam):
            return wmr_jax.closed_loop(
                wmr_jax.Problem.from_reference(ref, nom, spec),
                nom,
                wmr_jax.gains()._replace(lam=lam),
                sc,
            )

        def loss(lam):
            return f(lam).metrics["avg_path_err_mm"]

        return jax.jit(f), jax.jit(jax.grad(loss))

    lam = wmr_jax.gains().lam * 1.3
    f_plain, g_plain = make()
    r0, d0 = f_plain(lam), g_plain(lam)
    f_nest, g_nest = make(nest_min=16)  # 50 steps -> 7 blocks of 8, 6 masked
    r1, d1 = f_nest(lam), g_nest(lam)
    assert r1.q.shape == r0.q.shape == (51, 5) and r1.tau.shape == (50, 2)
    np.testing.assert_allclose(r1.q, r0.q, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(
        r1.metrics["avg_path_err_mm"], r0.metrics["avg_path_err_mm"], rtol=1e-6
    )
    np.testing.assert_allclose(d1, d0, rtol=1e-4, atol=1e-6 * float(jnp.max(jnp.abs(d0))))
    assert float(jnp.max(jnp.abs(d0))) > 0


@pytest.mark.slow
# ------------------------------------------------------------- exactness (issue 11.3)
def test_per_scenario_results_do_not_depend_on_the_chunk_split(tmp_path):
    """Chunks of 48 vs 16 (3 x 16 blocks vs 1): every scenario bit-identical in float32.
    Before scenarios ran in fixed blocks, vectorising a chunk at another width changed
    the last bits, and the switching law amplified them (6.5e-4 relative on 5 s runs)."""
    dist = TS.Distribution(t_final=5.0)
    a = run(
        MC.Study(n=48, chunk=48, block=16, t_final=5.0, dist=dist, dtype=DTYPE), str(tmp_path / "a")
    )
    b = run(
        MC.Study(n=48, chunk=16, block=16, t_final=5.0, dist=dist, dtype=DTYPE), str(tmp_path / "b")
    )
    ra, rb = (load_npz(str(tmp_path / d / "scenarios.npz")) for d in ("a", "b"))
    assert a["timing"]["chunks_computed"] == 1 and b["timing"]["chunks_computed"] == 3
    for k in MC.METRIC_KEYS + ("status",):
        np.testing.assert_array_equal(ra[k], rb[k], err_msg=k)


# ---------------------------------------------------------- run directories (11.1)
def test_second_run_on_a_locked_directory_exits_2_naming_the_holder(tmp_path, capsys):
    from tuning.store.rundir import RunDir

    d = str(tmp_path / "busy")
    with RunDir(d, "montecarlo", {"x": 1}):
        rc, out, err = run_cli(
            ["montecarlo", "--n", "4", "--t-final", "1", "--out", d, "--no-plots", "--no-progress"],
            capsys,
        )
    assert rc == 2 and out == "" and len(err.strip().splitlines()) == 1
    assert "in use by pid" in err and str(os.getpid()) in err
    assert not os.path.exists(os.path.join(d, "chunks"))  # nothing written by the loser
