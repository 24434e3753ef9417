"""Payload placements that keep the loaded robot standing (wmr_jax/model/placement.py):
the worst corner by hand, the shrunk ranges on rear-caster robots no other test uses,
every drawn scenario inside the support polygon, and a range that tips refused."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
import pytest

import wmr_jax as W
from wmr_jax.model import distributions as D
from wmr_jax.model import placement as PL
from wmr_jax.model import robot as R
from wmr_jax.model._robot_file import support_margin, support_polygon

DRISHTI = R.Robot(W.RobotParams.drishti(), caster_x=-0.374)
# the small robot: 1.55 kg, COM 6 mm behind the axle, r 0.033 m, track 0.288 m,
# two ball casters 0.177 m behind; and a one-caster robot of 8 kg
_FILE = """[robot]
name = "{0}"
mass = {1}
com_x = {2}
inertia_com = {3}
wheel_inertia = {4}
wheel_radius = {5}
track_width = {6}
point_offset = {7}
{8}
"""
SMALL = _FILE.format("small", 1.55, -0.006, 0.012, 2.0e-5, 0.033, 0.288, 0.05,
                     "casters = [[-0.177, 0.06], [-0.177, -0.06]]")  # fmt: skip
ONE = _FILE.format("one", 8.0, -0.04, 0.15, 4.0e-4, 0.06, 0.30, 0.08, "caster_x = -0.25")


def test_drishtis_worst_corner_by_hand():
    """12 kg carried at (0.2, -0.15) m and the 4 kg step at (0.2, 0.15) m on 35 kg at
    (-0.05, 0): x = (35 (-0.05) + 16 (0.2)) / 51 = 0.02843 m, y = (12 (-0.15) + 4 (0.15))
    / 51 = -0.02353 m; the wheel line x = 0 is the nearest edge: 0.02843 m outside."""
    old = dataclasses.replace(D.preset("paper", 10.0), payload_px=(-0.30, 0.20))  # before 36
    with pytest.raises(ValueError) as e:
        PL.check(old, DRISHTI, "here")
    msg = str(e.value)
    assert "(0.0284, -0.0235) m, 0.0284 m outside" in msg and msg.startswith("here:")
    mg, c = min(PL.corners(old, DRISHTI), key=lambda t: t[0])
    assert mg == pytest.approx(-(35 * -0.05 + 16 * 0.2) / 51, rel=1e-12)
    assert (c["payload_mass"], c["step_mass"], c["sin_mass"]) == (12.0, 4.0, 0.0)


@pytest.mark.parametrize("text", [SMALL, ONE], ids=["two casters", "one caster"])
def test_the_default_distribution_keeps_every_drawn_scenario_standing(tmp_path, text):
    """The scaled default is narrowed until its worst corner keeps the stated margin
    (exactly: the bisection's end is tight), its behind end untouched; 256 drawn
    scenarios, each with its masses on or off, keep the loaded centre of mass inside."""
    f = tmp_path / "r.toml"
    f.write_text(text)
    r = R.load(f)
    wide = dataclasses.replace(D.preset("paper", 10.0), payload_px=(-0.30, 0.20))  # before 36
    raw = R.scaled(wide, r)
    assert min(m for m, _ in PL.corners(raw, r)) < 0  # the old default, scaled, tips
    margin = PL.margin_for(r, R.scale_factors(r)["length"])
    assert 0 < margin <= PL.REST_MARGIN
    d = PL.shrunk(raw, r, margin)  # what R.distribution does to the scaled default
    worst = min(m for m, _ in PL.corners(d, r))
    assert worst >= margin - 1e-12 and worst == pytest.approx(margin, abs=1e-9)
    assert d.payload_px[0] == raw.payload_px[0] and d.payload_px[1] < raw.payload_px[1]
    today = R.distribution(r, None, 10.0)  # today's default (+0.045 m on Drishti), scaled
    assert min(m for m, _ in PL.corners(today, r)) >= margin - 1e-12
    batch, _ = D.sample(d, jax.random.PRNGKey(0), 256)
    p, pl = r.params.to_dict(), jax.tree_util.tree_map(np.asarray, batch.scenario.payload)
    poly = support_polygon(p["b"], r.casters)
    xg, yg = p["d"] - p["K"] / p["m"], -p["K_y"] / p["m"]
    for i in range(256):
        for on in ((1, 1, 1), (1, 0, 1), (1, 1, 0), (1, 0, 0)):  # carried, step, |sin|
            ms = np.array([pl.mass[i, 0] * on[0], pl.mass[i, 1] * on[1], pl.sin_amp[i] * on[2]])
            xs = np.array([pl.px[i, 0], pl.px[i, 1], pl.sin_px[i]])
            ys = np.array([pl.py[i, 0], pl.py[i, 1], pl.sin_py[i]])
            tot = p["m"] + ms.sum()
            cx, cy = (p["m"] * xg + ms @ xs) / tot, (p["m"] * yg + ms @ ys) / tot
            assert support_margin(poly, cx, cy) > 0.9 * margin, (i, on, cx, cy)


def test_an_uncertainty_range_that_tips_the_robot_is_refused(tmp_path):
    f = tmp_path / "r.toml"
    f.write_text(ONE + "[uncertainty]\npayload_px = [0.0, 0.3]\n")
    r = R.load(f)
    with pytest.raises(
        ValueError, match=r"robot 'one': \[uncertainty\]: payload_px = \[0.0, 0.3\]"
    ):
        R.distribution(r, None, 10.0)
    ok = tmp_path / "ok.toml"
    ok.write_text(ONE + "[uncertainty]\npayload_px = [-0.2, -0.05]\n")
    assert R.distribution(R.load(ok), None, 10.0).payload_px == (-0.2, -0.05)
