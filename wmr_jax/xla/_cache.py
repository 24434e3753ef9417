"""The cache folder's layout: subfolders that wmr-jax makes and marks, pruned by name.

``WMR_COMPILE_CACHE=DIR`` (or the default ``~/.cache/wmr-jax``) is never used itself:
JAX's compiled programs live in ``DIR/compiled`` and the stored traces in
``DIR/stored-traces``, each made by ``own_folder`` and marked with a ``MARKER`` file.
An existing subfolder without the marker (not empty), or a symlink in its place, is
refused, so a folder holding other files is only ever used below a subfolder the tool
made. ``prune`` touches only a marked subfolder, and in it only the entries named as
JAX (``COMPILED_NAMES``) or the trace store (``TRACE_NAMES``) names them; it never
follows a link (a planted link or special file of such a name is removed, its target
left alone).
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import stat

MARKER = ".wmr-jax-cache"
COMPILED = "compiled"
TRACES = "stored-traces"
# JAX's entries (jax._src.lru_cache): <module>-<sha256>-cache and its -atime record
COMPILED_NAMES = re.compile(r"(?P<key>[A-Za-z0-9_.\-]{1,200}-[0-9a-f]{64})-(?:cache|atime)")
# the trace store's (traces.py): <key>.bin and <key>.tree.json, and their temporary files
TRACE_NAMES = re.compile(r"(?P<key>[0-9a-f]{32})\.(?:bin|tree\.json)(?:\.[A-Za-z0-9_]{1,32}\.tmp)?")


def _refuse(path: str, why: str):
    return ValueError(
        f"WMR_COMPILE_CACHE: {path!r} {why}; refusing to use or prune it: remove it, or "
        "set WMR_COMPILE_CACHE to another folder (or off)"
    )


def own_folder(root: str, name: str) -> str:
    """``root/name``, made and marked if missing (an existing empty folder is marked
    too); ValueError naming ``WMR_COMPILE_CACHE`` when it is a symlink, not a folder, or
    a folder with content but no marker (not the tool's)."""
    path = os.path.join(root, name)
    try:
        os.mkdir(path)
    except FileExistsError:
        pass
    except OSError as e:
        raise ValueError(f"WMR_COMPILE_CACHE: cannot make {path!r}: {e.strerror}") from None
    st = os.lstat(path)
    if stat.S_ISLNK(st.st_mode):
        raise _refuse(path, "is a symlink")
    if not stat.S_ISDIR(st.st_mode):
        raise _refuse(path, "is not a folder")
    marker = os.path.join(path, MARKER)
    try:
        mst = os.lstat(marker)
    except FileNotFoundError:
        mst = None
    if mst is not None and not stat.S_ISREG(mst.st_mode):
        raise _refuse(path, f"has a {MARKER} that is not a regular file")
    if mst is None:
        if os.listdir(path):
            raise _refuse(path, f"holds files but no {MARKER} marker (wmr-jax did not make it)")
        _write_marker(marker, name)
    return path


def _write_marker(marker: str, name: str) -> None:
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC
    try:
        fd = os.open(marker, flags, 0o666)
    except FileExistsError:
        return  # another process marked it at the same time
    except OSError as e:
        raise ValueError(f"WMR_COMPILE_CACHE: cannot write {marker!r}: {e.strerror}") from None
    try:
        os.write(fd, f"wmr-jax cache folder ({name}); pruned by wmr-jax\n".encode())
    finally:
        os.close(fd)


def _unlink(path: str) -> None:
    with contextlib.suppress(OSError):
        os.unlink(path)


def prune(path: str, max_bytes: float, names: re.Pattern) -> int:
    """In the marked folder ``path`` (refused, ValueError, without ``MARKER``), delete
    the least recently modified entries whose names ``names`` matches (an entry and its
    companions, same ``key`` group, together) until their total is at most ``max_bytes``;
    a link or special file of such a name is removed first (never followed). Other files
    and subfolders are never touched. Returns the bytes left."""
    try:
        mst = os.lstat(os.path.join(path, MARKER))
    except FileNotFoundError:
        mst = None
    except OSError as e:
        if e.errno in (errno.ENOENT, errno.ENOTDIR):
            return 0
        raise
    if mst is None or not stat.S_ISREG(mst.st_mode):
        if not os.path.isdir(path):
            return 0
        raise _refuse(path, f"has no {MARKER} marker")
    groups: dict = {}
    for e in os.scandir(path):
        m = names.fullmatch(e.name)
        if m is None:
            continue
        st = e.stat(follow_symlinks=False)
        if stat.S_ISDIR(st.st_mode):
            continue  # a folder of that name is left alone
        if not stat.S_ISREG(st.st_mode):
            _unlink(e.path)  # a planted link, FIFO or device name: gone, target untouched
            continue
        g = groups.setdefault(m.group("key"), [0.0, 0, []])
        g[0], g[1] = max(g[0], st.st_mtime), g[1] + st.st_size
        g[2].append(e.path)
    order = sorted(groups.values(), key=lambda g: g[0])  # the oldest first
    total = sum(g[1] for g in order)
    for _, size, paths in order:
        if total <= max_bytes:
            break
        for p in paths:
            _unlink(p)
        total -= size
    return total


def safe_jax_lockfile(path: str) -> None:
    """JAX's eviction lock (``path/.lockfile``, opened by the ``filelock`` package with
    truncation) is removed when it is anything but a regular file of one hard link, so
    the truncation never reaches another file."""
    lock = os.path.join(path, ".lockfile")
    try:
        st = os.lstat(lock)
    except OSError:
        return
    if not stat.S_ISREG(st.st_mode) or st.st_nlink != 1:
        _unlink(lock)
