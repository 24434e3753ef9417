"""Reliability, round three (issue 38): caches that touch only their own files, folders
never emptied, special files never waited on, recorded values that round-trip.

One section per case of the issue. Every case snapshots the user's files before and
checks them byte for byte afterwards, and bounds the command's time: a refusal within
``REFUSE_S``, a run that must succeed within ``RUN_S`` (docs/reliability.md,
"Round three"). File cases run in this process (the default tier); cases that start
``wmr`` processes are in the slow tier."""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import signal
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import run_cli

import wmr_jax
from wmr_jax import io
from wmr_jax.xla import _cache, traces

REFUSE_S = 10.0  # a refusal ends within this
RUN_S = 60.0  # a run that must succeed ends within this
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


# ------------------------------------------------------------------------------ helpers
def _entry(p):
    if os.path.islink(p):
        return ("link", os.readlink(p))
    if os.path.isfile(p):
        with open(p, "rb") as f:
            return ("file", hashlib.sha256(f.read()).hexdigest(), os.path.getsize(p))
    return ("special", os.lstat(p).st_mode)


def snapshot(*tops) -> dict:
    """Every entry under ``tops`` (folders or files): a regular file's SHA-256 and size, a
    link's target, a special file's mode (nothing but regular files is ever opened)."""
    out = {}
    for top in map(str, tops):
        if os.path.islink(top) or not os.path.isdir(top):
            out[top] = _entry(top)
            continue
        for d, subdirs, names in os.walk(top):
            for n in sorted(names + [x for x in subdirs if os.path.islink(os.path.join(d, x))]):
                out[os.path.join(d, n)] = _entry(os.path.join(d, n))
    return out


def kept(before: dict, *dirs) -> bool:
    """Whether every entry of ``before`` is still there, byte for byte (a new file of the
    tool's, its lock, may have appeared)."""
    after = snapshot(*dirs)
    return all(after.get(k) == v for k, v in before.items())


class _Late(Exception):
    pass


@contextlib.contextmanager
def within(seconds: float):
    """The block must end within ``seconds`` (an alarm interrupts a block that blocks, so
    a hang fails the test instead of stalling it)."""

    def late(*_):
        raise _Late(f"did not end within {seconds} s")

    old = signal.signal(signal.SIGALRM, late)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    t0 = time.monotonic()
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    assert time.monotonic() - t0 < seconds


def wmr(args, env_extra: dict, cwd, timeout: float):
    """``python -m tuning ARGS`` in a fresh process: (exit code, stdout, stderr, seconds);
    a process past ``timeout`` fails the test."""
    env = dict(os.environ, PYTHONPATH=ROOT, **env_extra)
    t0 = time.monotonic()
    try:
        r = subprocess.run(
            [sys.executable, "-m", "tuning", *args],
            env=env,
            cwd=cwd,
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    except subprocess.TimeoutExpired:
        pytest.fail(f"wmr {' '.join(args)} did not end within {timeout} s")
    return r.returncode, r.stdout, r.stderr, time.monotonic() - t0


def one_line(rc, err, *words):
    assert rc == 2, (rc, err)
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, (w, err)


def user_files(d) -> str:
    """A folder of the user's: three 2 MB PDFs and a 200 MB file (sparse), the oldest."""
    os.makedirs(d, exist_ok=True)
    for i in range(3):
        p = os.path.join(d, f"paper{i}.pdf")
        with open(p, "wb") as f:
            f.write(os.urandom(2 * 2**20))
        os.utime(p, (1e9 + i, 1e9 + i))
    big = os.path.join(d, "video.mkv")
    with open(big, "wb") as f:
        f.write(b"head")
        f.truncate(200 * 2**20)
    os.utime(big, (1e8, 1e8))
    return str(d)


def _jax_entry(i: int) -> str:
    return f"jit_f{i}-{i:064x}-cache"


# --------------------------------------- 1. the compile-cache bound prunes only its own
def _open_cache(path, max_bytes):
    code = (
        "import sys; from wmr_jax import xla\n"
        f"try: xla.enable_compile_cache({str(path)!r}, max_bytes={max_bytes})\n"
        "except ValueError as e: print(e); sys.exit(2)"
    )
    env = dict(os.environ, PYTHONPATH=ROOT)
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)


def test_the_cache_bound_never_deletes_the_users_files(tmp_path):
    """WMR_COMPILE_CACHE on a folder of the user's, at a bound of 1 MiB and at the
    default: the folder's own files stay, whatever their age; only the entries JAX names
    in the marked ``compiled`` subfolder are pruned, and a link planted there under such
    a name is removed without touching its target."""
    d = user_files(tmp_path / "papers")
    before = snapshot(d)
    r = _open_cache(d, 2**20)
    assert r.returncode == 0, r.stdout + r.stderr
    assert sorted(os.listdir(d)) == sorted(
        ["compiled", "stored-traces", "paper0.pdf", "paper1.pdf", "paper2.pdf", "video.mkv"]
    )
    for i in range(3):
        p = os.path.join(d, "compiled", _jax_entry(i))
        with open(p, "wb") as f:
            f.write(b"x" * 600_000)
        os.utime(p, (2e9 + i, 2e9 + i))
    os.symlink(os.path.join(d, "paper0.pdf"), os.path.join(d, "compiled", _jax_entry(7)))
    with within(REFUSE_S):
        r = _open_cache(d, 2**20)  # 3/4 MiB for compiled programs: one entry fits
    assert r.returncode == 0, r.stdout + r.stderr
    assert sorted(os.listdir(os.path.join(d, "compiled"))) == [_cache.MARKER, _jax_entry(2)]
    r = _open_cache(d, wmr_jax.xla.DEFAULT_MAX_MB * 2**20)
    assert r.returncode == 0, r.stdout + r.stderr
    after = {k: v for k, v in snapshot(d).items() if "/compiled/" not in k and "/stored-" not in k}
    assert after == before


@pytest.mark.parametrize("kind", ["foreign folder", "symlink"])
def test_a_subfolder_the_tool_did_not_make_is_refused_and_kept(tmp_path, kind):
    d = tmp_path / "cache"
    (d / "elsewhere").mkdir(parents=True)
    (d / "elsewhere" / _jax_entry(1)).write_bytes(b"mine")
    if kind == "symlink":
        os.symlink(d / "elsewhere", d / "compiled")
    else:
        (d / "compiled").mkdir()
        (d / "compiled" / _jax_entry(2)).write_bytes(b"mine too")
    before = snapshot(d)
    with within(REFUSE_S):
        r = _open_cache(d, 0)
    assert r.returncode == 2 and "WMR_COMPILE_CACHE" in r.stdout and "compiled" in r.stdout
    assert kept(before, d)


@pytest.mark.slow
def test_wmr_with_a_bounded_cache_in_the_users_folder_keeps_every_file(tmp_path):
    d = user_files(tmp_path / "papers")
    before = snapshot(d)
    env = {"WMR_COMPILE_CACHE": d, "WMR_COMPILE_CACHE_MAX_MB": "1"}
    rc, out, err, _ = wmr(["simulate", "--t-final", "0.3"], env, tmp_path, RUN_S)
    assert rc == 0 and "path error" in out, err
    env.pop("WMR_COMPILE_CACHE_MAX_MB")  # the default bound, 512 MB: the 200 MB file stays
    rc, out, err, _ = wmr(["simulate", "--t-final", "0.3"], env, tmp_path, RUN_S)
    assert rc == 0, err
    after = {k: v for k, v in snapshot(d).items() if "/compiled/" not in k and "/stored-" not in k}
    assert after == before


# ------------------------------------------------------ 2. a hard-linked lock is refused
def test_a_lock_hard_linked_to_a_users_file_is_refused_and_the_file_kept(tmp_path, capsys):
    from tuning.store.rundir import RunDir

    mine = tmp_path / "thesis.tex"
    mine.write_text("do not empty me")
    d = tmp_path / "r"
    d.mkdir()
    os.link(mine, d / ".lock")
    before = snapshot(tmp_path)
    with within(REFUSE_S), pytest.raises(ValueError, match=r"lock file .*\.lock' has 2 hard links"):
        RunDir(str(d), "tune", {}).__enter__()
    with within(REFUSE_S):
        argv = ["montecarlo", "--n", "1", "--t-final", "0.3", "--out", str(d)]
        rc, _, err = run_cli(argv, capsys)
    one_line(rc, err, ".lock", "hard links")
    assert kept(before, tmp_path)


# --------------------------------------------- 3. special files in the trace store: a miss
def _traced(x, *, k):
    return {"y": jnp.sin(x) * k + k}


@pytest.fixture
def store(tmp_path):
    traces.enable(str(tmp_path / "traces"))
    yield tmp_path / "traces"
    traces.enable(None)


def _entry_files(store) -> dict:
    """key -> {".bin": path, ".tree.json": path} of the entries in the store."""
    out: dict = {}
    for n in os.listdir(store):
        key, _, ext = n.partition(".")
        out.setdefault(key, {})["." + ext] = store / n
    return out


@pytest.mark.parametrize(
    "plant", ["fifo", "link to /dev/zero", "link to the user's file", "too large"]
)
@pytest.mark.parametrize("which", [".bin", ".tree.json"])
def test_a_special_file_in_the_trace_store_is_a_miss(store, tmp_path, plant, which, monkeypatch):
    x = jnp.linspace(0.0, 1.0, 5)
    want = jax.jit(_traced, static_argnames=("k",))(x, k=2)["y"]
    traces.reusable(_traced, static_argnames=("k",))(x, k=2)
    ((key, files),) = _entry_files(store).items()
    mine = tmp_path / "notes.txt"
    mine.write_text("mine")
    p = files[which]
    os.unlink(p)
    if plant == "fifo":
        os.mkfifo(p)
    elif plant == "link to /dev/zero":
        os.symlink("/dev/zero", p)
    elif plant == "link to the user's file":
        os.symlink(mine, p)
    else:
        with open(p, "wb") as f:
            f.truncate(64 * 2**20)
        monkeypatch.setattr(traces, "MAX_PROGRAM_BYTES", 2**20)
        monkeypatch.setattr(traces, "MAX_TREE_BYTES", 2**20)
    before = snapshot(mine)
    with within(REFUSE_S):
        got = traces.reusable(_traced, static_argnames=("k",))(x, k=2)["y"]
    np.testing.assert_array_equal(got, want)
    assert kept(before, mine)
    assert os.path.isfile(p) and not os.path.islink(p)  # the entry was replaced
    with within(REFUSE_S):  # and is a hit again
        traces._read_entry(str(store / key), key)


# --------------------------------------------------- 4. swapped entries are a miss
def test_swapped_programs_are_a_miss_never_another_program(store):
    x = jnp.linspace(0.0, 1.0, 5)
    plain = {k: jax.jit(_traced, static_argnames=("k",))(x, k=k)["y"] for k in (2, 3)}
    for k in (2, 3):
        traces.reusable(_traced, static_argnames=("k",))(x, k=k)
    entries = _entry_files(store)
    (a, fa), (b, fb) = entries.items()
    for name in (".bin",):  # the two programs trade places; their trees stay
        ta, tb = fa[name].read_bytes(), fb[name].read_bytes()
        fa[name].write_bytes(tb)
        fb[name].write_bytes(ta)
    with within(REFUSE_S):
        for k in (2, 3):  # a fresh wrapper, as in a new process
            got = traces.reusable(_traced, static_argnames=("k",))(x, k=k)["y"]
            np.testing.assert_array_equal(got, plain[k])
    for key in (a, b):  # both entries were replaced by their own programs
        traces._read_entry(str(store / key), key)
    fa[".tree.json"].write_bytes(fb[".tree.json"].read_bytes())  # a tree of another key
    with pytest.raises(ValueError, match="not the entry of its key"):
        traces._read_entry(str(store / a), a)


@pytest.mark.slow
def test_wmr_simulate_with_swapped_stored_programs_prints_the_right_numbers(tmp_path):
    cache = tmp_path / "cache"
    env = {"WMR_COMPILE_CACHE": str(cache)}
    runs = {c: ["simulate", "--t-final", "2", "--controller", c] for c in ("smctd", "smc")}
    plain = {c: wmr(a, {"WMR_COMPILE_CACHE": "off"}, tmp_path, RUN_S) for c, a in runs.items()}
    for a in runs.values():
        assert wmr(a, env, tmp_path, RUN_S)[0] == 0
    bins = sorted((cache / "stored-traces").glob("*.bin"))
    assert len(bins) >= 2
    blobs = [b.read_bytes() for b in bins]
    for b, blob in zip(
        bins, blobs[1:] + blobs[:1], strict=True
    ):  # every program in another's place
        b.write_bytes(blob)
    for c, a in runs.items():
        rc, out, err, s = wmr(a, env, tmp_path, RUN_S)
        assert rc == 0 and out == plain[c][1], (c, out, plain[c][1], err)


# --------------------------------------------- 5. run.json a special file on --resume
@pytest.mark.parametrize("plant", ["link to /dev/zero", "fifo", "link to the user's file"])
def test_a_special_run_file_on_resume_is_one_line(tmp_path, capsys, plant):
    from tuning.store.rundir import RunDir

    mine = tmp_path / "mine.json"
    mine.write_text('{"kind": "montecarlo"}')
    d = tmp_path / "r"
    d.mkdir()
    if plant == "fifo":
        os.mkfifo(d / "run.json")
    else:
        os.symlink("/dev/zero" if "zero" in plant else mine, d / "run.json")
    before = snapshot(tmp_path)
    with within(REFUSE_S), pytest.raises(ValueError, match="run file .*run.json"):
        RunDir(str(d), "montecarlo", {}, resume=True).__enter__()
    argv = ["montecarlo", "--n", "1", "--t-final", "0.3", "--resume", "--out", str(d)]
    with within(REFUSE_S):
        rc, _, err = run_cli(argv, capsys)
    one_line(rc, err, "run.json")
    assert kept(before, tmp_path)


@pytest.mark.parametrize("name", ["checkpoint.npz", "chunks/chunk_000000.npz", "report.json"])
def test_run_folder_files_are_read_checked(tmp_path, name):
    """A checkpoint, a chunk, a report: a FIFO is refused at once, never waited on."""
    from tuning.report import load_run
    from tuning.store import checkpoint
    from tuning.studies.mc_chunks import load_chunk

    p = tmp_path / name
    p.parent.mkdir(exist_ok=True)
    os.mkfifo(p)
    with within(REFUSE_S):
        if name == "checkpoint.npz":
            with pytest.raises(ValueError, match="is a FIFO"):
                checkpoint.load(str(p))
        elif name == "report.json":
            with pytest.raises(ValueError, match="is a FIFO"):
                load_run(str(tmp_path))
        else:
            assert load_chunk(str(p), 0, 1, "id") is None  # recomputed


# ------------------------------------------- 6. a folder the tool did not make is kept
def test_montecarlo_out_on_the_users_folder_is_refused_naming_the_files(tmp_path, capsys):
    d = tmp_path / "results"
    d.mkdir()
    (d / "summary.json").write_text('{"mine": 1}')
    (d / "scenarios.csv").write_text("my,own\n")
    before = snapshot(d)
    for extra in ([], ["--force"], ["--resume"]):
        argv = ["montecarlo", "--n", "1", "--t-final", "0.3", "--out", str(d), *extra]
        with within(REFUSE_S):
            rc, _, err = run_cli(argv, capsys)
        one_line(rc, err, "'scenarios.csv'", "'summary.json'", "no run.json")
        assert kept(before, d)


def test_tune_force_on_a_folder_the_tool_did_not_make_deletes_nothing(tmp_path, capsys):
    d = tmp_path / "work"
    d.mkdir()
    for n in ("gains.json", "history.csv", "loss.png"):
        (d / n).write_text(f"my {n}")
    before = snapshot(d)
    argv = ["tune", "--steps", "1", "--scenarios", "1", "--heldout", "1", "--no-stress"]
    with within(REFUSE_S):
        rc, _, err = run_cli([*argv, "--force", "--no-progress", "--out", str(d)], capsys)
    one_line(rc, err, "'gains.json'", "no run.json")
    assert kept(before, d)


def test_force_removes_only_what_the_manifest_lists(tmp_path):
    from tuning.store.files import atomic_write_bytes
    from tuning.store.rundir import RunDir

    d = tmp_path / "r"
    with RunDir(str(d), "tune", {"a": 1}) as rd:
        atomic_write_bytes(rd.file("gains.json"), b"{}")
    rec = io.read_json(str(d / "run.json"))
    assert "gains.json" in rec["manifest"] and "summary.json" not in rec["manifest"]
    (d / "summary.json").write_text("mine")  # not a tune output: foreign here
    with pytest.raises(ValueError, match="'summary.json', which wmr-jax did not write"):
        RunDir(str(d), "tune", {"a": 2}, force=True).__enter__()
    assert (d / "summary.json").read_text() == "mine" and (d / "gains.json").exists()
    os.unlink(d / "summary.json")
    rec["manifest"] = ["run.json"]  # what an older run wrote: gains.json is not its
    (d / "run.json").write_text(json.dumps(rec))
    with pytest.raises(ValueError, match="'gains.json'"):
        RunDir(str(d), "tune", {"a": 2}, force=True).__enter__()
    del rec["manifest"]  # a run.json from before the manifest: its command's names
    (d / "run.json").write_text(json.dumps(rec))
    with RunDir(str(d), "tune", {"a": 2}, force=True):
        pass
    assert sorted(os.listdir(d)) == [".lock", "run.json"]


# ------------------------------------------------------ 7. the environment, one line
ENV_CASES = [
    ({"JAX_PLATFORMS": "bogus"}, "JAX_PLATFORMS"),
    ({"XLA_FLAGS": "--xla_force_host_platform_device_count=abc"}, "XLA_FLAGS"),
    ({"XLA_FLAGS": "--xla_cpu_use_fusion_emitters=maybe"}, "XLA_FLAGS"),
    ({"XLA_FLAGS": "--xla_no_such_flag=1"}, "XLA_FLAGS"),
    ({"XLA_FLAGS": "--xla_force_host_platform_device_count=2 -x"}, "XLA_FLAGS"),
    ({"XLA_FLAGS": '"unterminated'}, "XLA_FLAGS"),
    ({"JAX_ENABLE_X64": "maybe"}, "JAX_ENABLE_X64"),
    ({"JAX_DEBUG_NANS": "maybe"}, "JAX_DEBUG_NANS"),
    ({"WMR_JAX_NO_XLA_FLAGS": "maybe"}, "WMR_JAX_NO_XLA_FLAGS"),
    ({"WMR_COMPILE_CACHE": "{mine}"}, "WMR_COMPILE_CACHE"),
    ({"WMR_COMPILE_CACHE_MAX_MB": "lots"}, "WMR_COMPILE_CACHE_MAX_MB"),
]


@pytest.mark.slow
@pytest.mark.parametrize(
    "env, name", ENV_CASES, ids=[n + "=" + list(e.values())[0] for e, n in ENV_CASES]
)
def test_a_bad_environment_is_one_line_naming_the_variable(tmp_path, env, name):
    mine = tmp_path / "notes.txt"
    mine.write_text("mine")
    env = {k: v.format(mine=mine) for k, v in env.items()}
    before = snapshot(tmp_path)
    rc, out, err, s = wmr(["simulate", "--t-final", "0.3"], env, tmp_path, REFUSE_S + 5)
    one_line(rc, err, name)
    assert s < REFUSE_S and out == ""
    assert kept(before, tmp_path)


def test_environment_checks_name_the_variable(monkeypatch):
    from tuning.cli import environment as E

    for var, bad in (("JAX_ENABLE_X64", "maybe"), ("WMR_JAX_NO_XLA_FLAGS", "2")):
        monkeypatch.setenv(var, bad)
        with pytest.raises(ValueError, match=var):
            E.check_before_jax() if var.startswith("JAX") else E.check_wmr()
        monkeypatch.delenv(var)
    with pytest.raises(ValueError, match="JAX_PLATFORMS='bogus'.*not a platform"):
        E.check_platforms("bogus")
    E.check_platforms("cpu")
    monkeypatch.setattr(E, "_jax_started", lambda: False)
    monkeypatch.setattr(E, "_PROBED", {"--xla_cpu_use_fusion_emitters=maybe": "bad value"})
    with pytest.raises(ValueError, match="XLA_FLAGS=.*XLA refuses it \\(bad value\\)"):
        E.check_xla_flags("--xla_cpu_use_fusion_emitters=maybe")  # a known flag, bad value
    E.check_xla_flags("--xla_force_host_platform_device_count=4")  # a good value: no probe
    err = RuntimeError("Unable to initialize backend 'x': it broke\nmore")
    monkeypatch.setenv("JAX_PLATFORMS", "x")
    assert E.backend_error(err) == (
        "JAX_PLATFORMS='x': JAX cannot start its backend (Unable to initialize backend 'x': "
        "it broke)"
    )
    assert E.backend_error(RuntimeError("another bug")) is None
    log = "usage\nE1222 1 2 a.cc:63] Couldn't interpret value abc for flag f.\n"
    log += "F1222 3] Flags::Parse failed"
    assert E._xla_complaint(log) == "Couldn't interpret value abc for flag f."


# ------------------------------------------------------- 8. recorded values round-trip
def _path_csv(p, end: float) -> str:
    t = np.round(np.arange(0.0, end + 1e-9, 0.1), 1)
    rows = "".join(f"{a!r},{0.5 * a!r},{0.2 * math.sin(a)!r}\n" for a in map(float, t))
    p.write_text("t,x,y\n" + rows)
    return str(p)


def test_the_horizon_is_the_float64_given(tmp_path):
    csv = _path_csv(tmp_path / "p.csv", 2.2)  # float32(2.2) = 2.2000000476837158 > 2.2
    path = wmr_jax.paths.from_csv(csv)
    prob = wmr_jax.Problem.build(path, "smctd")
    assert path.t_final == 2.2 and prob.t_final == 2.2
    assert wmr_jax.Problem.build("circle", "smctd", t_final=26.1).t_final == 26.1
    wmr_jax.Problem.build(path, "smctd", t_final=float(np.float32(2.2)))  # read back: accepted
    wmr_jax.Problem.build(path, "smctd", t_final=2.3)  # one sample past the end: accepted
    with pytest.raises(ValueError, match="past the end"):
        wmr_jax.Problem.build(path, "smctd", t_final=2.4)


def test_records_keep_given_values(tmp_path):
    from tuning.report import describe_problem
    from tuning.studies.montecarlo import gains_tuple

    prob = wmr_jax.Problem.build("circle", "smctd", t_final=2.2, div_bound=0.3, metrics_from=0.7)
    d = json.loads(json.dumps(describe_problem(prob)))
    assert (d["t_final"], d["div_bound_m"], d["metrics_from_s"], d["spec"]["td"]) == (
        2.2,
        0.3,
        0.7,
        0.1,
    )
    g = wmr_jax.gains(lam=2.0000002, psi=0.3, eps=0.01)
    assert dict(gains_tuple(g))["lam"] == (2.0000002,) * 5
    assert dict(gains_tuple(g))["eps"] == (0.01,) * 5


def _float32_artifacts(x, where=""):
    """Values that are a float32 written at float64 length (2.000000238418579 for 2.0000002)."""
    if isinstance(x, dict):
        return [a for k, v in x.items() for a in _float32_artifacts(v, f"{where}.{k}")]
    if isinstance(x, list):
        return [a for i, v in enumerate(x) for a in _float32_artifacts(v, f"{where}[{i}]")]
    if isinstance(x, float) and np.isfinite(x) and x == float(np.float32(x)):
        if len(str(np.float32(x))) < len(repr(x)):
            return [(where, x)]
    return []


@pytest.mark.slow
def test_a_tuned_recorded_path_reads_back_and_montecarlo_runs_it(tmp_path):
    """wmr tune on a 2.2 s recorded path, then montecarlo --gains on its gains.json: the
    records hold 2.2 (not 2.2000000476837158), every given value reads back as given, and
    the study of the tuned gains runs."""
    csv = _path_csv(tmp_path / "p.csv", 2.2)
    env = {"WMR_COMPILE_CACHE": str(tmp_path / "cache")}
    mine = snapshot(csv)
    tune = ["tune", "--path", csv, "--steps", "1", "--scenarios", "1", "--heldout", "1"]
    tune += ["--no-stress", "--no-plots", "--no-progress", "--host-devices", "1", "--out", "t"]
    rc, _, err, s = wmr(tune, env, tmp_path, RUN_S)
    assert rc == 0, err
    g = io.read_json(str(tmp_path / "t" / "gains.json"))
    run = io.read_json(str(tmp_path / "t" / "run.json"))
    assert g["t_final"] == 2.2 and g["distribution"]["t_final"] == 2.2 and g["td"] == 0.1
    assert run["config"]["problem"]["t_final"] == 2.2
    assert _float32_artifacts(run["config"]) == []
    mc = ["montecarlo", "--gains", "t/gains.json", "--path", csv, "--n", "2", "--no-plots"]
    rc, out, err, s = wmr([*mc, "--no-progress", "--out", "m"], env, tmp_path, RUN_S)
    assert rc == 0, err
    mrun = io.read_json(str(tmp_path / "m" / "run.json"))
    summ = io.read_json(str(tmp_path / "m" / "summary.json"))
    assert mrun["config"]["t_final"] == 2.2 and mrun["config"]["dist"]["t_final"] == 2.2
    assert {k: list(v) for k, v in mrun["config"]["gains"].items()} == {
        k: g[k] for k in ("lam", "psi", "eps", "w")
    }
    assert _float32_artifacts(mrun["config"]) == [] and _float32_artifacts(summ["config"]) == []
    assert kept(mine, csv)
