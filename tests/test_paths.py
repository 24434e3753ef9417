"""References: constraint consistency, exact derivatives, the paper's geometry."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wmr_jax as W
from wmr_jax import paths
from wmr_jax.model import dynamics as D

pytestmark = pytest.mark.usefixtures("x64")

P = W.RobotParams.drishti


def _residual(p, ref):
    A = jax.vmap(lambda q: D.constraint_matrix(p, q))(ref.q)
    return float(jnp.max(jnp.abs(jnp.einsum("tij,tj->ti", A, ref.qd))))


def _assert_consistent(p, ref, td):
    """The reference meets the constraints, and its qd and qdd are the time derivatives of
    q and qd (central differences agree to O(td^2))."""
    assert _residual(p, ref) < 1e-12
    fd_q = (ref.q[2:] - ref.q[:-2]) / (2 * td)
    fd_qd = (ref.qd[2:] - ref.qd[:-2]) / (2 * td)
    scale_q = float(jnp.max(jnp.abs(ref.qd))) + 1
    scale_qd = float(jnp.max(jnp.abs(ref.qdd))) + 1
    assert float(jnp.max(jnp.abs(fd_q - ref.qd[1:-1]))) < 2e-3 * scale_q
    assert float(jnp.max(jnp.abs(fd_qd - ref.qdd[1:-1]))) < 5e-3 * scale_qd


@pytest.mark.parametrize("make", [paths.circle, paths.lawnmower, paths.figure8])
def test_consistent_references_satisfy_constraints_and_derivatives(make):
    p = P()
    path = make()
    td = 0.05
    ref = path.sample(p, path.t_final, td)
    assert ref.q.shape == (int(round(path.t_final / td)) + 1, 5)
    _assert_consistent(p, ref, td)


def test_circle_geometry():
    p = P()
    ref = paths.circle().sample(p, 25.0, 0.1)
    # the reference point rides the R = 1.5 circle centred at (0, 1.5), starting at (1.5, 1.5)
    rad = jnp.hypot(ref.q[:, 0], ref.q[:, 1] - 1.5)
    np.testing.assert_allclose(rad, 1.5, atol=1e-12)
    np.testing.assert_allclose(ref.q[0, :2], [1.5, 1.5], atol=1e-12)
    # heading phi = w t + pi/2 - asin(d/R), constant wheel rates
    np.testing.assert_allclose(
        ref.q[:, 2], 0.25 * ref.t + np.pi / 2 - np.arcsin(0.1 / 1.5), atol=1e-9
    )
    np.testing.assert_allclose(ref.qd[:, 3], ref.qd[0, 3], atol=1e-12)
    assert float(ref.qd[0, 3]) > float(ref.qd[0, 4]) > 0  # turning left, both forward


def test_literal_circle_violates_constraints():
    """The printed circle faces +x while it leaves (1.5, 1.5) along +y (docs/model.md §7)."""
    p = P()
    ref = paths.circle(literal=True).sample(p, 25.0, 0.1)
    np.testing.assert_allclose(ref.q[0], [1.5, 1.5, 0, 0, 0], atol=1e-12)
    assert _residual(p, ref) > 0.3


def test_lawnmower_wheel_rates_are_the_square_wave():
    p = P()
    ref = paths.lawnmower().sample(p, 50.0, 0.1)
    t = ref.t
    np.testing.assert_allclose(ref.qd[:, 3], paths.square_wave(t), atol=1e-12)
    np.testing.assert_allclose(ref.qd[:, 4], paths.square_wave(t - 12.5), atol=1e-12)
    np.testing.assert_allclose(ref.q[0], 0, atol=1e-12)

    # phi = (r/b) int (wr - wl) dt
    def wr(s):
        return paths.square_wave(s)

    ts = jnp.linspace(0, 50, 20001)
    integrand = p.r / p.b * (wr(ts) - wr(ts - 12.5))
    trap = 0.5 * (integrand[1:] + integrand[:-1]) * (ts[1] - ts[0])
    phi = jnp.concatenate([jnp.zeros(1), jnp.cumsum(trap)])
    np.testing.assert_allclose(ref.q[:, 2], jnp.interp(t, ts, phi), atol=1e-6)
    # the square wave swings between c = 1.6 and a = 3 rad/s (Fourier ringing aside)
    sq = paths.square_wave(jnp.asarray([0.0, 12.5]))
    np.testing.assert_allclose(sq, [3.0, 1.6], atol=0.1)


def test_user_planar_path_follows_the_curve():
    p = P()
    path = paths.planar(lambda t: (0.3 * t, 0.5 * jnp.sin(0.2 * t)), size_m=1.0, t_final=20.0)
    ref = path.sample(p, 20.0, 0.1)
    np.testing.assert_allclose(ref.q[:, 0], 0.3 * ref.t, atol=1e-12)
    assert _residual(p, ref) < 1e-12


def test_unknown_path_name():
    with pytest.raises(ValueError, match="unknown path 'square'"):
        paths.get("square")


# ------------------------------------------------------------------ CSV / waypoint paths
import math  # noqa: E402
import os  # noqa: E402

EXAMPLES = os.path.join(os.path.dirname(__file__), "..", "examples")


def _write_csv(path, t, x, y, header="t,x,y"):
    with open(path, "w") as f:
        f.write(header + "\n")
        for a, b, c in zip(t, x, y, strict=False):
            f.write(f"{float(a)!r},{float(b)!r},{float(c)!r}\n")
    return path


def test_csv_sampled_from_the_circle_reproduces_the_circle(tmp_path):
    """Waypoints every h = 0.5 s of the built-in circle. Bounds (clamped cubic spline,
    Hall & Meyer 1976, M4 = max|f''''| = R w^4) plus the end-slope error of the
    five-point (quartic) end fit, delta = h^4 M5 / 5 (M5 = R w^5), which moves values by
    <= h delta / 4, slopes by <= delta and second derivatives by <= 4 delta / h:
        |x - x_s| <= 5/384 h^4 M4 + h delta / 4,  |x' - x_s'| <= h^3/24 M4 + delta,
        |x'' - x_s''| <= 3/8 h^2 M4 + 4 delta / h.
    The heading integrates (6) driven by the velocity error e1: |d phi| <= e1 / speed (initial
    tangent) + d |d kappa| / sqrt(1 - (d kappa)^2) (initial curvature correction, d kappa <=
    e2 / speed^2 + 2 e1 kappa / speed) + e1 / v_axle (forced response of the stable (6)).
    Heading and wheel rates follow: |d phid| <= (e1 + speed |d phi|) / d, wheel rates
    <= (e1 + speed |d phi| + b/2 |d phid|) / r."""
    p = P()
    R, w, h = 1.5, 0.25, 0.5
    t = np.arange(0.0, 25.0 + 1e-9, h)
    f = _write_csv(tmp_path / "circle.csv", t, R * np.cos(w * t), R + R * np.sin(w * t))
    path = paths.from_csv(f)
    assert path.origin == (R, R)  # the local frame of the first waypoint
    ref = path.sample(p, 25.0, 0.1)
    ref = ref._replace(q=ref.q.at[:, :2].add(np.asarray(path.origin)))
    ref0 = paths.circle().sample(p, 25.0, 0.1)
    M4, M5 = R * w**4, R * w**5
    delta = h**4 * M5 / 5
    e0 = 5 / 384 * h**4 * M4 + h * delta / 4
    e1 = h**3 / 24 * M4 + delta
    e2 = 3 / 8 * h**2 * M4 + 4 * delta / h

    def err(a, b):
        return np.max(np.abs(np.asarray(a) - np.asarray(b)), axis=0)

    assert np.all(err(ref.q[:, :2], ref0.q[:, :2]) <= e0)
    assert np.all(err(ref.qd[:, :2], ref0.qd[:, :2]) <= e1)
    assert np.all(err(ref.qdd[:, :2], ref0.qdd[:, :2]) <= e2)
    d, b, r = float(p.d), float(p.b), float(p.r)
    speed, kappa = R * w, 1 / R
    v_axle = w * math.sqrt(R**2 - d**2)
    dkappa = e2 / speed**2 + 2 * e1 * kappa / speed
    ephi = e1 / speed + d * dkappa / math.sqrt(1 - (d * kappa) ** 2) + e1 / v_axle
    ephid = (e1 + speed * ephi) / d
    assert float(err(ref.q[:, 2], ref0.q[:, 2])) <= ephi
    assert float(err(ref.qd[:, 2], ref0.qd[:, 2])) <= ephid
    assert np.all(err(ref.qd[:, 3:5], ref0.qd[:, 3:5]) <= (e1 + speed * ephi + b / 2 * ephid) / r)


@pytest.mark.parametrize("d", [0.10, 0.0])
def test_csv_path_is_constraint_consistent_with_exact_derivatives(d):
    p = P()._replace(d=d)
    path = paths.from_csv(os.path.join(EXAMPLES, "path_s_curve.csv"), params=p)
    assert path.name == "path_s_curve" and path.t_final == 45.0
    td = 0.05
    ref = path.sample(p, 45.0, td)
    _assert_consistent(p, ref, td)
    # the reference passes through the waypoints
    data = np.loadtxt(
        os.path.join(EXAMPLES, "path_s_curve.csv"), delimiter=",", comments="#", skiprows=3
    )
    np.testing.assert_allclose(np.asarray(ref.q[::10, :2]), data[:, 1:], atol=1e-12)
    if d == 0:  # heading = tangent direction
        np.testing.assert_allclose(
            np.asarray(ref.q[:, 2]),
            np.arctan2(np.asarray(ref.qd[:, 1]), np.asarray(ref.qd[:, 0])),
            atol=1e-6,
        )
    with pytest.raises(ValueError, match="past the end"):
        path.sample(p, 46.0, td)


@pytest.mark.slow
def test_waypoints_with_speed_and_in_simulate():
    pts = np.array([[0, 0], [1, 0.2], [2, 0.0], [3, -0.2], [4, 0.0]], float)
    path = paths.from_waypoints(pts, speed=0.25)
    assert path.t_final == pytest.approx(np.sum(np.hypot(*np.diff(pts, axis=0).T)) / 0.25)
    res = W.simulate(path, "smctd", t_final=4.0)
    assert int(res.status) == W.OK and float(res.metrics["max_path_err_mm"]) < 5.0


def _bad(tmp_path, name, t, x, y):
    return _write_csv(tmp_path / name, t, x, y)


def test_bad_paths_are_refused_saying_where(tmp_path):
    t = np.arange(0.0, 10.01, 0.5)
    ok_x, ok_y = 0.2 * t, 0.1 * np.sin(0.3 * t)
    cases = []
    tb = t.copy()
    tb[7] = tb[6]
    cases.append((_bad(tmp_path, "mono.csv", tb, ok_x, ok_y), r"line 9: t must increase"))
    yb = ok_y.copy()
    yb[4] = np.nan
    cases.append((_bad(tmp_path, "nan.csv", t, ok_x, yb), r"line 6: y is not finite"))
    xc = 1.0 - (t - 5.0) ** 2 / 25.0  # forward then back along x: a cusp / stop at t = 5
    cases.append(
        (_bad(tmp_path, "cusp.csv", t, xc, 0 * t), r"near t = (4.9[0-9]*|5) s.*(speed|cusp)")
    )
    xs = np.where(t < 4, 0.2 * t, 0.8)
    xs = np.where(t > 6, 0.8 + 0.2 * (t - 6), xs)
    cases.append((_bad(tmp_path, "stop.csv", t, xs, 0 * t), r"near t = [3-7].*(speed|cusp)"))
    cases.append((_bad(tmp_path, "fast.csv", t, 3.0 * t, 0 * t), r"speed 3 m/s is above v_max"))
    ts = np.arange(0.0, 10.01, 0.25)
    cases.append(
        (
            _bad(tmp_path, "tight.csv", ts, 0.05 * np.cos(ts), 0.05 * np.sin(ts)),
            r"turn radius 0.0[45][0-9]* m is not above.*d = 0.1",
        )
    )
    for f, msg in cases:
        with pytest.raises(ValueError, match=msg) as e:
            paths.from_csv(f)
        assert os.path.basename(str(f)) in str(e.value)


def test_bad_csv_files(tmp_path):
    def write(name, data):
        f = tmp_path / name
        f.write_bytes(data)
        return f

    cases = [
        (write("hdr.csv", b"a,x,y\n0,0,0\n"), r"header must name the columns t \(or time\), x, y"),
        (write("two.csv", b"t,time,x,y\n0,0,0,0\n"), "the header names t twice"),
        (write("few.csv", b"t,x,y\n0,0,0\n1,1,0\n2,2,0\n"), "at least 4 waypoints"),
        (write("cols.csv", b"t,x,y\n0,0,0\n1,1\n"), "line 3: expected 3 values"),
        (write("num.csv", b"t,x,y\n0,0,0\n1,abc,0\n"), "line 3, column x: 'abc'"),
        (write("enc.csv", b"t,x,y\n0,0,0\n1,1,\xff\n"), "not UTF-8"),
        (write("empty.csv", b"# nothing\n"), "empty"),
    ]
    for f, msg in cases:
        with pytest.raises(ValueError, match=msg) as e:
            paths.from_csv(f)
        assert f.name in str(e.value)
    with pytest.raises(ValueError, match="cannot read path file"):
        paths.from_csv(tmp_path / "missing.csv")
    with pytest.raises(ValueError, match="wheel rate"):
        paths.from_csv(os.path.join(EXAMPLES, "path_s_curve.csv"), wheel_rate_max=1.0)
