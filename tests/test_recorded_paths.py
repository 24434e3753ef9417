"""Recorded paths (issue 27 item 3): a figure-eight logged at 20 Hz with 1 mm of position
noise is refused as it is, with a hint that it is noisy and which flag helps; accepted with
smoothing, and then within a few mm of the true curve; headers time,x,y and t,x,y,yaw."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from wmr_jax import paths
from wmr_jax.model.params import RobotParams
from wmr_jax.paths._recorded import smooth_positions

A, PERIOD, RATE, NOISE = 1.5, 40.0, 20.0, 1e-3  # the built-in figure-eight, 20 Hz, 1 mm


def _truth(t):
    w = 2 * math.pi / PERIOD
    return A * np.sin(w * t), 0.5 * A * np.sin(2 * w * t)


def _recorded(seed=0):
    t = np.arange(0.0, PERIOD + 1e-9, 1.0 / RATE)
    x, y = _truth(t)
    rng = np.random.default_rng(seed)
    return t, x + rng.normal(0, NOISE, t.size), y + rng.normal(0, NOISE, t.size)


def _write(path, header, cols):
    with open(path, "w") as f:
        f.write(header + "\n")
        for row in zip(*cols, strict=True):
            f.write(",".join(repr(float(v)) for v in row) + "\n")
    return str(path)


def test_noisy_recording_is_refused_at_its_first_infeasible_time_with_the_hint(tmp_path):
    t, x, y = _recorded()
    f = _write(tmp_path / "fig8.csv", "t,x,y", (t, x, y))
    with pytest.raises(ValueError) as e:
        paths.from_csv(f)
    msg = str(e.value)
    assert "fig8.csv" in msg and "--smooth" in msg and "noisy" in msg and "accepted" in msg, msg
    assert re.search(r"near t = [0-9.]+ s \(between line \d+ and line \d+\)", msg), msg
    # the robot's offset as the user wrote it, no float32 digits
    assert "d = 0.1 m" in msg and "0.10000000149" not in msg, msg


def test_refusal_names_the_first_infeasible_time_not_the_worst(tmp_path):
    """Two bumps too tight for d = 0.1 m: radius 0.07 m at t = 3 s, 0.02 m at t = 8 s."""
    t = np.arange(0.0, 11.0, 0.02)
    s = 0.1  # curvature 2 a / s^2 at a bump's top
    y = 0.07 * np.exp(-(((t - 3) / s) ** 2)) + 0.25 * np.exp(-(((t - 8) / s) ** 2))
    f = _write(tmp_path / "bumps.csv", "t,x,y", (t, t, y))
    with pytest.raises(ValueError) as e:
        paths.from_csv(f)
    tk = float(re.search(r"near t = ([0-9.e+-]+) s", str(e.value)).group(1))
    assert 2.5 < tk < 3.5, str(e.value)
    assert "do not look noisy" in str(e.value), str(e.value)  # clean: no smoothing hint


def test_smoothed_recording_is_accepted_and_close_to_the_true_curve(tmp_path):
    t, x, y = _recorded()
    p = paths.from_csv(_write(tmp_path / "fig8.csv", "t,x,y", (t, x, y)), smooth=NOISE)
    s = np.linspace(0.0, PERIOD, 2001)
    xy = np.asarray(p.xy(None, s), float) + np.asarray(p.origin)[:, None]
    tx, ty = _truth(s)
    err = np.hypot(xy[0] - tx, xy[1] - ty)
    assert np.sqrt(np.mean(err**2)) < 1.0e-3 and err.max() < 5e-3, (err.max(), err.mean())
    # far below the raw samples' own error (the noise), so smoothing removed noise
    raw = np.hypot(x - _truth(t)[0], y - _truth(t)[1])
    assert np.sqrt(np.mean(err**2)) < 0.6 * np.sqrt(np.mean(raw**2))


def test_smooth_positions_residual_equals_the_noise():
    t, x, _ = _recorded()
    xs = smooth_positions(t, x, NOISE)
    assert np.sqrt(np.mean((xs - x) ** 2)) == pytest.approx(NOISE, rel=0.01)


def test_clean_but_too_tight_path_says_smoothing_will_not_help(tmp_path):
    ts = np.arange(0.0, 10.01, 0.25)
    f = _write(tmp_path / "tight.csv", "t,x,y", (ts, 0.05 * np.cos(ts), 0.05 * np.sin(ts)))
    with pytest.raises(ValueError, match="turn radius") as e:
        paths.from_csv(f)
    assert "do not look noisy" in str(e.value) and "will not help" in str(e.value), str(e.value)


@pytest.mark.parametrize("header", ["time,x,y", "x,y,time", "t,x,y,frame,quality"])
def test_time_header_and_extra_columns(tmp_path, header):
    t = np.arange(0.0, 12.01, 0.5)
    cols = {"t": t, "time": t, "x": 0.2 * t, "y": 0.1 * np.sin(0.3 * t)}
    names = header.split(",")
    f = _write(tmp_path / "p.csv", header, [cols.get(n, 0 * t + 7.0) for n in names])
    p = paths.from_csv(f)
    assert p.t_final == pytest.approx(12.0)


@pytest.mark.parametrize("d", [0.1, 0.0])
def test_yaw_column_checked_against_the_model_heading(tmp_path, d):
    """t,x,y,yaw is accepted when yaw is the heading the path gives the robot, and refused
    (at the first sample off by more than YAW_TOL_DEG) when it is not."""
    R, w = 1.5, 0.25
    robot = RobotParams.drishti()._replace(d=d)
    t = np.arange(0.0, 20.01, 0.25)
    x, y = R * np.cos(w * t), R * np.sin(w * t)
    yaw = w * t + math.pi / 2 - math.asin(d / R)  # the axle's heading on the circle (docs §7)
    f = _write(tmp_path / "yaw.csv", "t,x,y,yaw", (t, x, y, yaw))
    paths.from_csv(f, params=robot)
    bad = yaw.copy()
    bad[30:] += math.radians(30)
    f = _write(tmp_path / "bad.csv", "t,x,y,heading", (t, x, y, bad))
    with pytest.raises(ValueError, match=r"line 32 .*differs by 30 degrees"):
        paths.from_csv(f, params=robot)


def test_smooth_argument_is_checked():
    t, x, y = _recorded()
    for bad in (0.0, -1e-3, math.inf, math.nan, True):
        with pytest.raises(ValueError, match="smooth must be a positive noise level"):
            paths.from_waypoints(np.stack([x, y], 1), t, smooth=bad)
    with pytest.raises(ValueError, match="at least 5 waypoints"):
        paths.from_waypoints(np.stack([x[:4], y[:4]], 1), t[:4], smooth=NOISE)
