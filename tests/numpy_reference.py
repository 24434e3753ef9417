"""A plain NumPy implementation of the closed loop (SMC-TD, weighted allocation), written
the way a user would first write it: one scenario at a time, a Python loop over control
steps and RK4 substeps, small NumPy arrays and ``np.linalg.solve`` for the 2x2 systems.

It shares no code with wmr_jax (it reads only parameter values and the sampled
reference), so it is an independent check of the JAX closed loop (tests/test_montecarlo.py)
and the baseline of benchmarks/bench_closed_loop.py. Sensor noise is not supported (the
JAX loop draws it with jax.random); encoder quantisation is.
"""

from __future__ import annotations

import math

import numpy as np


def _get(x):
    return np.asarray(x, dtype=np.float64)


def params_dict(p) -> dict:
    """RobotParams -> dict of floats."""
    return {k: float(getattr(p, k)) for k in ("m", "K", "I", "Iw", "d", "b", "r", "K_y")}


def scenario_dict(sc) -> dict:
    """wmr_jax Scenario (unbatched) -> nested dict of float64 arrays."""

    def f(nt):
        return {k: _get(v) for k, v in nt._asdict().items()}

    return {
        "payload": f(sc.payload),
        "friction": f(sc.friction),
        "slip": f(sc.slip),
        "skid": f(sc.skid),
        "sensing": f(sc.sensing),
        "tau_max": _get(sc.tau_max),
    }


def with_payload(p: dict, pl: dict, t: float) -> dict:
    """Point masses present at t plus the |sin| mass, by the parallel-axis theorem."""
    on = (t >= pl["t_on"]) & (t < pl["t_off"])
    mp = np.append(
        np.where(on, pl["mass"], 0.0),
        pl["sin_amp"] * abs(math.sin(2 * math.pi * pl["sin_freq"] * t)),
    )
    gx = np.append(pl["px"], pl["sin_px"]) - p["d"]
    gy = np.append(pl["py"], pl["sin_py"])
    q = dict(p)
    q["m"] = p["m"] + mp.sum()
    q["K"] = p["K"] - (mp * gx).sum()
    q["I"] = p["I"] + (mp * (gx**2 + gy**2)).sum()
    q["K_y"] = p["K_y"] - (mp * gy).sum()
    return q


def contact(r: float, slip: dict, skid: dict, t: float):
    """(a_r, a_l, a_r_dot, a_l_dot, v_sk, v_sk_dot) with bumps 16 u^2 (1-u)^2."""

    def bump(t0, dur):
        u = np.clip((t - t0) / dur, 0.0, 1.0)
        return 16 * u**2 * (1 - u) ** 2, 32 * u * (1 - u) * (1 - 2 * u) / dur

    b, db = bump(slip["t0"], slip["dur"])
    rr, rl = r * (1 + slip["r_err"][0]), r * (1 + slip["r_err"][1])
    bs, dbs = bump(skid["t0"], skid["dur"])
    return (
        rr * (1 - (slip["kappa_r"] * b).sum()),
        rl * (1 - (slip["kappa_l"] * b).sum()),
        -rr * (slip["kappa_r"] * db).sum(),
        -rl * (slip["kappa_l"] * db).sum(),
        (skid["v"] * bs).sum(),
        (skid["v"] * dbs).sum(),
    )


def plant(p: dict, c, fr: dict, tau, q, eta):
    """(qdot (5,), eta_dot (2,)) of the reduced body-frame dynamics."""
    ar, al, ard, ald, vsk, vskd = c
    m, Iw, d, b, Ky = p["m"], p["Iw"], p["d"], p["b"], p["K_y"]
    J = p["I"] + m * d * d - 2 * p["K"] * d  # yaw inertia about the axle midpoint
    mx = m * d - p["K"]  # first moment about the axle midpoint
    v = 0.5 * (ar * eta[0] + al * eta[1])
    w = (ar * eta[0] - al * eta[1]) / b
    lat = d * w + vsk
    phi = q[2]
    qd = np.array(
        [
            v * math.cos(phi) - lat * math.sin(phi),
            v * math.sin(phi) + lat * math.cos(phi),
            w,
            eta[0],
            eta[1],
        ]
    )
    alpha = np.array([0.5 * ar, 0.5 * al])  # dv/d etad
    beta = np.array([ar / b, -al / b])  # dw/d etad
    v0 = 0.5 * (ard * eta[0] + ald * eta[1])
    w0 = (ard * eta[0] - ald * eta[1]) / b
    H = (
        m * np.outer(alpha, alpha)
        + Ky * (np.outer(alpha, beta) + np.outer(beta, alpha))
        + J * np.outer(beta, beta)
        + Iw * np.eye(2)
    )
    Ff0 = m * v0 + Ky * w0 - mx * w * w - m * w * vsk
    Nq0 = J * w0 + Ky * v0 + mx * (w * v + vskd) - Ky * w * vsk
    tau_f = fr["viscous"] * eta + fr["coulomb"] * np.tanh(eta / fr["omega_c"])
    etad = np.linalg.solve(H, tau - tau_f - alpha * Ff0 - beta * Nq0)
    return qd, etad


def allocate(p: dict, phi: float, a, w):
    """tau = argmin sum_i w_i ((G tau)_i - a_i)^2, G = S(phi) H^-1 (nominal, ideal contact)."""
    r, b, d = p["r"], p["b"], p["d"]
    S = np.array(
        [
            [
                0.5 * r * math.cos(phi) - d * r / b * math.sin(phi),
                0.5 * r * math.cos(phi) + d * r / b * math.sin(phi),
            ],
            [
                0.5 * r * math.sin(phi) + d * r / b * math.cos(phi),
                0.5 * r * math.sin(phi) - d * r / b * math.cos(phi),
            ],
            [r / b, -r / b],
            [1.0, 0.0],
            [0.0, 1.0],
        ]
    )
    J = p["I"] + p["m"] * d * d - 2 * p["K"] * d
    alpha, beta = np.array([0.5 * r, 0.5 * r]), np.array([r / b, -r / b])
    H = (
        p["m"] * np.outer(alpha, alpha)
        + p["K_y"] * (np.outer(alpha, beta) + np.outer(beta, alpha))
        + J * np.outer(beta, beta)
        + p["Iw"] * np.eye(2)
    )
    G = S @ np.linalg.inv(H)
    W = np.diag(w)
    return np.linalg.solve(G.T @ W @ G, G.T @ W @ a)


def closed_loop(
    plant_p: dict,
    nominal: dict,
    gains: dict,
    sc: dict,
    ref_t,
    ref_q,
    ref_qd,
    ref_qdd,
    td: float,
    substeps: int,
    sat: str = "smooth",
    div_bound: float = 1.0,
):
    """One scenario. Returns (metrics dict in mm, status, q trajectory (N+1, 5))."""
    ref_t, ref_q, ref_qd, ref_qdd = map(_get, (ref_t, ref_q, ref_qd, ref_qdd))
    lam, psi, eps, wts = (_get(gains[k]) for k in ("lam", "psi", "eps", "w"))
    satf = np.tanh if sat == "smooth" else (lambda x: np.clip(x, -1, 1))
    h = td / substeps
    n = len(ref_t) - 1
    q, eta = ref_q[0].copy(), ref_qd[0, 3:5].copy()
    quant = sc["sensing"]["quant_q"]

    def measure(q, t):
        c = contact(plant_p["r"], sc["slip"], sc["skid"], t)
        qd, _ = plant(
            with_payload(plant_p, sc["payload"], t), c, sc["friction"], np.zeros(2), q, eta
        )
        qm = np.where(quant > 0, np.round(q / np.where(quant > 0, quant, 1)) * quant, q)
        return qm, qd

    tau_prev = np.zeros(2)
    _, qd_prev = measure(q, 0.0)
    errs, status, qs = [], 0, [q.copy()]
    for k in range(n):
        t = ref_t[k]
        qm, qdm = measure(q, t)
        e = qm - ref_q[k]
        e[2] = math.atan2(math.sin(e[2]), math.cos(e[2]))
        ed = qdm - ref_qd[k]
        s = ed + lam * e
        a_star = ref_qdd[k] - lam * ed - psi * satf(s / eps)
        qdd_est = (qdm - qd_prev) / td
        tau = np.clip(
            tau_prev + allocate(nominal, qm[2], a_star - qdd_est, wts),
            -sc["tau_max"],
            sc["tau_max"],
        )
        qd_prev = qdm

        def f(tt, qq, ee, tau=tau):
            c = contact(plant_p["r"], sc["slip"], sc["skid"], tt)
            return plant(with_payload(plant_p, sc["payload"], tt), c, sc["friction"], tau, qq, ee)

        for i in range(substeps):
            t0 = t + i * h
            k1 = f(t0, q, eta)
            k2 = f(t0 + h / 2, q + h / 2 * k1[0], eta + h / 2 * k1[1])
            k3 = f(t0 + h / 2, q + h / 2 * k2[0], eta + h / 2 * k2[1])
            k4 = f(t0 + h, q + h * k3[0], eta + h * k3[1])
            q = q + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            eta = eta + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        ex, ey = q[0] - ref_q[k + 1, 0], q[1] - ref_q[k + 1, 1]
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(eta))):
            status = 1
            break
        if math.hypot(ex, ey) > div_bound:
            status = 2
            break
        errs.append(math.hypot(ex, ey))
        tau_prev = tau
        qs.append(q.copy())
    errs = np.asarray(errs)
    metrics = {
        "avg_path_err_mm": 1e3 * errs.mean() if errs.size else 0.0,
        "max_path_err_mm": 1e3 * errs.max() if errs.size else 0.0,
    }
    return metrics, status, np.asarray(qs)
