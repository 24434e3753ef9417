"""Reliability (issue 26): never destroy what is not ours, never run code from a cache,
never mix results across versions, and the last bad inputs (docs/reliability.md)."""

from __future__ import annotations

import json
import os
import re
import socket
import stat

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import run_cli

import wmr_jax
from tuning.store.files import atomic_write_bytes
from wmr_jax import io


# ------------------------------------------------------------ 1. only regular files replaced
def _special(tmp_path, kind):
    """A path of the given kind (and what must still be true of it afterwards)."""
    p = str(tmp_path / kind)
    if kind == "fifo":
        os.mkfifo(p)
        return p, stat.S_ISFIFO
    if kind == "directory":
        os.mkdir(p)
        return p, stat.S_ISDIR
    if kind == "socket":
        s = socket.socket(socket.AF_UNIX)
        s.bind(p)
        s.close()
        return p, stat.S_ISSOCK
    if kind == "symlink-to-fifo":
        os.mkfifo(p + ".target")
        os.symlink(p + ".target", p)
        return p, stat.S_ISFIFO
    raise AssertionError(kind)


@pytest.mark.parametrize("kind", ["fifo", "directory", "socket", "symlink-to-fifo"])
def test_atomic_write_refuses_anything_but_a_regular_file(tmp_path, kind):
    p, still = _special(tmp_path, kind)
    with pytest.raises(ValueError, match=f"refusing to write '{p}'.*not a regular file"):
        atomic_write_bytes(p, b"text")
    assert still(os.stat(p).st_mode)  # untouched
    assert not [e for e in os.listdir(tmp_path) if e.startswith(".tmp-")]


def test_atomic_write_replaces_a_regular_file_and_creates_a_new_one(tmp_path):
    p = tmp_path / "f.txt"
    atomic_write_bytes(str(p), b"one")
    atomic_write_bytes(str(p), b"two")
    assert p.read_bytes() == b"two"


def test_export_out_to_a_fifo_exits_2_naming_it(tmp_path, capsys):
    g = tmp_path / "g.json"
    io.save_gains(
        g, wmr_jax.gains(lam=2.0, psi=0.3, eps=0.2), controller="smctd", td=0.1, path="circle"
    )
    fifo, _ = _special(tmp_path, "fifo")
    rc, _, err = run_cli(["export", "--gains", str(g), "--out", fifo], capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1 and fifo in err, err
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)


def test_figures_are_written_atomically(tmp_path, monkeypatch):
    """A disk that fills up while a figure is saved leaves the earlier file whole."""
    from matplotlib.figure import Figure

    from tuning.report import plot_losses

    real = Figure.savefig

    def disk_full(self, fname, **kw):
        if isinstance(fname, (str, os.PathLike)):
            with open(fname, "wb") as f:
                f.write(b"\x89PNG trunc")
        else:
            fname.write(b"\x89PNG trunc")
        raise OSError(28, "No space left on device")

    p = tmp_path / "loss.png"
    p.write_bytes(b"old")
    monkeypatch.setattr(Figure, "savefig", disk_full)
    with pytest.raises(OSError, match="No space"):
        plot_losses(str(p), np.array([[0, 1.0, 1.0], [1, 0.5, np.nan]]))
    assert p.read_bytes() == b"old"
    monkeypatch.setattr(Figure, "savefig", real)
    from tuning.store.files import save_figure

    fig = Figure()
    fig.add_subplot().plot([0, 1])
    save_figure(fig, str(p), dpi=20)
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(os.listdir(tmp_path)) == ["loss.png"]


# ------------------------------------------- 2. --force never deletes what is not ours
def test_a_directory_with_foreign_files_is_refused_whatever_the_flags(tmp_path):
    from tuning.store.rundir import RunDir

    d = tmp_path / "thesis"
    d.mkdir()
    (d / "chapter1.tex").write_text("precious")
    (d / "run.json").write_text("{}")  # looks like a run, but holds our user's work too
    for flags in ({}, {"force": True}, {"resume": True}):
        with pytest.raises(ValueError, match="'chapter1.tex', which wmr-jax did not write"):
            RunDir(str(d), "tune", {}, **flags).__enter__()
    assert (d / "chapter1.tex").read_text() == "precious"
    (d / "chunks").mkdir()
    (d / "chunks" / "notes.txt").write_text("mine")
    os.unlink(d / "chapter1.tex")
    with pytest.raises(ValueError, match="chunks/notes.txt"):  # a study's chunks folder
        RunDir(str(d), "montecarlo", {}, force=True).__enter__()
    assert (d / "chunks" / "notes.txt").exists()


def test_montecarlo_force_is_only_the_controller_override(tmp_path, capsys):
    from tuning.store.rundir import RunDir

    smc = tmp_path / "smc.json"
    io.save_gains(smc, wmr_jax.gains(lam=2.0, psi=0.3, eps=0.2), controller="smc", td=0.1)
    base = ["montecarlo", "--n", "1", "--t-final", "0.3", "--gains", str(smc)]
    base += ["--controller", "smctd", "--force", "--no-progress", "--no-plots"]
    thesis = tmp_path / "thesis"
    thesis.mkdir()
    (thesis / "chapter1.tex").write_text("precious")
    rc, _, err = run_cli([*base, "--out", str(thesis)], capsys)
    assert rc == 2 and "chapter1.tex" in err and len(err.strip().splitlines()) == 1, err
    assert (thesis / "chapter1.tex").read_text() == "precious"
    old = tmp_path / "old"
    with RunDir(str(old), "montecarlo", {"n": 7}) as rd:
        atomic_write_bytes(rd.file("summary.json"), b"{}")
    rc, _, err = run_cli([*base, "--out", str(old)], capsys)
    assert rc == 2 and "already holds a run" in err and "--force" not in err, err
    assert (old / "summary.json").read_bytes() == b"{}"  # the earlier study is kept


def test_tune_force_replaces_only_the_projects_own_run(tmp_path):
    from tuning.store.rundir import RunDir

    d = tmp_path / "r"
    with RunDir(str(d), "montecarlo", {"a": 1}) as rd:
        for f in ("summary.json", "errors.png", "chunks/chunk_000000.npz"):
            atomic_write_bytes(rd.file(f), b"x")
    with RunDir(str(d), "tune", {"a": 2}, force=True):  # the old run's manifest names them
        pass
    assert sorted(os.listdir(d)) == [".lock", "run.json"]


# ------------------------------------------------------------ 4. the lock and symlinks
def test_a_lock_symlink_is_refused_and_its_target_kept(tmp_path):
    from tuning.store.rundir import RunDir

    important = tmp_path / "important"
    important.write_text("do not truncate me")
    d = tmp_path / "r"
    d.mkdir()
    os.symlink(important, d / ".lock")
    with pytest.raises(ValueError, match=r"lock file .*\.lock' is a symlink"):
        RunDir(str(d), "tune", {}).__enter__()
    assert important.read_text() == "do not truncate me"


# -------------------------------------------------- 5. no resume across program versions
def test_resume_by_another_version_is_refused_naming_both(tmp_path, monkeypatch):
    from tuning.store import rundir

    d = str(tmp_path / "r")
    with rundir.RunDir(d, "montecarlo", {"n": 3}) as rd:
        here = rd.program
    assert here["version"] == wmr_jax.__version__ and len(here["digest"]) == 16
    for other in ({"version": "9.9.9", "digest": here["digest"]}, dict(here, digest="0" * 16)):
        monkeypatch.setattr(rundir._files, "program_identity", lambda o=other: dict(o))
        with pytest.raises(ValueError, match="--resume") as e:
            rundir.RunDir(d, "montecarlo", {"n": 3}, resume=True).__enter__()
        assert f"wmr-jax {here['version']} (program {here['digest']})" in str(e.value)
        assert f"wmr-jax {other['version']} (program {other['digest']})" in str(e.value)
    monkeypatch.undo()
    with rundir.RunDir(d, "montecarlo", {"n": 3}, resume=True):  # the same program resumes
        pass


def test_the_program_digest_follows_the_source(tmp_path, monkeypatch):
    from tuning.store import files

    monkeypatch.setattr(files, "_PROGRAM", {})
    a = files.program_identity()
    monkeypatch.setattr(files, "_PROGRAM", {})
    monkeypatch.setattr(wmr_jax, "__version__", "9.9.9")
    b = files.program_identity()
    assert a["digest"] == b["digest"] and b["version"] == "9.9.9" != a["version"]


# ---------------------------------------------------------------- 10. run directories
def test_a_corrupt_run_file_does_not_block_force_and_is_named_otherwise(tmp_path):
    from tuning.store.rundir import RunDir

    d = tmp_path / "r"
    d.mkdir()
    (d / "run.json").write_text('{"kind": "tu')
    for flags in ({}, {"resume": True}):
        with pytest.raises(ValueError, match="run.json") as e:
            RunDir(str(d), "tune", {}, **flags).__enter__()
        assert len(str(e.value).splitlines()) == 1
    with RunDir(str(d), "tune", {"a": 1}, force=True) as rd:
        assert io.read_json(rd.file("run.json"))["config"] == {"a": 1}


def test_resume_on_a_missing_directory_is_refused(tmp_path):
    from tuning.store.rundir import RunDir

    d = tmp_path / "typo"
    with pytest.raises(ValueError, match="--resume: run directory .*typo' does not exist"):
        RunDir(str(d), "tune", {}, resume=True).__enter__()
    assert not d.exists()


# ------------------------------------------------------ 3. nothing from the cache runs code
class _Plant:
    """Unpickling this creates the marker file: proof that the store ran a planted pickle."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _traced(x, *, k):
    return {"y": jnp.sin(x) * k, "n": (jnp.sum(x), None)}


def test_a_planted_tree_file_runs_no_code_and_the_run_still_works(tmp_path):
    import pickle

    from wmr_jax.xla import traces

    store, marker = tmp_path / "traces", tmp_path / "MARKER"
    x = jnp.linspace(0.0, 1.0, 5)
    want = jax.jit(_traced, static_argnames=("k",))(x, k=2)
    traces.enable(str(store))
    try:
        traces.reusable(_traced, static_argnames=("k",))(x, k=2)
        (key,) = {n.split(".")[0] for n in os.listdir(store)}
        for name in (f"{key}.tree", f"{key}.tree.json"):  # the old and the new tree file
            (store / name).write_bytes(pickle.dumps(_Plant(str(marker))))
        got = traces.reusable(_traced, static_argnames=("k",))(x, k=2)
        assert not marker.exists()
        (store / f"{key}.tree.json").write_text('["subprocess:Popen", null, ["*"]]')
        again = traces.reusable(_traced, static_argnames=("k",))(x, k=2)
    finally:
        traces.enable(None)
    for r in (got, again):
        np.testing.assert_array_equal(r["y"], want["y"])
        np.testing.assert_array_equal(r["n"][0], want["n"][0])
    assert not marker.exists()
    src = open(traces.__file__, encoding="utf-8").read()
    assert "pickle" not in src.replace("unpickled", "")


def test_stored_traces_without_flatbuffers_say_so_once(tmp_path, monkeypatch):
    import sys
    import warnings

    from wmr_jax.xla import traces

    monkeypatch.setitem(sys.modules, "flatbuffers", None)  # import flatbuffers fails
    monkeypatch.setattr(traces, "_WARNED", [], raising=False)
    try:
        with pytest.warns(RuntimeWarning, match="flatbuffers package is not installed"):
            traces.enable(str(tmp_path / "t"))
        assert traces._DIR is None
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            traces.enable(str(tmp_path / "t"))  # once
    finally:
        traces.enable(None)


# ------------------------------------------- 6. one memory estimate, the real memory limit
def _fake_cgroup(monkeypatch, tmp_path, v2=None, v1=None, own="/job"):
    from tuning.store import memory

    root = tmp_path / "cgroup"
    for rel, text in (("job/memory.max", v2), ("memory/job/memory.limit_in_bytes", v1)):
        if text is not None:
            (root / rel).parent.mkdir(parents=True, exist_ok=True)
            (root / rel).write_text(text + "\n")
    proc = tmp_path / "proc_cgroup"
    proc.write_text(f"4:memory:{own}\n0::{own}\n")
    monkeypatch.setattr(memory, "CGROUP_ROOT", str(root))
    monkeypatch.setattr(memory, "PROC_CGROUP", str(proc))
    return memory


@pytest.mark.parametrize(
    "v2, v1, want",
    [
        (str(4 * 2**30), None, 4 * 2**30),  # cgroup v2
        (None, str(2 * 2**30), 2 * 2**30),  # cgroup v1
        ("max", str(9223372036854771712), None),  # no limit in either
        ("garbage", None, None),
    ],
)
def test_the_cgroup_memory_limit_is_read(monkeypatch, tmp_path, v2, v1, want):
    memory = _fake_cgroup(monkeypatch, tmp_path, v2, v1)
    assert memory.cgroup_limit() == want
    mem, source = memory.available_bytes()
    if want is not None:
        assert (mem, source) == (want, "cgroup limit")
    else:
        assert source == "physical memory" and mem == memory.physical_memory()


class _Work(BaseException):
    pass


def _no_work(monkeypatch):
    from tuning import autotune
    from tuning.studies import montecarlo

    def work(*a, **k):
        raise _Work()

    monkeypatch.setattr(montecarlo, "compile_chunk", work)
    monkeypatch.setattr(autotune, "run_harness", work)
    monkeypatch.setattr(wmr_jax.model.distributions, "sample", work)


@pytest.mark.parametrize(
    "argv, flag, cgroup",
    [
        (["montecarlo", "--n", "1", "--block", "20000000"], "--block", None),
        (["montecarlo", "--n", "1", "--block", "4000000"], "--block", str(4 * 2**30)),
        (["tune", "--scenarios", "100000000"], "--scenarios", None),
    ],
)
def test_too_large_for_memory_is_refused_before_any_work(
    argv, flag, cgroup, monkeypatch, tmp_path, capsys
):
    _fake_cgroup(monkeypatch, tmp_path, v2=cgroup)
    _no_work(monkeypatch)
    out = str(tmp_path / "out")
    rc, _, err = run_cli([*argv, "--t-final", "0.3", "--out", out], capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert f"{flag}" in err and "GiB" in err, err
    assert ("cgroup limit" in err) == (cgroup is not None), err
    assert not os.path.exists(os.path.join(out, "run.json"))


# ---------------------------------------------------------------- 7. map-frame paths
def _csv(path, t, x, y):
    rows = "\n".join(",".join(repr(float(v)) for v in r) for r in zip(t, x, y, strict=True))
    path.write_text("t,x,y\n" + rows + "\n")
    return str(path)


def test_a_path_in_map_coordinates_tracks_as_at_the_origin_in_float32(tmp_path):
    """The same S-curve at the origin and at a UTM-like offset (500 km, 5,000 km), float32:
    the path is shifted to its first waypoint, so both runs see the same local numbers.
    The offsets are exact in float64 up to 1 ulp of 5e6 m (1e-9 m), far below float32's
    resolution of the local coordinates (about 1e-7 m at 2 m), so the errors agree to
    1e-4 mm (before the shift they differed by tens of mm)."""
    assert not jax.config.jax_enable_x64
    t = np.arange(0.0, 4.01, 0.5)
    x, y = 0.15 * t, 0.6 * np.sin(2 * np.pi * t / 30)
    res = {}
    for name, (ox, oy) in {"origin": (0.0, 0.0), "utm": (5e5, 5e6)}.items():
        path = wmr_jax.paths.from_csv(_csv(tmp_path / f"{name}.csv", t, x + ox, y + oy))
        r = wmr_jax.simulate(path, "smctd", t_final=2.0)
        assert int(r.status) == wmr_jax.OK
        res[name] = {k: float(r.metrics[k]) for k in ("avg_path_err_mm", "max_path_err_mm")}
    for k, v in res["origin"].items():
        assert abs(res["utm"][k] - v) <= 1e-4, (k, res)
    assert path.origin == (5e5, 5e6)  # kept, to restore map-frame positions


# ------------------------------------------------- 8, 9, 10. bad inputs: one line, exit 2
ROBOT = "[robot]\nm = {m}\nK = 5.25\nI = 2.57\nIw = 0.12\nd = 0.1\nb = {b}\nr = {r}\n"
PHYSICAL = (
    "[robot]\nmass = 1e300\ncom_x = -0.05\ninertia_com = 2.0\nwheel_inertia = 0.1\n"
    "wheel_radius = 0.1\ntrack_width = 0.4\n"
)


def _inputs(d):
    """The bad input files of the table, in ``d``."""
    files = {
        "heavy.toml": ROBOT.format(m="1e300", b=0.414, r=0.096),
        "heavy_physical.toml": PHYSICAL,
        "tiny_wheel.toml": ROBOT.format(m=35, b=0.414, r="1e-30"),
        "thin_track.toml": ROBOT.format(m=35, b="1e-9", r=0.096),
        "delay.toml": "[distribution]\ndelay = [0.0, 0.5]\n",
        "long.csv": "t,x,y\n" + "".join(f"{i},{0.1 * i},0\n" for i in range(40)),
    }
    for name, text in files.items():
        (d / name).write_text(text)
    good = io.gains_to_dict(wmr_jax.gains(), controller="smctd", td=0.1)
    text = json.dumps(good)
    (d / "dup.json").write_text(text[:-1] + ', "td": 0.2}')
    (d / "numstr.json").write_text(json.dumps(dict(good, lam=["1.0"] * 5)))
    (d / "big.json").write_text(json.dumps(dict(good, lam=[1e39] * 5)))
    io.save_gains(d / "smc.json", wmr_jax.gains(), controller="smc", td=0.1)
    return d


BAD = [  # (argv, words the one line must hold); {d} is the folder of the files
    (["simulate", "--robot", "{d}/heavy.toml"], ["heavy.toml", "m = 1e+300"]),
    (["simulate", "--nominal", "{d}/heavy_physical.toml"], ["heavy_physical.toml", "mass"]),
    (["export", "--gains", "{d}/smc.json", "--nominal", "{d}/heavy.toml"], ["heavy.toml"]),
    (["simulate", "--t-final", "1e308"], ["t_final", "control steps"]),
    (["tune", "--scenarios", "1e8"], ["--scenarios"]),
    (["simulate", "--robot", "{d}/tiny_wheel.toml"], ["tiny_wheel.toml", "RobotParams.r"]),
    (["simulate", "--robot", "{d}/thin_track.toml"], ["thin_track.toml", "RobotParams.b"]),
    (["montecarlo", "--n", "2", "--dist", "{d}/delay.toml"], ["delay", "td = 0.1"]),
    (["tune", "--dist", "{d}/delay.toml"], ["delay", "td = 0.1"]),
    (["check-tdc", "--distribution", "{d}/delay.toml"], ["delay.toml", "td = 0.1"]),
    (["simulate", "--gains", "{d}/dup.json"], ["dup.json", "'td' appears twice"]),
    (["simulate", "--gains", "{d}/numstr.json"], ["numstr.json", "lam", "string"]),
    (["simulate", "--gains", "{d}/big.json"], ["big.json", "overflows float32"]),
    (["tune", "--init", "{d}/smc.json"], ["--init", "smc gains", "smctd"]),
    (["tune", "--lr", "1e308"], ["--lr", "at most 10"]),
    (["tune", "--method", "cma", "--popsize", "1"], ["--popsize", "at least 2"]),
    (["simulate", "--substeps", "100000"], ["--substeps", "<= 1000"]),
    (["simulate", "--path", "{d}/long.csv"], ["long.csv", "more than 20 waypoints"]),
]


@pytest.mark.parametrize("argv, words", BAD, ids=[" ".join(a).replace("{d}/", "") for a, _ in BAD])
def test_bad_input_exits_2_with_one_line_before_any_work(
    argv, words, tmp_path, monkeypatch, capsys
):
    from wmr_jax.paths import _waypoints

    monkeypatch.setattr(_waypoints, "MAX_ROWS", 20, raising=False)
    d = _inputs(tmp_path)
    _no_work(monkeypatch)
    out = tmp_path / "out"
    argv = [a.format(d=d) for a in argv] + ["--t-final", "0.3"] * ("--t-final" not in argv)
    if argv[0] in ("tune", "montecarlo"):
        argv += ["--out", str(out)]
    if argv[0] == "export":
        argv = [a for a in argv if a not in ("--t-final", "0.3")]
    rc, _, err = run_cli(argv, capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert "Traceback" not in err and all(w in err for w in words), (words, err)
    assert not (out / "run.json").exists()


# ------------------------------------------------ 8. the JAX environment, before JAX starts
def test_jax_platforms_without_its_backend_is_one_line(monkeypatch, capsys):
    from tuning.cli import environment

    if any(re.fullmatch(environment.PLUGINS["cuda"], m) for m in environment._modules()):
        pytest.skip("a CUDA plugin is installed here")
    monkeypatch.setenv("JAX_PLATFORMS", "cuda")
    _no_work(monkeypatch)
    rc, _, err = run_cli(["simulate", "--t-final", "0.3"], capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "JAX_PLATFORMS='cuda'" in err, err


def test_xla_flags_xla_would_abort_on_are_one_line(monkeypatch, capsys):
    from tuning.cli import environment

    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=1 bogus")
    rc, _, err = run_cli(["simulate", "--t-final", "0.3"], capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "'bogus' is not a flag" in err
    monkeypatch.setattr(environment, "_jax_started", lambda: False)  # as in a fresh `wmr`
    with pytest.raises(ValueError, match="Unknown flag in XLA_FLAGS: --xla_no_such_flag=1"):
        environment.check_xla_flags("--xla_no_such_flag=1")  # probed in a subprocess
    environment.check_xla_flags("--xla_force_host_platform_device_count=2")  # no probe


# ------------------------------------------------------------- 10. tuning.load_run errors
def _fake_run(d):
    """A finished tune directory as the report writer leaves it (the files load_run reads)."""
    from tuning.report import HISTORY_COLUMNS
    from tuning.store.files import save_npz, write_json

    d.mkdir()
    g, g0 = wmr_jax.gains(lam=3.0, psi=0.4, eps=0.2), wmr_jax.gains()
    meta = dict(controller="smctd", td=0.1, path="circle", method="adam", seed=0)
    rep = dict(schema=1, **meta, gains_tuned=io.gains_to_dict(g), gains_default={})
    rep["gains_tuned"] = {k: rep["gains_tuned"][k] for k in g._fields}
    rep["gains_default"] = {k: np.asarray(getattr(g0, k)).tolist() for k in g0._fields}
    write_json(str(d / "report.json"), rep)
    io.save_gains(d / "gains.json", g, **meta)
    (d / "history.csv").write_text(",".join(HISTORY_COLUMNS) + "\n0,1.5,2.5,0.1,1.0,4,0\n")
    save_npz(str(d / "test_metrics.npz"), {"default_avg_path_err_mm": np.ones(2)})
    return rep


def test_load_run_names_the_file_for_partial_foreign_or_bad_files(tmp_path):
    import tuning

    d = tmp_path / "run"
    rep = _fake_run(d)
    assert tuning.load_run(str(d)).history.shape == (1, 7)  # the good directory loads
    bad = {
        "report.json": json.dumps({k: v for k, v in rep.items() if k != "gains_tuned"}),
        "history.csv": (d / "history.csv").read_text() + "1,oops,,,,,\n",
        "gains.json": None,  # the gains of another run
    }
    words = {
        "report.json": "has no 'gains_tuned' (a partial report)",
        "history.csv": "history.csv' line 3",
        "gains.json": "is not this run's result: it differs from report.json in lam",
    }
    for name, text in bad.items():
        keep = (d / name).read_bytes()
        if text is None:
            io.save_gains(
                d / name,
                wmr_jax.gains(lam=9.0, psi=0.4, eps=0.2),
                **{k: rep[k] for k in ("controller", "td", "path", "method", "seed")},
            )
        else:
            (d / name).write_text(text)
        with pytest.raises(ValueError) as e:
            tuning.load_run(str(d))
        assert name in str(e.value) and words[name] in str(e.value), str(e.value)
        (d / name).write_bytes(keep)


@pytest.mark.parametrize(
    "argv",
    [
        ["check-tdc", "--t-final", "0.3", "--scenarios", "1"],
        ["reproduce", "--quick"],
    ],
)
def test_check_tdc_and_reproduce_out_take_the_run_lock(argv, tmp_path, monkeypatch, capsys):
    from tuning.store import rundir

    out = tmp_path / "o"
    out.mkdir()
    (out / "check_tdc.json").write_text("earlier results")
    _no_work(monkeypatch)
    holder = rundir.RunDir(str(out), "tune", {})
    holder._lock()  # another run holds the folder's lock
    rc, _, err = run_cli([*argv, "--out", str(out)], capsys)
    assert rc == 2 and "is in use by pid" in err and len(err.strip().splitlines()) == 1, err
    assert (out / "check_tdc.json").read_text() == "earlier results"
    holder.__exit__(None, None, None)
