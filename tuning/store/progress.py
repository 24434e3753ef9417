"""Progress on stderr for long runs: a phase line (e.g. while XLA compiles, and for each
phase after the loop: test scenarios, stress report, figures), then a bar with the
elapsed time and an ETA. On a terminal the bar is tqdm's (redrawn at most every
``REDRAW_S``); on any other stream (a log file, a pipe) a line is written at most every
``INTERVAL_S`` seconds, plus the first update (compiling done) and the last. Each phase
and bar update also names what runs for the heartbeat (``heartbeat.phase``), which fills
the silences of a log in between."""

from __future__ import annotations

import math
import sys
import time

from . import heartbeat

INTERVAL_S = 10.0  # a progress line in a log file at most this often
REDRAW_S = 0.25  # a terminal's bar redrawn at most this often


class Progress:
    def __init__(
        self, total: int, label: str, enabled: bool = True, stream=None, start: int = 0, t0=None
    ):
        """``t0``: the perf_counter time the elapsed times count from (default: now)."""
        self.total, self.label, self.enabled, self.start = total, label, enabled, start
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.t0 = time.perf_counter() if t0 is None else t0
        self.t_first = None  # when the first update came (compilation is before it)
        self.done_first = start  # and how many units were done then
        self.t_line = -math.inf  # when the bar was last written
        self._tqdm = None  # the terminal's bar, made at its first update

    def _write(self, msg: str, redraw: bool):
        if not self.enabled:
            return
        self.stream.write(("\r" + msg) if (self.tty and redraw) else (msg + "\n"))
        self.stream.flush()

    def phase(self, text: str):
        """A one-off status line, e.g. 'compiling the closed loop ...', with the time
        elapsed since this object was made."""
        heartbeat.phase(f"{self.label}: {text}")
        if self.enabled:
            el = time.perf_counter() - self.t0
            msg = f"{self.label}: {text} [{el:.1f} s]"
            if self._tqdm is not None:
                self._tqdm.write(msg, file=self.stream)
                return
            if self.tty:
                self.stream.write("\r\033[K")
            self._write(msg, redraw=False)

    def eta(self, done: int) -> float:
        """Seconds left, from the rate after the first update (which includes compiling)."""
        now = time.perf_counter()
        if self.t_first is None or done <= self.done_first:
            return math.nan
        rate = (done - self.done_first) / max(now - self.t_first, 1e-9)
        return (self.total - done) / rate

    def bar(self, done: int, fields: str):
        if self.t_first is None and done > self.start:
            self.t_first, self.done_first = time.perf_counter(), done
        heartbeat.phase(f"{self.label} {done}/{self.total} {fields}")
        if not self.enabled:
            return
        if self.tty:
            self._terminal(done, fields)
            return
        now = time.perf_counter()
        if done < self.total and now - self.t_line < (REDRAW_S if self.tty else INTERVAL_S):
            return
        self.t_line = now
        w = 24
        fill = int(w * done / max(self.total, 1))
        el = now - self.t0
        eta = self.eta(done)
        eta_s = "eta    --" if not math.isfinite(eta) else f"eta {eta:5.0f} s"
        self._write(
            f"{self.label} [{'#' * fill}{'.' * (w - fill)}] {done}/{self.total} "
            f"{fields}  {el:6.1f} s, {eta_s}",
            redraw=True,
        )

    def _terminal(self, done: int, fields: str):
        """tqdm's bar: its own rate, elapsed time and ETA, our fields as its postfix."""
        if self._tqdm is None:
            from tqdm import tqdm

            self._tqdm = tqdm(
                total=self.total,
                initial=self.start,
                desc=self.label,
                file=self.stream,
                mininterval=REDRAW_S,
                dynamic_ncols=True,
                leave=True,
            )
        self._tqdm.set_postfix_str(" ".join(fields.split()), refresh=False)
        self._tqdm.update(done - self._tqdm.n)
        if done >= self.total:
            self._tqdm.refresh()

    def close(self):
        if self._tqdm is not None:
            self._tqdm.close()
            self._tqdm = None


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
