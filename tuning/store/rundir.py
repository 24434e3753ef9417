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
import fcntl
import fnmatch
import json
import os
import socket

from wmr_jax._files import open_checked, read_checked_json

from . import files as _files
from .files import atomic_write_bytes, canonical_json, identity, write_json

RUN_FILE = "run.json"
LOCK_FILE = ".lock"
MANIFEST_KEY = "manifest"  # run.json's list of the names (patterns) the run writes


def _figures(*stems) -> tuple:
    return tuple(f"{stem}.{ext}" for stem in stems for ext in ("png", "svg", "pdf"))


# the files each command writes in its run directory (patterns; "/" inside a folder): a
# run.json records its command's list as its manifest, and one written before the
# manifest is read with its command's list here
_COMMON = ("run.json", "timing.json", ".tmp-*")
OUTPUTS = {
    "tune": _COMMON
    + ("checkpoint.npz", "gains.json", "history.csv", "report.json", "test_metrics.npz")
    + ("stress.json", "pareto.json", "pareto.csv", "mujoco_check.json", "MUJOCO_LOG.TXT")
    + _figures("loss", "path_error", "stress", "tracking_*", "pareto")
    + _figures("mujoco_engines", "mujoco_worst"),
    "montecarlo": _COMMON
    + ("scenarios.npz", "scenarios.csv", "summary.json", "chunks/chunk_*.npz")
    + _figures("errors", "error_vs_payload", "worst_paths", "status"),
}
# every file the project writes in a run directory (tune, montecarlo)
OWN_FILES = tuple(dict.fromkeys(n for names in OUTPUTS.values() for n in names))


class RunDirError(ValueError):
    pass


def _open_lock(path: str) -> int:
    """DIR/.lock opened by ``open_checked`` (O_NOFOLLOW | O_NONBLOCK, created if missing,
    never truncated before it is held): a regular file of one hard link, else refused."""
    lock = os.path.join(path, LOCK_FILE)
    try:  # no O_TRUNC: emptied only once held, and only when it is no other file's name
        flags = os.O_RDWR | os.O_CREAT
        return open_checked(lock, "lock file", flags=flags, single_link=True, reading=False)
    except ValueError as e:
        raise RunDirError(str(e)) from None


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
    def _outputs(self, old) -> tuple:
        """The names the run in the directory may have written: its run.json's manifest,
        for a run.json written before the manifest its command's outputs, for an
        unreadable one this command's."""
        names = old.get(MANIFEST_KEY) if isinstance(old, dict) else None
        if isinstance(names, list) and all(isinstance(n, str) for n in names):
            return tuple(names)
        kind = old.get("kind") if isinstance(old, dict) else None
        return OUTPUTS.get(kind if kind in OUTPUTS else self.kind, OWN_FILES)

    def _walk(self):
        """(relative name, is a folder) of every entry in the directory but the lock (a
        symlink counts as a file and is never followed)."""
        for d, dirs, names in os.walk(self.path):
            dirs.sort()
            rel = os.path.relpath(d, self.path)
            links = [x for x in dirs if os.path.islink(os.path.join(d, x))]
            dirs[:] = [x for x in dirs if x not in links]
            for n in sorted(names + links):
                r = n if rel == "." else f"{rel}/{n}"
                if r != LOCK_FILE:
                    yield r, False
            for x in dirs:
                yield (x if rel == "." else f"{rel}/{x}"), True

    def _foreign(self, outputs) -> list:
        """The files and folders in the directory that ``outputs`` does not name (with no
        run.json: all of them, the lock and temporary files aside)."""
        folders = {n.split("/")[0] for n in outputs if "/" in n}
        bad = []
        for r, is_dir in self._walk():
            if any(r.startswith(b + "/") for b in bad):
                continue  # inside a foreign folder, named already
            if is_dir:
                ok = r in folders
            else:
                ok = any(fnmatch.fnmatchcase(r, p) for p in outputs)
            if not ok and not (r.startswith(".tmp-") and not is_dir):
                bad.append(r)
        return bad

    def _refuse_foreign(self, outputs, has_run: bool):
        bad = self._foreign(outputs if has_run else ())
        if bad:
            shown = ", ".join(repr(b) for b in bad[:5])
            more = f" and {len(bad) - 5} more" if len(bad) > 5 else ""
            why = "" if has_run else " (it holds no run.json: a folder wmr-jax did not make)"
            raise RunDirError(
                f"{self.path!r} is not empty: it holds {shown}{more}, which wmr-jax did not "
                f"write{why}; refusing to use the directory whatever the flags: choose "
                "another --out"
            )

    def _read_run_file(self, run_file):
        """(run.json's record or None, the error that reading it gave or None)."""
        try:
            old = read_checked_json(run_file, "run file")
        except ValueError as e:
            return None, e
        return (old if isinstance(old, dict) else {}), None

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
        """Refuse foreign files, check the old run, replace it (``force``: only the
        files its manifest names), write run.json with this run's manifest."""
        run_file = os.path.join(self.path, RUN_FILE)
        has_run = os.path.lexists(run_file)
        old, err = self._read_run_file(run_file) if has_run else (None, None)
        outputs = self._outputs(old)
        self._refuse_foreign(outputs, has_run)
        if has_run:
            if err is not None and not (self.force and not self.resume):
                hint = f" ({self.force_flag} replaces it)" if self.force_flag else ""
                raise RunDirError(f"{err}{hint}") from None
            if self.resume:
                self._check_resume(old)
            elif not self.force:
                hint = f", {self.force_flag} to replace it" if self.force_flag else ""
                raise RunDirError(
                    f"{self.path!r} already holds a run; pass --resume to continue "
                    f"it{hint}, or choose another --out"
                )
        if self.force and not self.resume and self.writer:
            self._remove(outputs)
        if self.writer:
            self._probe_writable()
            record = {"kind": self.kind, "identity": self.identity, "config": self.config}
            manifest = list(OUTPUTS.get(self.kind, OWN_FILES))
            write_json(run_file, dict(record, program=self.program, **{MANIFEST_KEY: manifest}))

    def _remove(self, outputs):
        """Remove the files ``outputs`` names (never following a symlink), then the
        folders they leave empty; nothing else (``_refuse_foreign`` ran first)."""
        entries = list(self._walk())
        for r, is_dir in entries:
            if not is_dir and any(fnmatch.fnmatchcase(r, p) for p in outputs):
                os.unlink(os.path.join(self.path, r))
        for r, is_dir in reversed(entries):
            if is_dir:
                with contextlib.suppress(OSError):  # a folder not empty is kept
                    os.rmdir(os.path.join(self.path, r))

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
