"""Run directories that never mix two runs and never delete what is not ours.

``RunDir(path, kind, config, resume=..., force=...)`` is a context manager that

- takes an exclusive, non-blocking lock on DIR/.lock (``fcntl.flock``; released by the
  kernel if the process dies), so a second run on the same directory stops at once with a
  one-line error naming the holder (pid, host, start time) instead of interleaving files;
  the lock file is opened with ``O_NOFOLLOW`` and never truncated before it is held, so a
  ``.lock`` symlink is refused and its target left alone;
- records the run's identity, a hash of the configuration that decides its results and of
  the program (package version and source digest), in DIR/run.json; every chunk and
  checkpoint written inside carries the same identity and is checked on load, so a resume
  never accepts another run's work, nor one of another version (refused naming both);
- refuses to start a new run in a directory that holds one, unless ``resume`` (continue
  it: same identity required) or ``force`` (replace it: only the files the project writes
  are removed). A directory holding any other file is refused whatever the flags, naming
  the file: nothing a flag does deletes what the project did not write.
It also checks up front that the directory is writable, before any expensive work.
"""

from __future__ import annotations

import contextlib
import datetime
import errno
import fcntl
import fnmatch
import json
import os
import shutil
import socket
import stat

from . import files as _files
from .files import atomic_write_bytes, canonical_json, identity, read_json, write_json

RUN_FILE = "run.json"
LOCK_FILE = ".lock"
# every file the project writes in a run directory (tune, montecarlo); "/" ends a folder
OWN_FILES = (
    "run.json",
    "checkpoint.npz",
    "gains.json",
    "history.csv",
    "report.json",
    "test_metrics.npz",
    "stress.json",
    "pareto.json",
    "pareto.csv",
    "timing.json",
    "scenarios.npz",
    "scenarios.csv",
    "summary.json",
    "chunks/chunk_*.npz",
    ".tmp-*",
) + tuple(
    f"{stem}.{ext}"
    for stem in ("loss", "path_error", "stress", "tracking_*", "pareto", "errors")
    + ("error_vs_payload", "worst_paths")
    for ext in ("png", "svg", "pdf")
)


class RunDirError(ValueError):
    pass


def _open_lock(path: str) -> int:
    lock = os.path.join(path, LOCK_FILE)
    flags = os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC
    try:
        fd = os.open(lock, flags, 0o666)  # no O_TRUNC: truncated only once held
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise RunDirError(f"lock file {lock!r} is a symlink; refusing to use it") from None
        raise RunDirError(f"cannot open lock file {lock!r}: {e.strerror}") from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise RunDirError(f"lock file {lock!r} is not a regular file; refusing to use it")
    return fd


def acquire_lock(path: str) -> int:
    """Hold DIR/.lock (flock, non-blocking; the kernel releases it if the process dies)
    and write the holder in it; a held lock is a RunDirError naming the holder."""
    fd = _open_lock(path)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        try:
            holder = os.read(fd, 4096).decode(errors="replace").strip() or "another process"
        finally:
            os.close(fd)
        raise RunDirError(
            f"run directory {path!r} is in use by {holder}; wait for it or choose another --out"
        ) from None
    os.ftruncate(fd, 0)
    started = datetime.datetime.now().isoformat(timespec="seconds")
    os.write(fd, f"pid {os.getpid()} on {socket.gethostname()} since {started}".encode())
    return fd


def release_lock(fd: int) -> None:
    try:
        os.ftruncate(fd, 0)
        fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


@contextlib.contextmanager
def locked(path: str | None):
    """``with locked(DIR):`` holds DIR/.lock (created with DIR) for outputs written
    outside a RunDir (check-tdc --out, reproduce --out); None: no lock."""
    if path is None:
        yield
        return
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as e:
        raise RunDirError(f"cannot create output folder {path!r}: {e.strerror}") from None
    fd = acquire_lock(path)
    try:
        yield
    finally:
        release_lock(fd)


def _program_text(p) -> str:
    if not isinstance(p, dict) or "version" not in p:
        return "an unknown version of wmr-jax"
    return f"wmr-jax {p.get('version')} (program {p.get('digest')})"


class RunDir:
    def __init__(
        self,
        path: str,
        kind: str,
        config: dict,
        *,
        resume: bool = False,
        force: bool = False,
        writer: bool = True,
        force_flag: str | None = "--force",
    ):
        self.path, self.kind, self.config = path, kind, config
        self.resume, self.force, self.writer = resume, force, writer
        self.force_flag = force_flag  # the flag that sets ``force`` (None: none does)
        self.program = _files.program_identity()
        self.identity = identity({"kind": kind, "config": config, "program": self.program})
        self._fd = None

    # -- lock
    def _lock(self):
        self._fd = acquire_lock(self.path)

    def __enter__(self) -> "RunDir":
        if self.resume and not os.path.isdir(self.path):
            raise RunDirError(f"--resume: run directory {self.path!r} does not exist")
        try:
            os.makedirs(self.path, exist_ok=True)
        except OSError as e:
            raise RunDirError(f"cannot create run directory {self.path!r}: {e.strerror}") from None
        if not os.access(self.path, os.W_OK | os.X_OK):
            raise RunDirError(f"run directory {self.path!r} is not writable")
        if self.writer:
            self._lock()
        try:
            self._check_contents()
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc):
        if self._fd is not None:
            fd, self._fd = self._fd, None
            release_lock(fd)
        return False

    # -- contents
    def _entries(self):
        return [e for e in os.listdir(self.path) if e != LOCK_FILE and not e.startswith(".tmp-")]

    def _foreign(self) -> str | None:
        """The first file or folder in the directory that the project did not write."""
        for d, dirs, names in os.walk(self.path):
            dirs.sort()
            rel = os.path.relpath(d, self.path)
            for n in sorted(names) + [x for x in dirs if os.path.islink(os.path.join(d, x))]:
                r = n if rel == "." else f"{rel}/{n}"
                if r != LOCK_FILE and not any(fnmatch.fnmatchcase(r, p) for p in OWN_FILES):
                    return r
            bad = [x for x in dirs if rel != "." or x != "chunks"]
            if bad:
                return bad[0] if rel == "." else f"{rel}/{bad[0]}"
        return None

    def _refuse_foreign(self):
        f = self._foreign()
        if f is not None:
            raise RunDirError(
                f"{self.path!r} is not empty: it holds {f!r}, which wmr-jax did not write; "
                "refusing to use the directory whatever the flags: choose another --out"
            )

    def _read_run_file(self, run_file):
        try:
            old = read_json(run_file, "run file")
        except ValueError as e:
            if self.force and not self.resume:
                return None  # replaced below: --force needs no readable old run
            hint = f" ({self.force_flag} replaces it)" if self.force_flag else ""
            raise RunDirError(f"{e}{hint}") from None
        return old if isinstance(old, dict) else {}

    def _check_resume(self, old):
        if old.get("identity") == self.identity:
            return
        if old.get("program") != self.program:
            raise RunDirError(
                f"--resume: {self.path!r} was written by {_program_text(old.get('program'))}"
                f", this is {_program_text(self.program)}; results of two versions are "
                "never mixed: start the run again in another --out"
            )
        diff = _diff(old.get("config", {}), self.config)
        raise RunDirError(
            f"--resume: {self.path!r} holds a different {old.get('kind', 'run')}"
            f" (differs in: {', '.join(diff) or 'kind'})"
        )

    def _check_contents(self):
        run_file = os.path.join(self.path, RUN_FILE)
        self._refuse_foreign()
        if os.path.lexists(run_file):
            old = self._read_run_file(run_file)
            if self.resume:
                self._check_resume(old)
            elif not self.force:
                hint = f", {self.force_flag} to replace it" if self.force_flag else ""
                raise RunDirError(
                    f"{self.path!r} already holds a run; pass --resume to continue "
                    f"it{hint}, or choose another --out"
                )
        if self.force and not self.resume and self.writer:
            for e in self._entries():  # all of them the project's (_refuse_foreign)
                p = os.path.join(self.path, e)
                shutil.rmtree(p) if os.path.isdir(p) and not os.path.islink(p) else os.unlink(p)
        if self.writer:
            self._probe_writable()
            record = {"kind": self.kind, "identity": self.identity, "config": self.config}
            write_json(run_file, dict(record, program=self.program))

    def _probe_writable(self):
        probe = os.path.join(self.path, ".tmp-probe")
        try:
            atomic_write_bytes(probe, b"")
            os.unlink(probe)
        except OSError as e:
            raise RunDirError(
                f"cannot write in run directory {self.path!r}: {e.strerror}"
            ) from None

    def file(self, *parts) -> str:
        return os.path.join(self.path, *parts)


def _diff(a: dict, b: dict) -> list:
    """Top-level keys whose values differ, compared as stored (plain JSON)."""
    a, b = json.loads(canonical_json(a)), json.loads(canonical_json(b))
    return sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
