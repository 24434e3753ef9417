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


def _jax_name(i: int, suffix: str = "cache") -> str:
    return f"jit_f{i}-{i:064x}-{suffix}"


def test_prune_removes_the_oldest_entries_first_and_nothing_else(tmp_path):
    """Only entries named as JAX names them, in a marked folder, oldest first (an entry
    with its -atime record together); the user's files, whatever their age, stay."""
    from wmr_jax.xla import _cache

    d = _cache.own_folder(str(tmp_path), _cache.COMPILED)
    for i in range(5):
        for name, size in ((_jax_name(i), 100), (_jax_name(i, "atime"), 8)):
            p = os.path.join(d, name)
            open(p, "wb").write(b"x" * size)
            os.utime(p, (1000 + i, 1000 + i))
    mine = os.path.join(d, "thesis.pdf")
    open(mine, "wb").write(b"y" * 10_000)
    os.utime(mine, (1, 1))  # the oldest file of all
    (tmp_path / "compiled" / "sub").mkdir()
    assert _cache.prune(d, 250, _cache.COMPILED_NAMES) == 216
    left = sorted(os.listdir(d))
    want = [_cache.MARKER, *[_jax_name(i, s) for i in (3, 4) for s in ("atime", "cache")]]
    assert left == sorted(want + ["sub", "thesis.pdf"])
    assert open(mine, "rb").read() == b"y" * 10_000
    assert _cache.prune(str(tmp_path / "missing"), 10, _cache.COMPILED_NAMES) == 0


def test_prune_refuses_a_folder_without_the_marker(tmp_path):
    from wmr_jax.xla import _cache

    (tmp_path / _jax_name(1)).write_bytes(b"x" * 100)
    with pytest.raises(ValueError, match="WMR_COMPILE_CACHE.*no .wmr-jax-cache marker"):
        _cache.prune(str(tmp_path), 0, _cache.COMPILED_NAMES)
    assert (tmp_path / _jax_name(1)).read_bytes() == b"x" * 100


def test_opening_the_cache_prunes_it_to_its_bound(tmp_path):
    """Compiled programs over 3/4 of the bound and traces over 1/4 are pruned, oldest
    first, when the cache is opened (a subprocess: the cache is process-wide); files in
    the folder itself are never touched."""
    code = f"from wmr_jax import xla; xla.enable_compile_cache({str(tmp_path)!r}, max_bytes=4000)"
    subprocess.run([sys.executable, "-c", code], check=True)  # makes and marks the folders
    (tmp_path / "mine.pdf").write_bytes(b"p" * 5000)
    os.utime(tmp_path / "mine.pdf", (1, 1))
    for i in range(4):
        for name in (f"compiled/{_jax_name(i)}", f"stored-traces/{i:032x}.bin"):
            p = tmp_path / name
            p.write_bytes(b"x" * 1000)
            os.utime(p, (1000 + i, 1000 + i))
    subprocess.run([sys.executable, "-c", code], check=True)
    assert sorted(os.listdir(tmp_path)) == ["compiled", "mine.pdf", "stored-traces"]
    assert sorted(os.listdir(tmp_path / "compiled")) == [
        ".wmr-jax-cache",
        *[_jax_name(i) for i in (1, 2, 3)],
    ]
    assert sorted(os.listdir(tmp_path / "stored-traces")) == [".wmr-jax-cache", f"{3:032x}.bin"]
    assert (tmp_path / "mine.pdf").read_bytes() == b"p" * 5000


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
    assert out == [want, os.path.join(want, "compiled"), bound]
    assert os.path.isdir(os.path.join(want, "stored-traces"))
    env["WMR_COMPILE_CACHE"] = "off"
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    ).stdout.split()
    assert out[0] == "None" and out[1] == "None"
