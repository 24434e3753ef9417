"""The control laws (24) SMC and (37) SMC-TD against hand-computed steps, the allocation
against an independent weighted least-squares solve, variants as objects, and the
controller registry (a user's computed-torque PD law run through ``wmr_jax.simulate``).

The expected torques are written here in NumPy from the equations of docs/model.md
§2-§5 (M, V, S and dS/dt of (9) from their formulas), never by calling the package."""

import dataclasses
import types
from typing import ClassVar

import jax.numpy as jnp
import numpy as np
import pytest

import wmr_jax as W
import wmr_jax.io
from wmr_jax import controllers as C
from wmr_jax.controllers import allocation as A
from wmr_jax.controllers.base import Obs, RefSample

P = W.RobotParams.drishti


# ----------------------------------------------------------------- NumPy from equations
def _np_params(p):
    return {k: float(getattr(p, k)) for k in ("m", "K", "I", "Iw", "d", "b", "r", "K_y")}


def _np_M(p, phi):
    s, c = np.sin(phi), np.cos(phi)
    m13, m23 = p["K"] * s + p["K_y"] * c, -p["K"] * c + p["K_y"] * s
    return np.array(
        [
            [p["m"], 0, m13, 0, 0],
            [0, p["m"], m23, 0, 0],
            [m13, m23, p["I"], 0, 0],
            [0, 0, 0, p["Iw"], 0],
            [0, 0, 0, 0, p["Iw"]],
        ]
    )


def _np_V(p, phi, phid):
    s, c = np.sin(phi), np.cos(phi)
    return phid**2 * np.array([p["K"] * c - p["K_y"] * s, p["K"] * s + p["K_y"] * c, 0, 0, 0])


def _np_S(p, phi):
    s, c = np.sin(phi), np.cos(phi)
    r, b, d = p["r"], p["b"], p["d"]
    return np.array(
        [
            [r / 2 * c - d * r / b * s, r / 2 * c + d * r / b * s],
            [r / 2 * s + d * r / b * c, r / 2 * s - d * r / b * c],
            [r / b, -r / b],
            [1, 0],
            [0, 1],
        ]
    )


def _np_Sdot(p, phi, phid):
    s, c = np.sin(phi), np.cos(phi)
    r, b, d = p["r"], p["b"], p["d"]
    return phid * np.array(
        [
            [-r / 2 * s - d * r / b * c, -r / 2 * s + d * r / b * c],
            [r / 2 * c - d * r / b * s, r / 2 * c + d * r / b * s],
            [0, 0],
            [0, 0],
            [0, 0],
        ]
    )


def _np_G_and_drift(p, q, eta):
    """G = S (S^T M S)^-1 and f_hat = S etad0 + Sdot eta with H etad0 = -S^T (M Sdot eta + V)."""
    phi = q[2]
    S = _np_S(p, phi)
    phid = p["r"] * (eta[0] - eta[1]) / p["b"]  # (13)
    M, Sd = _np_M(p, phi), _np_Sdot(p, phi, phid)
    H = S.T @ M @ S
    etad0 = np.linalg.solve(H, -S.T @ (M @ Sd @ eta + _np_V(p, phi, phid)))
    return S @ np.linalg.inv(H), S @ etad0 + Sd @ eta


def _np_wls(G, a, w):
    sw = np.sqrt(w)
    return np.linalg.lstsq(sw[:, None] * G, sw * a, rcond=None)[0]


def _np_a_star(q, qd, qr, qdr, qddr, lam, psi, eps, sat):
    e = q - qr
    e[2] = np.arctan2(np.sin(e[2]), np.cos(e[2]))
    ed = qd - qdr
    s = ed + lam * e  # (20)
    return qddr - lam * ed - psi * sat(s / eps)


SATS = {"smooth": np.tanh, "hard": lambda x: np.clip(x, -1, 1)}


def _sample(rng, p):
    """A robot state off the reference (qd consistent with the constraints) and a reference."""
    q = rng.normal(size=5) * np.array([0.3, 0.3, 1.0, 2.0, 2.0])
    eta = rng.normal(size=2) * 2.0
    qd = _np_S(p, q[2]) @ eta
    qr = q + rng.normal(size=5) * 0.05
    qdr = qd + rng.normal(size=5) * 0.05
    qddr = rng.normal(size=5) * 0.3
    return q, qd, eta, qr, qdr, qddr


def _gains(rng):
    return (
        rng.uniform(0.5, 3.0, 5),
        rng.uniform(0.1, 2.0, 5),
        rng.uniform(0.05, 1.0, 5),
        rng.uniform(0.01, 1.0, 5),
    )


def _obs(q, qd, tau_prev):
    return Obs(jnp.asarray(q), jnp.asarray(qd), jnp.asarray(tau_prev))


# ------------------------------------------------------------------------- the allocation
@pytest.mark.usefixtures("x64")
def test_weighted_allocation_equals_lstsq_and_input_map_equals_S_Hinv():
    rng = np.random.default_rng(0)
    nominal = P()
    p = _np_params(nominal)
    for _ in range(5):
        phi, a, w = rng.uniform(-np.pi, np.pi), rng.normal(size=5), rng.uniform(0.01, 2.0, 5)
        G, _ = _np_G_and_drift(p, np.array([0, 0, phi, 0, 0]), np.zeros(2))
        g1, g2 = A.input_map(nominal, jnp.asarray(phi))
        np.testing.assert_allclose(np.stack([g1, g2], 1), G, rtol=1e-12, atol=1e-12)
        tau = A.WEIGHTED.apply(nominal, jnp.asarray(phi), jnp.asarray(a), jnp.asarray(w))
        np.testing.assert_allclose(tau, _np_wls(G, a, w), rtol=1e-10, atol=1e-12)
        lit = A.LITERAL.apply(nominal, jnp.asarray(phi), jnp.asarray(a), jnp.asarray(w))
        np.testing.assert_allclose(lit, p["Iw"] * a[3:5], rtol=1e-14)
        tau2 = rng.normal(size=2)
        np.testing.assert_allclose(
            A.WEIGHTED.g_tau(nominal, jnp.asarray(phi), jnp.asarray(tau2)),
            G @ tau2,
            rtol=1e-12,
            atol=1e-12,
        )


@pytest.mark.usefixtures("x64")
def test_weighted_allocation_is_exact_when_target_is_reachable():
    """a = G tau0 is reachable: every positive weighting recovers tau0 (a sharper check
    than agreement with lstsq: it needs no second implementation)."""
    nominal = P()
    rng = np.random.default_rng(1)
    phi = jnp.asarray(0.7)
    g1, g2 = A.input_map(nominal, phi)
    tau0 = rng.normal(size=2)
    a = np.asarray(g1) * tau0[0] + np.asarray(g2) * tau0[1]
    for w in (np.ones(5), np.array([1, 1, 0.01, 0.01, 0.01]), rng.uniform(0.1, 5, 5)):
        np.testing.assert_allclose(
            A.WEIGHTED.apply(nominal, phi, jnp.asarray(a), jnp.asarray(w)), tau0, rtol=1e-10
        )


# -------------------------------------------------------------------------- the laws
def _bound(name, nominal, td, sat="smooth", alloc="weighted"):
    """The controller's init and step with the nominal model and td bound."""
    law = C.get(name, sat=sat, alloc=alloc)
    return types.SimpleNamespace(
        init=lambda obs: law.init(nominal, td, obs),
        step=lambda st, obs, ref, g: law.step(nominal, td, st, obs, ref, g),
    )


@pytest.mark.usefixtures("x64")
@pytest.mark.parametrize("sat", ["smooth", "hard"])
@pytest.mark.parametrize("alloc", ["weighted", "literal"])
def test_smc_step_equals_eq24_by_hand(sat, alloc):
    rng = np.random.default_rng(2)
    nominal = P()._replace(K_y=0.4)  # exercise the lateral first moment too
    p = _np_params(nominal)
    ctrl = _bound("smc", nominal, 0.1, sat=sat, alloc=alloc)
    for _ in range(3):
        q, qd, eta, qr, qdr, qddr = _sample(rng, p)
        lam, psi, eps, w = _gains(rng)
        a_star = _np_a_star(q, qd, qr, qdr, qddr, lam, psi, eps, SATS[sat])
        G, f_hat = _np_G_and_drift(p, q, eta)
        if alloc == "weighted":
            want = _np_wls(G, a_star - f_hat, w)  # (24), allocated
        else:
            want = p["Iw"] * a_star[3:5]  # rows 4-5 of M_hat a* + V_hat (V_hat wheel rows 0)
        g = W.Gains(*(jnp.asarray(v) for v in (lam, psi, eps, w)))
        st = ctrl.init(_obs(q, qd, np.zeros(2)))
        tau, _ = ctrl.step(
            st,
            _obs(q, qd, rng.normal(size=2)),
            RefSample(*(jnp.asarray(v) for v in (qr, qdr, qddr))),
            g,
        )
        np.testing.assert_allclose(tau, want, rtol=1e-9, atol=1e-10)


@pytest.mark.usefixtures("x64")
@pytest.mark.parametrize("name", ["smctd", "tdc"])
@pytest.mark.parametrize("alloc", ["weighted", "literal"])
def test_smctd_steps_equal_eq37_by_hand(name, alloc):
    """Two steps of (37): tau_k = tau_{k-1} + alloc(a*_k - (qd_k - qd_{k-1}) / td)."""
    rng = np.random.default_rng(3)
    nominal = P()
    p = _np_params(nominal)
    td = 0.05
    ctrl = _bound(name, nominal, td, sat="hard", alloc=alloc)
    lam, psi, eps, w = _gains(rng)
    if name == "tdc":
        psi_eff = np.zeros(5)
    else:
        psi_eff = psi
    g = W.Gains(*(jnp.asarray(v) for v in (lam, psi, eps, w)))
    q0, qd0, *_ = _sample(rng, p)
    state = ctrl.init(_obs(q0, qd0, np.zeros(2)))
    qd_prev, tau_prev = qd0, np.zeros(2)
    for _ in range(2):
        q, qd, eta, qr, qdr, qddr = _sample(rng, p)
        a_star = _np_a_star(q, qd, qr, qdr, qddr, lam, psi_eff, eps, SATS["hard"])
        target = a_star - (qd - qd_prev) / td  # a* - qdd(t - td) estimate (31)
        G, _ = _np_G_and_drift(p, q, eta)
        delta = _np_wls(G, target, w) if alloc == "weighted" else p["Iw"] * target[3:5]
        want = tau_prev + delta
        tau, state = ctrl.step(
            state, _obs(q, qd, tau_prev), RefSample(*(jnp.asarray(v) for v in (qr, qdr, qddr))), g
        )
        np.testing.assert_allclose(tau, want, rtol=1e-9, atol=1e-10)
        qd_prev, tau_prev = qd, np.asarray(tau)


# --------------------------------------------------------------- variants as objects
def test_string_names_and_objects_build_the_same_controller():
    assert C.saturation("smooth") is C.SMOOTH and C.saturation(C.HARD) is C.HARD
    assert A.get("literal") is C.LITERAL and A.get(C.WEIGHTED) is C.WEIGHTED
    assert float(C.HARD(jnp.asarray(3.0))) == 1.0 and float(C.SMOOTH(jnp.asarray(0.0))) == 0.0
    with pytest.raises(ValueError, match="sat"):
        C.get("smc", sat="tanh")
    with pytest.raises(ValueError, match="allocation"):
        C.get("smctd", alloc="uniform")
    with pytest.raises(ValueError, match="unknown controller 'pd'"):
        C.get("pd")
    assert C.get("smctd", sat="hard") == C.SMCTD(sat=C.HARD)  # equal configurations
    assert hash(C.get("pid")) == hash(C.PID())
    with pytest.raises(ValueError, match="sat"):
        C.saturation(True)
    # hashable: usable as static configuration
    assert len({C.SMOOTH, C.HARD, C.WEIGHTED, C.LITERAL}) == 4


# ------------------------------------------------------------- controllers as objects
@dataclasses.dataclass(frozen=True)
class ComputedTorquePD(C.Controller):
    """The example of docs/extending.md: a = qdd^d - 2 lam ed - lam^2 e, tau = alloc(a - f_hat)."""

    name: ClassVar[str] = "ctpd"
    Gains: ClassVar[type] = C.Gains
    GAINS: ClassVar[tuple] = C.SMC_GAINS

    def init(self, nominal, td, obs0):
        return ()

    def step(self, nominal, td, state, obs, ref, g):
        e = obs.q - ref.q
        e = e.at[2].set(jnp.arctan2(jnp.sin(e[2]), jnp.cos(e[2])))
        ed = obs.qd - ref.qd
        a = ref.qdd - 2.0 * g.lam * ed - g.lam**2 * e
        drift = self.alloc.drift(nominal, obs.q, obs.qd)
        return self.alloc.apply(nominal, obs.q[2], a - drift, g.w), state


def test_builtins_are_discovered_with_their_declarations():
    assert tuple(C.BUILTINS)[:3] == ("smc", "smctd", "tdc") and "pid" in C.BUILTINS
    for name, cls in C.BUILTINS.items():
        assert (
            cls.name == name and cls.GAINS and cls.Gains._fields == tuple(q.name for q in cls.GAINS)
        ), name


def test_gains_derive_from_the_declarations():
    g = C.PID().gains(kp=9.0)
    assert isinstance(g, C.PIDGains) and np.all(np.asarray(g.kp) == 9.0)
    np.testing.assert_array_equal(np.asarray(g.kd), [4.0, 4.0, 0, 0, 0])
    with pytest.raises(ValueError, match="pid has no gain"):
        C.PID().gains(lam=1.0)
    with pytest.raises(ValueError, match=r"gains.kd must be non-negative \(1/s\)"):
        C.PID().gains(kd=-1.0)
    with pytest.raises(ValueError, match="PIDGains"):
        C.PID().validate(W.gains())


def _critically_damped(res, lam, td, e0):
    err = np.hypot(*(np.asarray(res.q - res.ref.q)[:, :2].T))
    want = e0 * (1 + lam * res.t) * np.exp(-lam * np.asarray(res.t))
    assert np.max(np.abs(err - want)) < e0 * lam * td / np.e
    assert err[-1] < 0.01 * e0


@pytest.mark.slow
def test_a_users_controller_object_runs_through_simulate():
    """A computed-torque PD law on the exact nominal model, passed as an object.

    From a start displaced by 5 cm, with the weights on (x, y) only, the x-y rows of G are
    solved exactly, so the error follows the critically damped PD response
    e0 (1 + lam t) exp(-lam t). The zero-order hold at td delays the torque by about td/2;
    the response's slope is at most e0 lam / e, so the difference stays below
    e0 lam td / e (= 0.037 e0 here)."""
    lam, td, e0 = 2.0, 0.05, 0.05
    q0 = W.circle().sample(P(), td, td).q[0] + jnp.array([0.0, e0, 0.0, 0.0, 0.0])
    g = W.gains(lam=lam, w=(1, 1, 0, 0, 0))
    res = W.simulate("circle", ComputedTorquePD(), g, t_final=4.0, td=td, q0=q0)
    _critically_damped(res, lam, td, e0)


def _linear_pid_response(t, kp, ki, kd, e0):
    """e(t) = E'(t) of E''' + kd E'' + kp E' + ki E = 0 (E the integral of the error):
    the PID's error on the exact model from e(0) = e0, de/dt(0) = 0, E(0) = 0; and de/dt."""
    from scipy.linalg import expm

    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-ki, -kp, -kd]])
    x = np.stack([expm(A * tk) @ np.array([0.0, e0, 0.0]) for tk in t])
    return x[:, 1], x[:, 2]


@pytest.mark.parametrize("ki", [0.0, 0.5])
def test_pid_follows_its_linear_error_dynamics(ki):
    """On the exact nominal model with the weights on (x, y) only, the PID's x-y rows are
    solved exactly, so the tracked-point error obeys e'' + kd e' + kp e + ki int e = 0.
    The zero-order hold at td delays the torque by about td/2, so the simulated error stays
    within td * max|de/dt| of the analytic response (for ki = 0 the critically damped PD
    response e0 (1 + lam t) exp(-lam t) with kp = lam^2, kd = 2 lam)."""
    lam, td, e0 = 2.0, 0.05, 0.05
    q0 = W.circle().sample(P(), td, td).q[0] + jnp.array([0.0, e0, 0.0, 0.0, 0.0])
    pid = C.PID()
    kp, kd = lam**2, 2 * lam
    g = pid.gains(kp=(kp, kp, 0, 0, 0), ki=(ki, ki, 0, 0, 0), kd=(kd, kd, 0, 0, 0),
                  w=(1, 1, 0, 0, 0))  # fmt: skip
    res = W.simulate("circle", pid, g, t_final=6.0, td=td, q0=q0)
    assert int(res.status) == W.OK
    err = np.hypot(*(np.asarray(res.q - res.ref.q)[:, :2].T))
    want, rate = _linear_pid_response(np.asarray(res.t), kp, ki, kd, e0)
    if ki == 0.0:
        t = np.asarray(res.t)
        np.testing.assert_allclose(
            want, e0 * (1 + lam * t) * np.exp(-lam * t), atol=1e-7
        )  # t: float32
    assert np.max(np.abs(err - np.abs(want))) < td * np.max(np.abs(rate))


def test_plot_run_uses_the_object_api_and_draws_torques_with_limits(tmp_path):
    import matplotlib

    backend = matplotlib.get_backend()
    g = W.gains()
    res = W.simulate("circle", "smctd", g, t_final=1.0, td=0.1)
    from wmr_jax.io.plots import plot_run, sliding_variables

    fig = plot_run(res, "t", tau_max=5.0, gains=g)
    assert matplotlib.get_backend() == backend  # no backend switching
    ax = fig.axes
    assert len(ax) == 4 and ax[2].get_ylabel().startswith("wheel torque")
    ys = sorted({ln.get_ydata()[0] for ln in ax[2].get_lines() if len(set(ln.get_ydata())) == 1})
    assert ys == [-5.0, 5.0]  # the limit lines
    s = sliding_variables(res, g)
    e = np.asarray(res.q - res.ref.q)
    np.testing.assert_allclose(
        s[:, 0], np.asarray(res.qdot - res.ref.qd)[:, 0] + 2.0 * e[:, 0], rtol=1e-6, atol=1e-9
    )
    fig.savefig(tmp_path / "run.svg")
    assert (tmp_path / "run.svg").stat().st_size > 1000


@pytest.mark.slow
def test_wmr_tune_controller_pid_writes_a_run_and_simulates_it(tmp_path, capsys):
    """The PID through the whole main job: tuned by name, its gains.json states the
    controller and its gains with their declared units, the figures are drawn (no sliding
    panel), and ``wmr simulate --gains`` runs it back with the tuned gains."""
    import json

    from helpers import run_cli

    out = tmp_path / "pid"
    rc, text, err = run_cli(
        ["tune", "--controller", "pid", "--out", str(out), "--t-final", "3", "--steps", "3",
         "--scenarios", "4", "--heldout", "4", "--no-stress", "--no-progress"],
        capsys,
    )  # fmt: skip
    assert rc == 0, err
    assert text.startswith("pid on circle")
    g = json.loads((out / "gains.json").read_text())
    assert g["controller"] == "pid" and set(C.PIDGains._fields) <= set(g)
    assert g["units"]["kp"][0] == "1/s^2" and "lam" not in g
    assert any(p.suffix == ".png" for p in out.iterdir())
    rc, text, err = run_cli(
        ["simulate", "--gains", str(out / "gains.json"), "--t-final", "3"], capsys
    )
    assert rc == 0, err
