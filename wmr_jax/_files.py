"""Reading user files: every failure is a ValueError naming what was read and the file.
Files the tool wrote itself (a run folder's records, cache entries, lock files) are
opened by ``open_checked`` and read by ``read_checked``: never through a symlink, never
waiting on a FIFO, checked on the open descriptor and read with a bound.

Standard library only, so that any module (the robot-file reader included) can use it
without importing the rest of the package."""

from __future__ import annotations

import errno
import json
import os
import stat
import tomllib

MAX_RECORD_BYTES = 64 * 2**20  # a JSON/CSV record of a run folder or a cache entry's tree
MAX_ARRAY_BYTES = 4 * 2**30  # an npz archive of a run folder, a stored program

_KINDS = (
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISFIFO, "a FIFO"),
    (stat.S_ISSOCK, "a socket"),
)


def kind_of(mode: int) -> str:
    """'a directory', 'a FIFO', ... for a file mode that is not a regular file's."""
    return next((k for test, k in _KINDS if test(mode)), "a special file")


def open_checked(
    path, what: str, *, flags: int = os.O_RDONLY, single_link: bool = False, reading=True
):
    """``os.open`` with ``O_NOFOLLOW | O_NONBLOCK`` (a symlink is refused, a FIFO never
    waited on), then checked on the open descriptor (no check-then-open race): a regular
    file, and with ``single_link`` one hard link only (a lock that is another name of a
    user's file is never written). Returns the descriptor; ValueError naming ``what``
    and the file otherwise (the descriptor closed): "cannot read WHAT 'PATH': it is a
    FIFO, ..." when ``reading``, else "WHAT 'PATH' is a FIFO, ...; refusing to use it"."""
    nofollow = os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC
    try:
        fd = os.open(path, flags | nofollow, 0o666)
    except OSError as e:
        if e.errno != errno.ELOOP:
            raise ValueError(f"cannot read {what} {str(path)!r}: {e.strerror}") from None
        fd, problem = None, "is a symlink (never followed)"
    if fd is not None:
        st = os.fstat(fd)
        problem = None
        if not stat.S_ISREG(st.st_mode):
            problem = f"is {kind_of(st.st_mode)}, not a regular file"
        elif single_link and st.st_nlink != 1:
            problem = f"has {st.st_nlink} hard links (another name of some file)"
        if problem is None:
            return fd
        os.close(fd)
    if reading:
        raise ValueError(f"cannot read {what} {str(path)!r}: it {problem}")
    raise ValueError(f"{what} {str(path)!r} {problem}; refusing to use it")


def read_checked(path, what: str, max_bytes: int = MAX_RECORD_BYTES) -> bytes:
    """The bytes of a file the tool wrote itself (a run folder's record, a cache entry):
    opened by ``open_checked`` (a regular file, never a symlink or a FIFO) and read with a
    bound (at most ``max_bytes``, checked on the descriptor's size and again while
    reading, so a growing file cannot exhaust memory). ValueError naming ``what`` and the
    file for every failure."""
    fd = open_checked(path, what)
    try:
        size = os.fstat(fd).st_size
        if size > max_bytes:
            raise ValueError(
                f"{what} {str(path)!r} is {size} bytes, more than the {max_bytes} it may hold"
            )
        chunks, total = [], 0
        while total <= max_bytes:
            b = os.read(fd, min(1 << 24, max_bytes + 1 - total))
            if not b:
                break
            chunks.append(b)
            total += len(b)
    except OSError as e:
        raise ValueError(f"cannot read {what} {str(path)!r}: {e.strerror}") from None
    finally:
        os.close(fd)
    if total > max_bytes:
        raise ValueError(f"{what} {str(path)!r} grew past the {max_bytes} bytes it may hold")
    return b"".join(chunks)


def read_text(path, what: str, encoding: str = "utf-8") -> str:
    """A text file's contents; a missing/unreadable file or bad UTF-8 is a ValueError
    naming ``what`` and the file (``encoding='utf-8-sig'`` also drops a byte-order mark)."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as e:
        raise ValueError(f"cannot read {what} {str(path)!r}: {e.strerror}") from None
    return _decode(path, what, data, encoding)


def _decode(path, what: str, data: bytes, encoding: str = "utf-8") -> str:
    try:
        return data.decode(encoding)
    except UnicodeDecodeError as e:
        raise ValueError(f"{what} {str(path)!r} is not UTF-8 text (byte {e.start})") from None


def read_checked_text(path, what: str, max_bytes: int = MAX_RECORD_BYTES) -> str:
    """``read_checked`` decoded as UTF-8 (ValueError naming ``what`` and the file)."""
    return _decode(path, what, read_checked(path, what, max_bytes))


def _parse(path, what: str, fmt: str, loads, error, text=None):
    """``loads`` of a text file (or of ``text``, read from it already); ``error`` (the
    parser's exception) and too deep nesting become a ValueError saying the file is not
    valid ``fmt``."""
    text = read_text(path, what) if text is None else text
    try:
        return loads(text)
    except error as e:
        raise ValueError(f"{what} {str(path)!r} is not valid {fmt} ({e})") from None
    except RecursionError:
        raise ValueError(f"{what} {str(path)!r} is not valid {fmt} (nested too deeply)") from None


class _DuplicateKey(ValueError):
    pass


def _unique(pairs):
    d = {}
    for k, v in pairs:
        if k in d:
            raise _DuplicateKey(f"the key {k!r} appears twice")
        d[k] = v
    return d


def _loads(text):
    return json.loads(text, object_pairs_hook=_unique)


def read_json(path, what: str = "file"):
    """Parse a JSON file; every failure (a key given twice included: JSON would keep
    the last silently) is a ValueError naming ``what`` and the file."""
    return _parse(path, what, "JSON", _loads, (json.JSONDecodeError, _DuplicateKey))


def read_checked_json(path, what: str = "file", max_bytes: int = MAX_RECORD_BYTES):
    """``read_json`` of a file the tool wrote (a run folder's record): read by
    ``read_checked`` (regular, no symlink, no FIFO, bounded)."""
    text = read_checked_text(path, what, max_bytes)
    return _parse(path, what, "JSON", _loads, (json.JSONDecodeError, _DuplicateKey), text)


def read_toml(path, what: str = "file") -> dict:
    """Parse a TOML file; every failure is a ValueError naming ``what`` and the file."""
    return _parse(path, what, "TOML", tomllib.loads, tomllib.TOMLDecodeError)
