"""Several processes through jax.distributed, run for real on this machine: 2 processes on
CPU with a loopback coordinator (gloo collectives). A study's summary and per-scenario
results equal the single-process run bit for bit (fixed block size); --resume completes a
study with another process count; the tuner's data-parallel gradient gives the gains of
one process (to a measured float32 tolerance); bad configurations exit 2 with one line
within a bounded time; a process that dies stops the other with one line.

Every subprocess has a timeout; addresses are 127.0.0.1 only."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from tuning import cli
from tuning.cli import montecarlo as cli_mc
from tuning.store import distributed as D
from tuning.store.files import load_npz
from tuning.studies import montecarlo as MC

pytestmark = pytest.mark.slow  # spawns processes / runs the notebooks or a peer: the slow tier

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
WORKER = os.path.join(ROOT, "tests", "dist_worker.py")


def _mc_flags(n, t_final, block, chunk):
    """A montecarlo study's flags: no sensitivity, plots or progress bar."""
    return (
        f"--n {n} --t-final {t_final} --block {block} --chunk {chunk} "
        "--sens-n 0 --no-plots --no-progress"
    ).split()


STUDY = _mc_flags(16, 1.5, 2, 8)
TIMEOUT = 600  # s, for any one group of processes (a loaded 2-core machine)


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env(**kw):
    env = {
        k: v
        for k, v in os.environ.items()
        if not k.startswith(("JAX_", "SLURM_", "XLA_FLAGS", "WMR_"))
    }
    env.update(PYTHONPATH=ROOT, JAX_PLATFORMS="cpu", **kw)
    return env


def _cmd(args, n=None, i=None, port=None):
    """`python -m tuning ARGS`, as process i of n with the coordinator at 127.0.0.1:port
    when n is given."""
    cmd = [sys.executable, "-m", "tuning", *args]
    if n is not None:
        cmd += ["--coordinator", f"127.0.0.1:{port}", "--num-processes", str(n)]
        cmd += ["--process-id", str(i)]
    return cmd


def _start(cmd, env=None):
    """Start ``cmd`` in the repository with pipes for stdout and stderr."""
    return subprocess.Popen(
        cmd,
        cwd=ROOT,
        env=_env() if env is None else env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _run(cmd, timeout=TIMEOUT):
    """Run ``cmd`` in the repository to its end: a CompletedProcess."""
    return subprocess.run(
        cmd, cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=timeout
    )


def _all_ok(res):
    """Every process of ``res`` (see ``_collect``) exited 0."""
    for rc, _, err, _ in res:
        assert rc == 0, err[-2000:]


def _wmr(n, args, *, port=None, timeout=TIMEOUT, per_process=None):
    """Start n processes of `python -m tuning ARGS --coordinator ... --process-id i`;
    [(returncode, stdout, stderr, seconds)] in process order."""
    port = _port() if port is None else port
    t0 = time.monotonic()
    procs = [
        _start(_cmd([*args, *(per_process(i) if per_process else [])], n, i, port))
        for i in range(n)
    ]
    return _collect(procs, t0, timeout)


def _collect(procs, t0, timeout):
    out = []
    try:
        for p in procs:
            o, e = p.communicate(timeout=max(1.0, timeout - (time.monotonic() - t0)))
            out.append((p.returncode, o, e, time.monotonic() - t0))
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.communicate()
    return out


def _api(n, spec, timeout=TIMEOUT):
    """n processes of tests/dist_worker.py (the Python API); process 0's JSON."""
    port, t0 = _port(), time.monotonic()
    procs = [
        _start(
            [sys.executable, WORKER, json.dumps(spec)],
            _env(
                JAX_COORDINATOR_ADDRESS=f"127.0.0.1:{port}",
                JAX_NUM_PROCESSES=str(n),
                JAX_PROCESS_ID=str(i),
            ),
        )
        for i in range(n)
    ]
    res = _collect(procs, t0, timeout)
    _all_ok(res)
    return _json(res[0][1])


def _json(stdout: str) -> dict:
    return json.loads([ln for ln in stdout.splitlines() if ln.startswith("{")][-1])


def _study(out=None):
    args = cli.build_parser().parse_args(["montecarlo", *STUDY] + (["--out", out] if out else []))
    return cli_mc.build(args)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The study in this (single) process: summary and per-scenario results."""
    d = str(tmp_path_factory.mktemp("ref") / "one")
    MC.run_study(_study(), d, progress=False, sens_n=0, plots=False)
    with open(os.path.join(d, "summary.json")) as f:
        return json.load(f), load_npz(os.path.join(d, "scenarios.npz"))


def _same_results(out_dir, reference):
    ref_summary, ref_res = reference
    with open(os.path.join(out_dir, "summary.json")) as f:
        summary = json.load(f)
    res = load_npz(os.path.join(out_dir, "scenarios.npz"))
    assert set(res) == set(ref_res)
    for k in ref_res:
        np.testing.assert_array_equal(res[k], ref_res[k], err_msg=k)
    assert summary == ref_summary


# --------------------------------------------------------------------- settings (fast)
def test_settings_from_flags_and_environment():
    s = D.settings(
        env={"JAX_COORDINATOR_ADDRESS": "10.0.0.1:1234", "SLURM_NTASKS": "4", "SLURM_PROCID": "3"}
    )
    assert (s.coordinator, s.num_processes, s.process_id) == ("10.0.0.1:1234", 4, 3)
    s = D.settings("h:5", 2, 1, env={"JAX_NUM_PROCESSES": "8", "JAX_PROCESS_ID": "7"})
    assert (s.coordinator, s.num_processes, s.process_id) == ("h:5", 2, 1)
    assert D.settings(env={}).num_processes == 1
    # inside a SLURM allocation without a coordinator: one process, not a run that waits
    assert D.settings(env={"SLURM_NTASKS": "4", "SLURM_PROCID": "2"}).num_processes == 1
    assert D.initialize(env={}).num_processes == 1  # one process: nothing to join


@pytest.mark.parametrize(
    "kw, env, match",
    [
        ({"num_processes": 2, "process_id": 0}, {}, "--coordinator HOST:PORT"),
        ({"coordinator": "h", "num_processes": 2, "process_id": 0}, {}, "--coordinator must be"),
        ({"coordinator": "h:70000", "num_processes": 2, "process_id": 0}, {}, "port must be"),
        ({"coordinator": "h:1", "num_processes": 2}, {}, "--process-id"),
        ({"coordinator": "h:1", "num_processes": 2, "process_id": 2}, {}, "--process-id must be"),
        ({"coordinator": "h:1", "num_processes": 0, "process_id": 0}, {}, "--num-processes must"),
        ({}, {"JAX_NUM_PROCESSES": "two"}, "JAX_NUM_PROCESSES must be an integer"),
        ({"coordinator": "h:1"}, {"SLURM_NTASKS": "2", "SLURM_PROCID": "-1"}, "SLURM_PROCID"),
    ],
)
def test_bad_settings_name_the_flag(kw, env, match):
    with pytest.raises(ValueError, match=match):
        D.settings(env=env, **kw)


# ----------------------------------------------------------------- two processes, real
def test_two_processes_equal_one_bit_for_bit(tmp_path, reference):
    """The quick one (unmarked): process 1 gets an --out it could not even create, so it
    neither locks nor writes the run directory; process 0 writes it."""
    out = str(tmp_path / "two")
    res = _wmr(
        2,
        ["montecarlo", *STUDY, "--json"],
        per_process=lambda i: ["--out", out if i == 0 else "/proc/not-a-dir/two"],
    )
    _all_ok(res)
    assert res[1][1].strip() == ""  # process 0 reports for the run
    s = _json(res[0][1])
    assert s["timing"]["devices"] == 2 and s["timing"]["chunks_computed"] == 2
    _same_results(out, reference)


@pytest.mark.slow
def test_two_processes_equal_one_process_with_two_devices(tmp_path):
    """The guarantee at any block size: 2 processes of 1 device = 1 process of 2 host
    devices, bit for bit (the same global device count). Against 1 device the results
    may differ in the last bits at wide blocks: measured at --block 128, 1 of 512
    scenarios by 1.1e-6 relative (benchmarks/bench_distributed.py), in one process as
    in two (a 2-device mesh is compiled differently from a 1-device one)."""
    study = [*_mc_flags(512, 3, 128, 256), "--json"]
    two = _wmr(2, ["montecarlo", *study, "--out", str(tmp_path / "two")])
    _all_ok(two)
    one = _run(_cmd(["montecarlo", *study, "--out", str(tmp_path / "one"), "--host-devices", "2"]))
    assert one.returncode == 0, one.stderr[-2000:]
    a = load_npz(str(tmp_path / "two" / "scenarios.npz"))
    b = load_npz(str(tmp_path / "one" / "scenarios.npz"))
    assert set(a) == set(b)
    for k in b:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    sa, sb = _json(two[0][1]), _json(one.stdout)
    assert sa.pop("timing")["devices"] == sb.pop("timing")["devices"] == 2
    assert sa == sb


@pytest.mark.slow
def test_resume_with_another_process_count(tmp_path, reference):
    """Stopped after one chunk with 2 processes, finished with 1; and the other way."""
    a = str(tmp_path / "a")
    first = _api(2, {"argv": [*STUDY, "--out", a], "stop_after": 1})
    assert first["summary"] is None
    assert sorted(os.listdir(os.path.join(a, "chunks"))) == ["chunk_000000.npz"]
    s = MC.run_study(_study(a), a, resume=True, progress=False, sens_n=0, plots=False)
    assert s["timing"]["chunks_computed"] == 1
    _same_results(a, reference)

    b = str(tmp_path / "b")
    assert MC.run_study(_study(b), b, progress=False, sens_n=0, plots=False, stop_after=1) is None
    res = _wmr(2, ["montecarlo", *STUDY, "--json", "--out", b, "--resume"])
    _all_ok(res)
    assert _json(res[0][1])["timing"]["chunks_computed"] == 1
    _same_results(b, reference)


@pytest.mark.slow
def test_others_wait_for_a_slow_process_0(tmp_path, reference):
    """Process 0 still busy (writing outputs) well past the join timeout: process 1,
    finished, waits at exit instead of giving up (JAX's shutdown barrier)."""
    out = str(tmp_path / "slow0")
    got = _api(2, {"argv": [*STUDY, "--out", out], "timeout_s": 10, "sleep_after_s": 25})
    assert got["summary"] is not None
    _same_results(out, reference)


@pytest.mark.slow
def test_two_process_and_two_device_tuning_equal_one_device(tmp_path):
    """``wmr tune`` (the default: 2 host devices on this machine kind) and Adam over a
    training batch sharded across 2 processes, against one process on one device, same
    seed: same steps, gains equal to round-off. Not bit-identical: the mean over
    scenarios is summed in another order (per-device partial sums, then an all-reduce).
    Measured: gains within 6e-7 relative after 3 steps (float32); asserted to 1e-5 for
    the processes, 1e-4 for the devices (XLA vectorises a narrower batch per device)."""
    args = [
        "tune",
        "--scenarios",
        "4",
        "--heldout",
        "4",
        "--steps",
        "3",
        "--t-final",
        "1.5",
        "--no-plots",
        "--quiet",
        "--json",
    ]
    two = _wmr(2, args, per_process=lambda i: ["--out", str(tmp_path / f"two{i}")])
    _all_ok(two)
    assert not os.path.exists(tmp_path / "two1")  # only process 0 writes
    runs = {"two processes": _json(two[0][1])}
    for name, flags in (("two devices", []), ("one device", ["--host-devices", "1"])):
        one = _run(_cmd([*args, *flags, "--out", str(tmp_path / name.replace(" ", "_"))]))
        assert one.returncode == 0, one.stderr[-2000:]
        runs[name] = _json(one.stdout)
    ref = runs.pop("one device")
    assert ref["gains_tuned"] != ref["gains_default"]  # the comparison is not vacuous
    for name, rtol in (("two processes", 1e-5), ("two devices", 1e-4)):
        r = runs[name]
        assert r["steps_done"] == ref["steps_done"] == 3, name
        for k, v in ref["gains_tuned"].items():
            np.testing.assert_allclose(r["gains_tuned"][k], v, rtol=rtol, err_msg=f"{name} {k}")
        np.testing.assert_allclose(
            r["heldout_loss_tuned"], ref["heldout_loss_tuned"], rtol=rtol, err_msg=name
        )


# ------------------------------------------------------------------ bad configuration
def _one_line_exit_2(res, bound_s, match):
    for rc, _out, err, t in res:
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert rc == 2, err[-2000:]
        assert len(lines) == 1 and lines[0].startswith("wmr montecarlo: error:"), err[-2000:]
        assert match in lines[0], lines[0]
        assert t < bound_s, t


BAD = [*STUDY, "--dist-timeout", "5"]


def test_unreachable_coordinator_exits_2():
    port = _port()  # nobody listens there
    p = _run(_cmd(["montecarlo", *BAD], 2, 1, port), timeout=120)
    _one_line_exit_2(
        [(p.returncode, p.stdout, p.stderr, 0.0)], 120, "no coordinator answered within 5 s"
    )


def test_mismatched_process_counts_exit_2():
    port = _port()
    t0 = time.monotonic()
    procs = [_start(_cmd(["montecarlo", *BAD], n, i, port)) for n, i in ((2, 0), (3, 1))]
    _one_line_exit_2(_collect(procs, t0, 180), 180, "the processes disagree")


def test_duplicate_process_id_exits_2():
    """Two processes 0: the second cannot listen; process 1 of a run that never forms: the
    runtime's deadline, one line."""
    port = _port()
    procs, t0 = [], time.monotonic()
    for i in (0, 0):
        procs.append(_start(_cmd(["montecarlo", *BAD], 2, i, port)))
        time.sleep(3 if not procs[1:] else 0)
    res = _collect(procs, t0, 180)
    msgs = sorted(r[2].strip() for r in res)
    assert any("cannot listen on port" in m for m in msgs), msgs
    _one_line_exit_2(res, 180, "error:")


@pytest.mark.slow
def test_a_process_that_dies_stops_the_other(tmp_path):
    """Process 1's worker is killed mid-study: both exit with one line, in bounded time
    (the heartbeat timeout, 30 s, plus the chunk in flight)."""
    port = _port()
    args = ["montecarlo", *_mc_flags(64, 5, 2, 8), "--json"]
    t0 = time.monotonic()
    procs = [_start(_cmd([*args, "--out", str(tmp_path / f"d{i}")], 2, i, port)) for i in range(2)]
    deadline = time.monotonic() + 300
    while not os.path.exists(tmp_path / "d0" / "chunks" / "chunk_000000.npz"):
        assert time.monotonic() < deadline and procs[0].poll() is None
        time.sleep(0.2)
    child = _children(procs[1].pid)
    assert child, "the supervisor of process 1 has no worker"
    os.kill(child[0], signal.SIGKILL)
    t_kill = time.monotonic()
    res = _collect(procs, t0, 300)
    rc0, _, err0, t_end0 = res[0]
    lines0 = [ln for ln in err0.splitlines() if ln.strip()]
    assert rc0 == 1 and len(lines0) == 1, err0[-2000:]
    assert "another process of the distributed run failed or died" in lines0[0]
    assert t_end0 - (t_kill - t0) < 120
    lines1 = [ln for ln in res[1][2].splitlines() if ln.strip()]
    assert res[1][0] == 1 and len(lines1) == 1 and "stopped" in lines1[0], res[1][2][-2000:]


def _children(pid: int) -> list:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(x) for x in f.read().split()]
    except OSError:
        return []
