"""SMC-TD (37) / TDC as firmware runs it, in plain NumPy: a reference independent of JAX.

The same law as the C header of ``wmr export --format c`` (wmr_jax/io/export_c.py), one step
per call with the state inside (docs/model.md §4-5):

    first step:  qd_prev = qd_0, tau_prev = 0     (so the estimate (qd_0 - qd_0)/td is 0)
    e   = q - q^d, heading wrapped: e_phi - 2 pi round(e_phi / 2 pi)
    s   = ed + lam e,  a* = qdd^d - lam ed - psi sat(s / eps)   (psi = 0 for TDC)
    tau = clip(tau_prev + alloc(a* - (qd - qd_prev) / td), -torque_max, torque_max)
    qd_prev = qd, tau_prev = tau

``alloc`` is the weighted least squares through G(phi) = S(phi) (S^T M_hat S)^-1 of the
nominal model (the 2x2 normal equation written out) or the literal rows Iw a[3:5].
Imports NumPy only (tests/test_c_law.py checks), so it is a check on the JAX controller,
not a copy of it.
"""

from __future__ import annotations

import math

import numpy as np

NOMINAL_KEYS = ("m", "K", "I", "Iw", "d", "b", "r", "K_y")


def input_map(nom: dict, phi: float):
    """Columns g1, g2 of G(phi) = S(phi) H^-1 (5,) each, H = S^T M_hat S, for the nominal
    model ``nom`` (a dict of NOMINAL_KEYS)."""
    m, K, I, Iw, d, b, r, Ky = (float(nom[k]) for k in NOMINAL_KEYS)
    J = I + m * d**2 - 2.0 * K * d  # yaw inertia about the axle midpoint
    ar, br = 0.5 * r, r / b
    h11 = m * ar**2 + 2.0 * Ky * ar * br + J * br**2 + Iw
    h22 = m * ar**2 + 2.0 * Ky * ar * (-br) + J * br**2 + Iw
    h12 = m * ar * ar + Ky * (ar * (-br) + br * ar) + J * br * (-br)
    det = h11 * h22 - h12 * h12
    i11, i12, i22 = h22 / det, -h12 / det, h11 / det
    s, c, k = math.sin(phi), math.cos(phi), d / b
    S1 = np.array([r * (0.5 * c - k * s), r * (0.5 * s + k * c), r / b, 1.0, 0.0])
    S2 = np.array([r * (0.5 * c + k * s), r * (0.5 * s - k * c), -r / b, 0.0, 1.0])
    return S1 * i11 + S2 * i12, S1 * i12 + S2 * i22


def weighted(nom: dict, phi: float, a, w):
    """argmin_tau sum_i w_i ((G tau)_i - a_i)^2 by the 2x2 normal equation."""
    g1, g2 = input_map(nom, phi)
    a, w = np.asarray(a, float), np.asarray(w, float)
    a11, a12, a22 = np.sum(w * g1 * g1), np.sum(w * g1 * g2), np.sum(w * g2 * g2)
    b1, b2 = np.sum(w * g1 * a), np.sum(w * g2 * a)
    det = a11 * a22 - a12 * a12
    return np.array([(a22 * b1 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det])


def wrap(x: float) -> float:
    """x - 2 pi round(x / 2 pi) (halves to even, like numpy and jnp.round)."""
    return x - 2.0 * math.pi * float(np.round(x / (2.0 * math.pi)))


class Law:
    """The law with its state: ``init()``, then ``step(q, qd, q_ref, qd_ref, qdd_ref)`` every
    td, returning the two wheel torques (N m). ``gains``: dict of 5-vectors lam, psi, eps,
    w; ``nominal``: dict of NOMINAL_KEYS; sat 'hard' | 'smooth'; alloc 'weighted' |
    'literal'; controller 'smctd' | 'tdc'; torque_max None or inf for no limit."""

    def __init__(
        self,
        gains: dict,
        nominal: dict,
        td: float,
        *,
        sat: str = "hard",
        alloc: str = "weighted",
        controller: str = "smctd",
        torque_max: float | None = None,
    ):
        if sat not in ("hard", "smooth") or alloc not in ("weighted", "literal"):
            raise ValueError(f"sat/alloc must be hard|smooth and weighted|literal: {sat}/{alloc}")
        if controller not in ("smctd", "tdc"):
            raise ValueError(f"the law is SMC-TD or TDC, got controller {controller!r}")
        self.g = {k: np.asarray(gains[k], float).reshape(5) for k in ("lam", "psi", "eps", "w")}
        self.nom, self.td, self.sat, self.alloc = dict(nominal), float(td), sat, alloc
        self.switch = 0.0 if controller == "tdc" else 1.0
        self.torque_max = math.inf if torque_max is None else float(torque_max)
        self.init()

    def init(self) -> None:
        self.qd_prev, self.tau_prev, self.started = np.zeros(5), np.zeros(2), False

    def step(self, q, qd, q_ref, qd_ref, qdd_ref) -> np.ndarray:
        q, qd = np.asarray(q, float), np.asarray(qd, float)
        if not self.started:  # the first step: no earlier sample, no earlier torque
            self.qd_prev, self.tau_prev, self.started = qd.copy(), np.zeros(2), True
        g = self.g
        e = q - np.asarray(q_ref, float)
        e[2] = wrap(e[2])
        ed = qd - np.asarray(qd_ref, float)
        x = (ed + g["lam"] * e) / g["eps"]
        sat = np.clip(x, -1.0, 1.0) if self.sat == "hard" else np.tanh(x)
        a_star = np.asarray(qdd_ref, float) - g["lam"] * ed - self.switch * g["psi"] * sat
        target = a_star - (qd - self.qd_prev) / self.td
        if self.alloc == "weighted":
            dtau = weighted(self.nom, float(q[2]), target, g["w"])
        else:
            dtau = float(self.nom["Iw"]) * target[3:5]
        tau = np.clip(self.tau_prev + dtau, -self.torque_max, self.torque_max)
        self.qd_prev, self.tau_prev = qd.copy(), tau
        return tau.copy()
