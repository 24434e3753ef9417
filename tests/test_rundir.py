"""Run directories: exclusive lock, identity, no silent overwrite, writability up front,
files that follow the umask."""

import json
import os
import stat

import pytest

from tuning.store.files import atomic_write_bytes, identity, program_identity
from tuning.store.rundir import RunDir


def test_lock_refuses_a_second_holder_and_is_released(tmp_path):
    d = str(tmp_path / "r")
    with RunDir(d, "tune", {"a": 1}):
        with pytest.raises(ValueError, match="in use by pid"):
            RunDir(d, "tune", {"a": 1}, resume=True).__enter__()
    with RunDir(d, "tune", {"a": 1}, resume=True) as rd:  # released on exit
        program = program_identity()
        assert rd.identity == identity({"kind": "tune", "config": {"a": 1}, "program": program})


def test_existing_run_needs_resume_or_force(tmp_path):
    d = str(tmp_path / "r")
    with RunDir(d, "tune", {"a": 1}) as rd:
        atomic_write_bytes(rd.file("gains.json"), b"{}")
    with pytest.raises(ValueError, match="--resume.*--force"):
        RunDir(d, "tune", {"a": 1}).__enter__()
    with pytest.raises(ValueError, match="differs in: a"):
        RunDir(d, "tune", {"a": 2}, resume=True).__enter__()
    with RunDir(d, "tune", {"a": 2}, force=True):
        pass
    assert not os.path.exists(os.path.join(d, "gains.json"))  # the old run was cleared
    assert json.load(open(os.path.join(d, "run.json")))["config"] == {"a": 2}


def test_foreign_directory_is_not_cleared_without_force(tmp_path):
    d = tmp_path / "mine"
    d.mkdir()
    (d / "thesis.tex").write_text("precious")
    with pytest.raises(ValueError, match="not empty"):
        RunDir(str(d), "tune", {}).__enter__()
    assert (d / "thesis.tex").read_text() == "precious"


def test_unwritable_directory_is_refused_up_front(tmp_path):
    if os.geteuid() == 0:
        d = "/proc/wmr-jax-not-writable"  # root ignores mode bits: use a read-only fs
    else:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        d = str(ro / "run")
    with pytest.raises(ValueError, match="cannot create|not writable|cannot write"):
        RunDir(d, "tune", {}).__enter__()


def test_files_follow_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        p = str(tmp_path / "f.json")
        atomic_write_bytes(p, b"{}")
        assert stat.S_IMODE(os.stat(p).st_mode) == 0o644
        os.umask(0o077)
        atomic_write_bytes(p, b"{}")
        assert stat.S_IMODE(os.stat(p).st_mode) == 0o600
    finally:
        os.umask(old)
