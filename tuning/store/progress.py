"""Progress lines on stderr for long runs: a phase line (e.g. while XLA compiles), then a
bar with the elapsed time and an ETA (redrawn with \\r on a terminal, a line every ~5 %
otherwise)."""

from __future__ import annotations

import math
import sys
import time


class Progress:
    def __init__(self, total: int, label: str, enabled: bool = True, stream=None, start: int = 0):
        self.total, self.label, self.enabled, self.start = total, label, enabled, start
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.every = max(1, total // 20)
        self.t0 = time.perf_counter()
        self.t_first = None  # when the first unit finished (compilation is before it)

    def _write(self, msg: str, redraw: bool):
        if not self.enabled:
            return
        self.stream.write(("\r" + msg) if (self.tty and redraw) else (msg + "\n"))
        self.stream.flush()

    def phase(self, text: str):
        """A one-off status line, e.g. 'compiling the closed loop ...'."""
        if self.enabled:
            if self.tty:
                self.stream.write("\r")
            self._write(f"{self.label}: {text}", redraw=False)

    def eta(self, done: int) -> float:
        """Seconds left, from the rate after the first unit (which includes compiling)."""
        now = time.perf_counter()
        if self.t_first is None or done <= self.start + 1:
            return math.nan
        rate = (done - self.start - 1) / max(now - self.t_first, 1e-9)
        return (self.total - done) / rate

    def bar(self, done: int, fields: str):
        if self.t_first is None and done > self.start:
            self.t_first = time.perf_counter()
        if not self.enabled:
            return
        if not self.tty and done % self.every and done != self.total and done != self.start + 1:
            return
        w = 24
        fill = int(w * done / max(self.total, 1))
        el = time.perf_counter() - self.t0
        eta = self.eta(done)
        eta_s = "eta    --" if not math.isfinite(eta) else f"eta {eta:5.0f} s"
        self._write(
            f"{self.label} [{'#' * fill}{'.' * (w - fill)}] {done}/{self.total} "
            f"{fields}  {el:6.1f} s, {eta_s}",
            redraw=True,
        )

    def close(self):
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()


class TuneProgress(Progress):
    """Tuning steps: training loss, the last held-out value (never nan) and the best."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.last_held = None
        self.phase("compiling the closed loop and its gradient (first step) ...")

    def update(self, k: int, train: float, held: float, best: float):
        if math.isfinite(held):
            self.last_held = held
        h = "--" if self.last_held is None else f"{self.last_held:8.3f}"
        b = "--" if not math.isfinite(best) else f"{best:8.3f}"
        tr = "--" if not math.isfinite(train) else f"{train:8.3f}"
        self.bar(k + 1, f"loss {tr} mm  held-out {h}  best {b}")
