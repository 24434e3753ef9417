"""Run directories that never mix two runs.

``RunDir(path, kind, config, resume=..., force=...)`` is a context manager that

- takes an exclusive, non-blocking lock on DIR/.lock (``fcntl.flock``; released by the
  kernel if the process dies), so a second run on the same directory stops at once with a
  one-line error naming the holder (pid, host, start time) instead of interleaving files;
- records the run's identity, a hash of the configuration that decides its results, in
  DIR/run.json; every chunk and checkpoint written inside carries the same identity and
  is checked on load, so a resume never accepts another run's work;
- refuses to start a new run in a directory that holds one, unless ``resume`` (continue
  it: same identity required) or ``force`` (clear the previous run's files first).
It also checks up front that the directory is writable, before any expensive work.
"""

from __future__ import annotations

import datetime
import fcntl
import json
import os
import shutil
import socket

from .files import atomic_write_bytes, canonical_json, identity, read_json, write_json

RUN_FILE = "run.json"
LOCK_FILE = ".lock"


class RunDirError(ValueError):
    pass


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
    ):
        self.path, self.kind, self.config = path, kind, config
        self.resume, self.force, self.writer = resume, force, writer
        self.identity = identity({"kind": kind, "config": config})
        self._fd = None

    # -- lock
    def _lock(self):
        lock = os.path.join(self.path, LOCK_FILE)
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            try:
                holder = os.read(fd, 4096).decode(errors="replace").strip() or "another process"
            finally:
                os.close(fd)
            raise RunDirError(
                f"run directory {self.path!r} is in use by {holder}; "
                "wait for it or choose another --out"
            ) from None
        os.ftruncate(fd, 0)
        started = datetime.datetime.now().isoformat(timespec="seconds")
        os.write(fd, f"pid {os.getpid()} on {socket.gethostname()} since {started}".encode())
        self._fd = fd

    def __enter__(self) -> "RunDir":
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
            try:
                os.ftruncate(self._fd, 0)
                fcntl.flock(self._fd, fcntl.LOCK_UN)
            finally:
                os.close(self._fd)
                self._fd = None
        return False

    # -- contents
    def _entries(self):
        return [e for e in os.listdir(self.path) if e != LOCK_FILE and not e.startswith(".tmp-")]

    def _check_contents(self):
        run_file = os.path.join(self.path, RUN_FILE)
        entries = self._entries()
        if os.path.exists(run_file):
            old = read_json(run_file, "run file")
            same = isinstance(old, dict) and old.get("identity") == self.identity
            if self.resume and not same:
                diff = _diff(old.get("config", {}) if isinstance(old, dict) else {}, self.config)
                raise RunDirError(
                    f"--resume: {self.path!r} holds a different "
                    f"{old.get('kind', 'run') if isinstance(old, dict) else 'run'}"
                    f" (differs in: {', '.join(diff) or 'kind'})"
                )
            if not self.resume and not self.force:
                raise RunDirError(
                    f"{self.path!r} already holds a run; pass --resume to continue "
                    "it, --force to overwrite it, or choose another --out"
                )
        elif entries and not self.force:
            raise RunDirError(
                f"{self.path!r} is not empty and holds no run of ours; "
                "choose another --out (or --force to clear it)"
            )
        if self.force and not self.resume and self.writer:
            for e in entries:
                p = os.path.join(self.path, e)
                shutil.rmtree(p) if os.path.isdir(p) and not os.path.islink(p) else os.unlink(p)
        if self.writer:
            self._probe_writable()
            write_json(
                run_file, {"kind": self.kind, "identity": self.identity, "config": self.config}
            )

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
