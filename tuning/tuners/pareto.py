"""The accuracy-vs-chatter front: Adam run for K chatter weights at once, in one compiled
program (the loss, its gradient and the optax update are vmapped over the weights).

Point k minimises  mean_s(e_s + [diverged_s] * div_penalty)  +  w_k * mean_s(TV_s / TV0_s)
(TV0_s: the starting gains' torque TV on scenario s, so w_k is in mm per unit of relative
chatter). Each point's iterate with the best held-out value of its own loss (hard
saturation, every ``eval_every`` steps) is its result; the front reports every point's
test error and chatter and marks the chosen one: the most accurate on the held-out batch
whose held-out chatter stays within ``budget`` x the starting gains' (if none does, the
least chattering one).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

import wmr_jax
from wmr_jax.simulation.summary import summarize

from ..store.files import save_figure
from .gradient import adam_transform
from .objective import Objective

DEFAULT_WEIGHTS = (0.0, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0, 30.0)


def _loss(z, w, problem, param, objective, batch, tv_ref):
    res = wmr_jax.simulate_batch(objective.training(problem), param.to_gains(z), batch)
    e = objective(res.metrics, res.status)
    return e + w * jnp.mean(res.metrics["torque_tv"] / jnp.maximum(tv_ref, 1e-9))


@functools.partial(jax.jit, static_argnames=("clip_norm",))
def _step(Z, S, W, lr, problem, param, objective, batch, tv_ref, *, clip_norm):
    """One Adam step for every weight: Z (K, D), S the vmapped optax state, W (K,)."""
    opt = adam_transform(clip_norm)
    vg = jax.vmap(jax.value_and_grad(_loss), in_axes=(0, 0) + (None,) * 5)
    v, G = vg(Z, W, problem, param, objective, batch, tv_ref)
    ok = jnp.isfinite(v) & jnp.all(jnp.isfinite(G), axis=1)
    U, S1 = jax.vmap(opt.update)(jnp.where(ok[:, None], G, 0.0), S, Z)
    Z1 = jnp.where(ok[:, None], Z - lr * U, Z)
    return Z1, S1, v


@dataclasses.dataclass(frozen=True)
class Front:
    weights: tuple = DEFAULT_WEIGHTS
    steps: int = 80
    lr: float = 0.1
    clip_norm: float = 100.0
    eval_every: int = 5
    budget: float = 3.0


def _score(hard, param, z, batch, w, tv_ref, objective):
    m, st = wmr_jax.evaluate(hard, param.to_gains(jnp.asarray(z)), batch)
    loss = float(objective(m, st)) + w * float(np.mean(m["torque_tv"] / np.maximum(tv_ref, 1e-9)))
    return loss, m, st


def run(
    problem,
    param,
    train,
    heldout,
    test,
    front: Front | None = None,
    objective: Objective | None = None,
) -> dict:
    """The front over ``front.weights``; returns a JSON-able dict (points, chosen)."""
    objective = (objective or Objective())._replace(tv_budget=None)
    front = front or Front()
    problem = problem.with_slots(train, heldout, test).for_batch(train)  # one slot layout
    hard = problem.with_spec(sat="hard").for_batch(heldout)
    base = param.base
    tv_tr = jnp.asarray(wmr_jax.evaluate(problem, base, train)[0]["torque_tv"])
    m0, _ = wmr_jax.evaluate(hard, base, heldout)
    tv_ho = m0["torque_tv"]
    K = len(front.weights)
    W = jnp.asarray(front.weights, problem.q0.dtype)
    Z = jnp.tile(param.from_gains(base)[None], (K, 1))
    S = jax.vmap(adam_transform(front.clip_norm).init)(Z)
    best = [(math.inf, np.asarray(Z[k])) for k in range(K)]
    for k in range(front.steps):
        lr = jnp.asarray(front.lr * min(1.0, 0.1 + 0.9 * k / 5), Z.dtype)  # 5-step warm-up
        Z, S, _ = _step(
            Z, S, W, lr, problem, param, objective, train, tv_tr, clip_norm=front.clip_norm
        )
        if k % front.eval_every == 0 or k == front.steps - 1:
            for j in range(K):
                h, _, _ = _score(hard, param, Z[j], heldout, front.weights[j], tv_ho, objective)
                if math.isfinite(h) and h < best[j][0]:
                    best[j] = (h, np.asarray(Z[j]))
    return _report(hard, param, front, best, heldout, test, tv_ho, objective)


def _report(hard, param, front, best, heldout, test, tv_ho, objective) -> dict:
    m_def, st_def = wmr_jax.evaluate(hard, param.base, test)
    tv_def = float(np.mean(m_def["torque_tv"][st_def == 0])) if np.any(st_def == 0) else None
    points = []
    for w, (h, z) in zip(front.weights, best, strict=False):
        g = param.to_gains(jnp.asarray(z))
        mh, sth = wmr_jax.evaluate(hard, g, heldout)
        mt, stt = wmr_jax.evaluate(hard, g, test)
        sh, stst = summarize(mh, sth), summarize(mt, stt)
        points.append(
            {
                "weight": w,
                "heldout_loss": h,
                "heldout_avg_path_err_mm": sh["avg_path_err_mm"]["mean"],
                "heldout_tv_ratio": float(np.mean(mh["torque_tv"] / np.maximum(tv_ho, 1e-9))),
                "test_avg_path_err_mm": stst["avg_path_err_mm"]["mean"],
                "test_torque_tv": stst["torque_tv"]["mean"],
                "test_diverged": stst["diverged"],
                "gains": {k: np.asarray(getattr(g, k), float).tolist() for k in g._fields},
            }
        )
    within = [
        i
        for i, p in enumerate(points)
        if p["heldout_tv_ratio"] <= front.budget and p["heldout_avg_path_err_mm"] is not None
    ]
    pick = (
        min(within, key=lambda i: points[i]["heldout_avg_path_err_mm"])
        if within
        else min(range(len(points)), key=lambda i: points[i]["heldout_tv_ratio"])
    )
    return {
        "points": points,
        "chosen": pick,
        "budget": front.budget,
        "default_test_avg_path_err_mm": summarize(m_def, st_def)["avg_path_err_mm"]["mean"],
        "default_test_torque_tv": tv_def,
        "steps": front.steps,
    }


def write(out_dir: str, rep: dict, fmt: str = "png") -> list:
    """pareto.csv and pareto.<fmt>; returns the paths."""
    import os

    from matplotlib.figure import Figure

    from ..store.files import atomic_write_bytes

    cols = (
        "weight",
        "heldout_avg_path_err_mm",
        "heldout_tv_ratio",
        "test_avg_path_err_mm",
        "test_torque_tv",
        "test_diverged",
    )
    rows = [",".join(cols + ("chosen",))]
    for i, p in enumerate(rep["points"]):
        rows.append(
            ",".join("" if p[c] is None else f"{p[c]:.6g}" for c in cols)
            + f",{int(i == rep['chosen'])}"
        )
    csv = os.path.join(out_dir, "pareto.csv")
    atomic_write_bytes(csv, ("\n".join(rows) + "\n").encode())
    fig = Figure(figsize=(6.4, 4.6), layout="tight")
    ax = fig.add_subplot()
    pts = [p for p in rep["points"] if p["test_avg_path_err_mm"] is not None]
    ax.plot(
        [p["test_torque_tv"] for p in pts],
        [p["test_avg_path_err_mm"] for p in pts],
        "o-",
        label="tuned, one point per chatter weight",
    )
    c = rep["points"][rep["chosen"]]
    if c["test_avg_path_err_mm"] is not None:
        ax.plot([c["test_torque_tv"]], [c["test_avg_path_err_mm"]], "r*", ms=14, label="chosen")
    if rep["default_test_torque_tv"] is not None:
        ax.plot(
            [rep["default_test_torque_tv"]],
            [rep["default_test_avg_path_err_mm"]],
            "ks",
            label="default gains",
        )
    ax.set(
        xscale="log",
        yscale="log",
        xlabel="mean torque TV on the test batch [N m]",
        ylabel="mean avg path error [mm]",
        title="accuracy vs chatter",
    )
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    png = os.path.join(out_dir, f"pareto.{fmt}")
    save_figure(fig, png, dpi=110)
    return [csv, png]
