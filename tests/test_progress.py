"""Progress lines (issue 27 item 6): time-based in a log file and on a terminal, so a
study in chunks of 4096 writes while it runs, not only at its end; phase lines."""

from __future__ import annotations

import io

import pytest

from tuning.store import progress as P


class _Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


class _Tty(io.StringIO):
    def isatty(self):
        return True


@pytest.fixture
def clock(monkeypatch):
    c = _Clock()
    monkeypatch.setattr(P.time, "perf_counter", c)
    return c


def test_log_file_gets_a_line_every_interval_whatever_the_chunk_size(clock):
    """n = 100000 in chunks of 4096 (the old rule printed when done % (n // 20) == 0,
    which these never hit): a line for the first chunk, then one whenever INTERVAL_S has
    passed, and the last."""
    log = io.StringIO()
    bar = P.Progress(100_000, "montecarlo", stream=log)
    written = []
    for done in range(4096, 100_000 + 4096, 4096):
        clock.t += 4.0  # a chunk every 4 s
        before = log.getvalue().count("\n")
        bar.bar(min(done, 100_000), "scenarios")
        written.append(log.getvalue().count("\n") > before)
    lines = log.getvalue().splitlines()
    assert written[0] and written[-1]
    assert all(ln.startswith("montecarlo [") for ln in lines)
    n_chunks = len(written)
    # a line per 12 s (the first chunk end at least INTERVAL_S after the last line),
    # plus the first and the last
    assert n_chunks * 4.0 / 12.0 <= len(lines) <= n_chunks * 4.0 / P.INTERVAL_S + 2
    assert "eta    --" in lines[0] and "eta    --" not in lines[1]
    assert "100000/100000" in lines[-1] and "\r" not in log.getvalue()


def test_terminal_bar_is_tqdm_redrawn_at_most_every_redraw_interval(clock, monkeypatch):
    """On a terminal the bar is tqdm's (its own clock: patched to the same fake time)."""
    import tqdm.std

    monkeypatch.setattr(tqdm.std, "time", clock)
    tty = _Tty()
    bar = P.Progress(1000, "tune adam", stream=tty)
    for k in range(1, 1001):
        clock.t += 0.01
        bar.bar(k, "loss   1.000 mm")
    assert type(bar._tqdm).__module__.startswith("tqdm")
    redraws = tty.getvalue().count("\r")
    assert 1000 * 0.01 / P.REDRAW_S - 2 <= redraws <= 1000 * 0.01 / P.REDRAW_S + 3
    last = tty.getvalue().split("\r")[-1]
    assert "1000/1000" in last and "tune adam" in last and "loss 1.000 mm" in last
    bar.phase("stress report ...")  # printed above the bar, not into it
    assert "tune adam: stress report ... [10.0 s]\n" in tty.getvalue()
    bar.close()


def test_phase_lines_state_the_elapsed_time_and_respect_enabled(clock):
    log = io.StringIO()
    say = P.Progress(0, "tune", stream=log)
    clock.t += 12.5
    say.phase("stress report: 12 cases ...")
    assert log.getvalue() == "tune: stress report: 12 cases ... [12.5 s]\n"
    quiet = io.StringIO()
    P.Progress(0, "tune", enabled=False, stream=quiet).phase("x")
    assert quiet.getvalue() == ""


def test_heartbeat_fills_the_silence_of_a_log(monkeypatch):
    """No write for EVERY_S: one heartbeat line naming the phase; a write resets it."""
    import sys

    from tuning.store import heartbeat as H

    clock = _Clock()
    err = io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    hb = H.Heartbeat("wmr tune", clock=clock)  # its thread is not started: beat() by hand
    sys.stderr = H._Tracked(err, hb)
    H._active = hb
    try:
        P.Progress(0, "tune", stream=sys.stderr).phase("compiling the test program (32) ...")
        clock.t += H.EVERY_S - 0.1
        assert not hb.beat()
        clock.t += 0.2
        assert hb.beat()
        assert err.getvalue().splitlines()[-1] == "wmr tune: tune: compiling the test program, 8 s"
        print("a line", file=sys.stderr)  # any write is output: the clock restarts
        clock.t += 1.0
        assert not hb.beat()
    finally:
        H._active = None


def test_heartbeat_context_restores_the_streams_and_stops():
    import sys

    from tuning.store import heartbeat as H

    out, err = sys.stdout, sys.stderr
    with H.Heartbeat("wmr x") as hb:
        assert isinstance(sys.stderr, H._Tracked) and H._active is hb
    assert 0.0 <= H.process_age() < 3600.0  # this process, started minutes ago
    aged = H.Heartbeat("wmr y", clock=lambda: 100.0, age=H.EVERY_S)
    assert aged.beat()  # the silence before the heartbeat began counts
    assert (sys.stdout, sys.stderr) == (out, err) and H._active is None
    assert not hb._thread.is_alive()
