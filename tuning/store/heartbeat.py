"""A heartbeat for output that is not a terminal: while a command runs, a daemon thread
writes ``<label>: <phase>, <N> s`` to stderr whenever nothing has been written to stdout
or stderr for ``EVERY_S``, so a log is never silent for 10 s, compilation included.

``Heartbeat(label)`` is a context manager: it routes ``sys.stdout`` and ``sys.stderr``
through proxies that note each write (and serialise the thread's lines with the program's),
and restores them on exit. ``phase(text)`` names what runs now; ``Progress`` sets it.
"""

from __future__ import annotations

import os
import sys
import threading
import time

EVERY_S = 8.0  # a heartbeat after this much silence (checked every CHECK_S): gaps < 10 s
CHECK_S = 0.5

_active: Heartbeat | None = None


def process_age() -> float:
    """Seconds since this process started (Linux: /proc; elsewhere 0): the silence before
    the heartbeat began (the interpreter and the imports) counts too."""
    try:
        with open("/proc/self/stat") as f:
            start = float(f.read().rsplit(")", 1)[1].split()[19])  # field 22: starttime
        with open("/proc/uptime") as f:
            up = float(f.read().split()[0])
        return max(up - start / os.sysconf("SC_CLK_TCK"), 0.0)
    except (OSError, ValueError, IndexError, AttributeError):
        return 0.0


def phase(text: str) -> None:
    """What the running command does now (shown by the heartbeat; no-op without one)."""
    if _active is not None:
        _active.phase(text)


class _Tracked:
    """A stream whose writes are noted by the heartbeat."""

    def __init__(self, stream, beat: Heartbeat):
        self._stream, self._beat = stream, beat

    def write(self, s):
        with self._beat.lock:
            self._beat.touch()
            return self._stream.write(s)

    def __getattr__(self, name):
        return getattr(self._stream, name)


class Heartbeat:
    """Heartbeat lines on stderr after ``every`` seconds of silence (see the module)."""

    def __init__(self, label: str, *, every: float = EVERY_S, clock=time.monotonic, age=0.0):
        """``age``: seconds the process ran silent before (``process_age()``)."""
        self.label, self.every, self.clock = label, float(every), clock
        self.lock = threading.RLock()
        self.t0 = self.last = clock() - float(age)
        self.text = "preparing (JAX, the robot, the path, the scenarios)"
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._saved: tuple | None = None

    def touch(self) -> None:
        self.last = self.clock()

    def phase(self, text: str) -> None:
        """Name the phase (a parenthesis and trailing dots dropped: one short line)."""
        self.text = text.split(" (")[0].rstrip(" .")

    def beat(self) -> bool:
        """Write the heartbeat line if the output has been silent for ``every``."""
        now = self.clock()
        if now - self.last < self.every:
            return False
        sys.stderr.write(f"{self.label}: {self.text}, {now - self.t0:.0f} s\n")
        sys.stderr.flush()
        return True

    def _run(self) -> None:
        while not self._stop.wait(CHECK_S):
            self.beat()

    def __enter__(self) -> Heartbeat:
        global _active
        self._saved = (sys.stdout, sys.stderr)
        sys.stdout, sys.stderr = _Tracked(sys.stdout, self), _Tracked(sys.stderr, self)
        _active = self
        self._thread = threading.Thread(target=self._run, name="wmr-heartbeat", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        global _active
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        _active = None
        if self._saved is not None:
            sys.stdout, sys.stderr = self._saved
