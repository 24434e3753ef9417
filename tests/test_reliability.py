"""Reliability (issue 26): never destroy what is not ours, never run code from a cache,
never mix results across versions, and the last bad inputs (docs/reliability.md)."""

from __future__ import annotations

import os
import socket
import stat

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
