"""The closed loop as a user would write it by hand: a plain scalar Numba loop, float64.

The benchmark's hand-written peer (issue 15, item 5): the same closed loop as
``wmr_jax.closed_loop`` with SMC-TD (docs/model.md: the loop; the law (37) with the
time-delay estimate (31); the weighted allocation of §5; the reduced dynamics of (9)),
ported line by line from the NumPy reference (tests/numpy_reference.py) to scalar float64
arithmetic inside one ``@njit(parallel=True)`` function with ``prange`` over scenarios.
It shares no code with wmr_jax; tests/test_numba_peer.py checks it against the JAX loop.

Restricted to the scenario features the benchmark uses: the |sin| payload of section IV
(amplitude, frequency and body offset per scenario) and wheel friction (viscous and
Coulomb per wheel, omega_c per scenario) on an ideal contact (no slip, no skid), ideal
sensing (no noise, no quantisation), no actuator model, no torque limit and no payload
steps (point masses). SMC-TD with the smooth (tanh) saturation and the weighted
allocation only. Torque held over each control period td (zero-order hold), ``substeps``
RK4 steps of the true plant in between; the plant's payload mass is evaluated at every
RK4 stage time (four per substep), as a first version would. A scenario whose state turns
non-finite or whose path error exceeds ``div_bound`` stops there (status 1 or 2) and keeps
its last good state, as in wmr_jax (status.py).

Usage: ``closed_loop(params, gains, ref_t, ref_q, ref_qd, ref_qdd, td, substeps, sin_amp,
sin_freq, sin_px, sin_py, viscous, coulomb, omega_c)`` with ``params_array``/``gains_array``
for the first two; returns (avg_path_err_mm (B,), final state (B, 7) = (x, y, phi,
theta_r, theta_l, thd_r, thd_l), status (B,) int).
numba is an optional benchmark extra (pip install "wmr-jax[bench]"), not a dependency.
Numba's defaults otherwise (no fastmath, error_model 'python'); the compiled loop is cached
in benchmarks/__pycache__ (``cache=True``): it compiles (about 10 s) on the first call
after an edit, and later processes load it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

__all__ = ["closed_loop", "gains_array", "params_array"]

_P = ("m", "K", "I", "Iw", "d", "b", "r", "K_y")


def params_array(p) -> np.ndarray:
    """RobotParams -> float64 (8,) array (m, K, I, Iw, d, b, r, K_y)."""
    return np.array([float(getattr(p, k)) for k in _P], dtype=np.float64)


def gains_array(g) -> np.ndarray:
    """Gains -> float64 (4, 5) array, rows lam, psi, eps, w."""
    return np.stack(
        [np.asarray(getattr(g, k), dtype=np.float64) for k in ("lam", "psi", "eps", "w")]
    )


@njit(inline="always")
def _velocity(r, b, d, phi, wr, wl):
    """qd = S(phi) eta (ideal contact): (xd, yd, phid); the wheel rows are eta itself."""
    v = 0.5 * (r * wr + r * wl)
    w = (r * wr - r * wl) / b
    lat = d * w
    c, s = math.cos(phi), math.sin(phi)
    return v * c - lat * s, v * s + lat * c, w


@njit(inline="always")
def _plant(p, pay, fr, t, phi, wr, wl, tau_r, tau_l):
    """Right-hand side of the true plant: (xd, yd, phid, thd_r, thd_l, thdd_r, thdd_l).

    ``pay`` = (sin_amp, sin_freq, sin_px, sin_py), ``fr`` = (vis_r, vis_l, cou_r, cou_l,
    omega_c). The |sin| mass by the parallel-axis theorem, then the reduced dynamics about
    the axle midpoint (tests/numpy_reference.py, ``with_payload`` and ``plant``)."""
    m0, K0, I0, Iw, d, b, r, Ky0 = p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7]
    amp, freq, spx, spy = pay
    vis_r, vis_l, cou_r, cou_l, omc = fr
    mp = amp * abs(math.sin(2.0 * math.pi * freq * t))
    gx, gy = spx - d, spy
    m = m0 + mp
    K = K0 - mp * gx
    I = I0 + mp * (gx * gx + gy * gy)
    Ky = Ky0 - mp * gy
    J = I + m * d * d - 2.0 * K * d  # yaw inertia about the axle midpoint
    mx = m * d - K  # first moment about the axle midpoint
    xd, yd, w = _velocity(r, b, d, phi, wr, wl)
    v = 0.5 * (r * wr + r * wl)
    al_r, al_l = 0.5 * r, 0.5 * r  # dv/d etad
    be_r, be_l = r / b, -r / b  # dw/d etad
    h11 = m * al_r * al_r + 2.0 * Ky * al_r * be_r + J * be_r * be_r + Iw
    h22 = m * al_l * al_l + 2.0 * Ky * al_l * be_l + J * be_l * be_l + Iw
    h12 = m * al_r * al_l + Ky * (al_r * be_l + be_r * al_l) + J * be_r * be_l
    Ff0 = -mx * w * w
    Nq0 = mx * w * v
    rhs_r = tau_r - (vis_r * wr + cou_r * math.tanh(wr / omc)) - al_r * Ff0 - be_r * Nq0
    rhs_l = tau_l - (vis_l * wl + cou_l * math.tanh(wl / omc)) - al_l * Ff0 - be_l * Nq0
    det = h11 * h22 - h12 * h12
    return (
        xd,
        yd,
        w,
        wr,
        wl,
        (h22 * rhs_r - h12 * rhs_l) / det,
        (h11 * rhs_l - h12 * rhs_r) / det,
    )


@njit(inline="always")
def _axpy(a, k, y):
    """y + a k for 7-tuples."""
    return (
        y[0] + a * k[0],
        y[1] + a * k[1],
        y[2] + a * k[2],
        y[3] + a * k[3],
        y[4] + a * k[4],
        y[5] + a * k[5],
        y[6] + a * k[6],
    )


@njit(inline="always")
def _rk4(p, pay, fr, t, h, y, tau_r, tau_l):
    """One classical RK4 step of size h from (t, y), torque held; y a 7-tuple."""
    k1 = _plant(p, pay, fr, t, y[2], y[5], y[6], tau_r, tau_l)
    y2 = _axpy(0.5 * h, k1, y)
    k2 = _plant(p, pay, fr, t + 0.5 * h, y2[2], y2[5], y2[6], tau_r, tau_l)
    y3 = _axpy(0.5 * h, k2, y)
    k3 = _plant(p, pay, fr, t + 0.5 * h, y3[2], y3[5], y3[6], tau_r, tau_l)
    y4 = _axpy(h, k3, y)
    k4 = _plant(p, pay, fr, t + h, y4[2], y4[5], y4[6], tau_r, tau_l)
    c = h / 6.0
    return (
        y[0] + c * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
        y[1] + c * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
        y[2] + c * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
        y[3] + c * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]),
        y[4] + c * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4]),
        y[5] + c * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5]),
        y[6] + c * (k1[6] + 2.0 * k2[6] + 2.0 * k3[6] + k4[6]),
    )


@njit(inline="always")
def _smctd(p, hinv, gn, k, td, y, qd_prev, qdm, ref_q, ref_qd, ref_qdd):
    """The SMC-TD increment (37) with the weighted allocation (nominal model, ideal
    contact; ``hinv`` = (i11, i12, i22) of its constant H^-1): returns (dtau_r,
    dtau_l) and writes the measured velocity into ``qdm``.

    a = qdd^d - lam ed - psi tanh(s / eps) - (qd - qd_prev) / td, s = ed + lam e,
    e = q - q^d (heading wrapped); dtau = (G^T W G)^-1 G^T W a, G = S(phi) H^-1."""
    d, b, r = p[4], p[5], p[6]
    i11, i12, i22 = hinv
    qdm[0], qdm[1], qdm[2] = _velocity(r, b, d, y[2], y[5], y[6])
    qdm[3], qdm[4] = y[5], y[6]
    c, s = math.cos(y[2]), math.sin(y[2])
    kk = d / b
    a11 = a12 = a22 = b1 = b2 = 0.0
    for i in range(5):
        e = y[i] - ref_q[k, i]
        if i == 2:
            e = math.atan2(math.sin(e), math.cos(e))
        ed = qdm[i] - ref_qd[k, i]
        sl = ed + gn[0, i] * e
        a = ref_qdd[k, i] - gn[0, i] * ed - gn[1, i] * math.tanh(sl / gn[2, i])
        a -= (qdm[i] - qd_prev[i]) / td
        if i == 0:
            s1, s2 = r * (0.5 * c - kk * s), r * (0.5 * c + kk * s)
        elif i == 1:
            s1, s2 = r * (0.5 * s + kk * c), r * (0.5 * s - kk * c)
        elif i == 2:
            s1, s2 = r / b, -r / b
        elif i == 3:
            s1, s2 = 1.0, 0.0
        else:
            s1, s2 = 0.0, 1.0
        g1 = s1 * i11 + s2 * i12
        g2 = s1 * i12 + s2 * i22
        wi = gn[3, i]
        a11 += wi * g1 * g1
        a12 += wi * g1 * g2
        a22 += wi * g2 * g2
        b1 += wi * g1 * a
        b2 += wi * g2 * a
    det = a11 * a22 - a12 * a12
    return (a22 * b1 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det


@njit
def _nominal_hinv(p):
    """H^-1 of the nominal wheel-space inertia H = S^T M S (ideal contact) as (i11, i12,
    i22): the allocation's constant part."""
    m, K, I, Iw, d, b, r, Ky = p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7]
    J = I + m * d * d - 2.0 * K * d
    al, be = 0.5 * r, r / b
    h11 = m * al * al + 2.0 * Ky * al * be + J * be * be + Iw
    h22 = m * al * al - 2.0 * Ky * al * be + J * be * be + Iw
    h12 = m * al * al - J * be * be
    det = h11 * h22 - h12 * h12
    return h22 / det, -h12 / det, h11 / det


@njit(parallel=True, cache=True)
def closed_loop(
    params,
    gains,
    ref_t,
    ref_q,
    ref_qd,
    ref_qdd,
    td,
    substeps,
    sin_amp,
    sin_freq,
    sin_px,
    sin_py,
    viscous,
    coulomb,
    omega_c,
    div_bound=1.0,
):
    """All scenarios (``prange``): per scenario, the SMC-TD torque every td and
    ``substeps`` RK4 steps of the true plant under it. Per-scenario arrays: sin_amp,
    sin_freq, sin_px, sin_py, omega_c (B,); viscous, coulomb (B, 2). Returns
    (avg_path_err_mm (B,), final state (B, 7), status (B,))."""
    nb = sin_amp.shape[0]
    n = ref_t.shape[0] - 1
    h = td / substeps
    r, b, d = params[6], params[5], params[4]
    hinv = _nominal_hinv(params)
    avg = np.zeros(nb)
    final = np.empty((nb, 7))
    status = np.zeros(nb, np.int64)
    for j in prange(nb):
        pay = (sin_amp[j], sin_freq[j], sin_px[j], sin_py[j])
        fr = (viscous[j, 0], viscous[j, 1], coulomb[j, 0], coulomb[j, 1], omega_c[j])
        y = (
            ref_q[0, 0],
            ref_q[0, 1],
            ref_q[0, 2],
            ref_q[0, 3],
            ref_q[0, 4],
            ref_qd[0, 3],
            ref_qd[0, 4],
        )
        qd_prev = np.empty(5)
        qdm = np.empty(5)
        qd_prev[0], qd_prev[1], qd_prev[2] = _velocity(r, b, d, y[2], y[5], y[6])
        qd_prev[3], qd_prev[4] = y[5], y[6]
        tau_r = tau_l = 0.0
        sum_ep = 0.0
        n_ok = 0
        for k in range(n):
            dr, dl = _smctd(params, hinv, gains, k, td, y, qd_prev, qdm, ref_q, ref_qd, ref_qdd)
            tr, tl = tau_r + dr, tau_l + dl
            y1 = y
            for i in range(substeps):
                y1 = _rk4(params, pay, fr, ref_t[k] + i * h, h, y1, tr, tl)
            ex, ey = y1[0] - ref_q[k + 1, 0], y1[1] - ref_q[k + 1, 1]
            finite = math.isfinite(tr) and math.isfinite(tl)
            for v in y1:
                finite = finite and math.isfinite(v)
            if not finite:
                status[j] = 1
                break
            if not ex * ex + ey * ey <= div_bound * div_bound:
                status[j] = 2
                break
            sum_ep += math.sqrt(ex * ex + ey * ey)
            n_ok += 1
            y = y1
            tau_r, tau_l = tr, tl
            for i in range(5):
                qd_prev[i] = qdm[i]
        avg[j] = 1e3 * sum_ep / max(n_ok, 1)
        for i in range(7):
            final[j, i] = y[i]
    return avg, final, status
