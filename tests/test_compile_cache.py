"""The CLI's persistent compilation cache: on by default in the user's cache directory,
bounded, off by WMR_COMPILE_CACHE=0/off (wmr_jax.xla.compile_cache_setting)."""

import os
import subprocess
import sys

import pytest

from wmr_jax import xla


def test_default_is_the_user_cache_dir(tmp_path):
    env = {"XDG_CACHE_HOME": str(tmp_path)}
    assert xla.compile_cache_setting(env) == (
        str(tmp_path / "wmr-jax"),
        xla.DEFAULT_MAX_MB * 2**20,
    )
    home = xla.default_cache_dir({"XDG_CACHE_HOME": "relative"})
    assert home == os.path.join(os.path.expanduser("~"), ".cache", "wmr-jax")


@pytest.mark.parametrize("off", ["0", "off", "OFF", "false", "no", "none"])
def test_off(off):
    assert xla.compile_cache_setting({"WMR_COMPILE_CACHE": off})[0] is None


def test_explicit_dir_and_bound(tmp_path):
    env = {"WMR_COMPILE_CACHE": str(tmp_path), "WMR_COMPILE_CACHE_MAX_MB": "2"}
    assert xla.compile_cache_setting(env) == (str(tmp_path), 2 * 2**20)
    for bad in ("0", "-1", "inf", "lots"):
        with pytest.raises(ValueError, match="WMR_COMPILE_CACHE_MAX_MB"):
            xla.compile_cache_setting({"WMR_COMPILE_CACHE_MAX_MB": bad})


def test_prune_removes_the_oldest_files_first(tmp_path):
    for i in range(5):
        p = tmp_path / f"f{i}"
        p.write_bytes(b"x" * 100)
        os.utime(p, (1000 + i, 1000 + i))
    (tmp_path / "sub").mkdir()
    assert xla.prune(str(tmp_path), 250) == 200
    assert sorted(os.listdir(tmp_path)) == ["f3", "f4", "sub"]
    assert xla.prune(str(tmp_path / "missing"), 10) == 0


def test_opening_the_cache_prunes_it_to_its_bound(tmp_path):
    """Compiled programs over 3/4 of the bound and traces over 1/4 are pruned, oldest
    first, when the cache is opened (a subprocess: the cache is process-wide)."""
    (tmp_path / "traces").mkdir()
    for i in range(4):
        for name in (f"jit_f{i}-cache", f"traces/t{i}.bin"):
            p = tmp_path / name
            p.write_bytes(b"x" * 1000)
            os.utime(p, (1000 + i, 1000 + i))
    code = f"from wmr_jax import xla; xla.enable_compile_cache({str(tmp_path)!r}, max_bytes=4000)"
    subprocess.run([sys.executable, "-c", code], check=True)
    assert sorted(os.listdir(tmp_path)) == [
        "jit_f1-cache",
        "jit_f2-cache",
        "jit_f3-cache",
        "traces",
    ]
    assert os.listdir(tmp_path / "traces") == ["t3.bin"]


def test_cli_turns_it_on_bounded_in_the_user_cache_dir(tmp_path):
    """A ``wmr`` process with no setting uses $XDG_CACHE_HOME/wmr-jax with JAX's size
    bound; WMR_COMPILE_CACHE=off leaves JAX's cache unset."""
    code = (
        "import jax; from tuning.cli import _compile_cache; p = _compile_cache(); "
        "print(p, jax.config.jax_compilation_cache_dir, jax.config.jax_compilation_cache_max_size)"
    )
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path), WMR_COMPILE_CACHE="")
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    ).stdout.split()
    want = str(tmp_path / "wmr-jax")
    bound = str(xla.DEFAULT_MAX_MB * 2**20 * 3 // 4) if xla._has_filelock() else "-1"
    assert out == [want, want, bound]
    assert os.path.isdir(os.path.join(want, "traces"))
    env["WMR_COMPILE_CACHE"] = "off"
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    ).stdout.split()
    assert out[0] == "None" and out[1] == "None"
