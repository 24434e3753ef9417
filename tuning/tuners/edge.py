"""The chatter budget's edge: a one-dimensional search after the tuner's loop, and the
record of whether the budget binds at the end.

A gradient tuner with the budget as a quadratic penalty (``Objective.budget_excess``)
stops where its held-out selection stops it, which can be inside the budget while accuracy still
improves towards it. ``search`` moves the chosen point ``zb`` along one direction ``u``
(unit length in z, log-gain units): ``z(t) = zb + t u`` for t = ``EDGE_STEP``, 2x, 4x, ...
(doubling) until the held-out torque TV exceeds the budget, the held-out loss rises, or
t passes ``EDGE_MAX``; when the budget stopped it, ``EDGE_BISECT`` bisections between the
last point inside and the first outside find the edge. The result is the point of lowest
held-out loss that is inside the budget on the held-out batch (``zb`` itself when none
beats it). Directions (``Stopping.edge``):

    'ray'     from the starting gains through zb (further the way the tuner went overall)
    'travel'  the way the candidate moved over the last ``TRAVEL_STEPS`` steps before zb
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from .base import EDGE_MODES

EDGE_STEP = 0.05  # first step along the direction, log-gain units (5 % on each gain)
EDGE_MAX = 1.6  # the furthest step (e^1.6: about 5x)
EDGE_BISECT = 3  # bisections of the bracket [inside, outside] of the budget
TRAVEL_STEPS = 10  # 'travel': the direction from the candidate this many steps before zb
BINDING = 0.98  # the budget binds when the final TV is at least this fraction of it


def direction(mode: str, z0, zb, history: np.ndarray, n_cols: int):
    """The unit search direction of ``mode`` ('ray' or 'travel'), or None when it is not
    defined (zb equals the start, no earlier candidate). ``history``: the harness's rows
    (``n_cols`` harness columns, then the step's candidate z)."""
    zb = np.asarray(zb, float)
    if mode == "ray":
        d = zb - np.asarray(z0, float)
    elif mode == "travel":
        cand = np.asarray(history, float)[:, n_cols:]
        hit = np.flatnonzero(np.all(np.isclose(cand, zb[None, :]), axis=1))
        if hit.size == 0 or hit[0] == 0:
            return None
        d = zb - cand[max(0, hit[0] - TRAVEL_STEPS)]
    else:
        raise ValueError(f"Stopping.edge: unknown {mode!r}; choose from {', '.join(EDGE_MODES)}")
    n = float(np.linalg.norm(d))
    return None if not math.isfinite(n) or n < 1e-9 else d / n


def tv_ratio(metrics: dict, tv_ref) -> float:
    """The mean torque TV of ``metrics`` over the mean of ``tv_ref`` (the reference gains'
    per-scenario TV on the same batch): what the chatter budget bounds."""
    return float(np.mean(np.asarray(metrics["torque_tv"])) / max(np.mean(tv_ref), 1e-9))


def mode(stopping, tuner) -> str:
    """The edge search a run does: ``stopping.edge``, or when None the tuner's
    ``default_edge`` ('off' for a tuner without one)."""
    return getattr(tuner, "default_edge", "off") if stopping.edge is None else stopping.edge


def finish(edge_mode, budget, rr, z0, n_cols: int, score: Callable, train_ratio: Callable):
    """The harness's RunResult ``rr`` with the edge search's point (``edge_mode``, from
    ``mode``; none without a chatter ``budget``), and report.json's records ``(edge,
    budget)``. ``score(z)`` -> (held-out loss, held-out torque TV ratio);
    ``train_ratio(z)`` -> the training batch's torque TV ratio."""
    edge = {"mode": edge_mode}
    if edge_mode != "off" and budget is not None:

        def inside(z):
            loss, ratio = score(z)
            return loss, ratio / budget

        z, loss, edge = search(
            edge_mode, z0, rr.best_z, rr.best_heldout, rr.history, n_cols, inside
        )
        rr = rr._replace(best_z=z, best_heldout=loss)
    if budget is None:
        return rr, edge, binding(None, math.nan, math.nan)
    return rr, edge, binding(budget, train_ratio(rr.best_z), score(rr.best_z)[1])


def search(mode: str, z0, zb, best: float, history, n_cols: int, score: Callable):
    """The edge search from ``zb`` (held-out loss ``best``). ``score(z)`` -> (held-out
    loss, held-out torque TV over the budget's allowance: <= 1 inside). Returns (z, loss,
    record): the chosen point, its held-out loss, and what the search did (mode, the step
    t chosen, the held-out evaluations spent)."""
    rec = {"mode": mode, "t": 0.0, "evals": 0, "heldout_loss_before": best}
    u = direction(mode, z0, zb, history, n_cols)
    if u is None:
        return np.asarray(zb), best, dict(rec, note="no direction")
    zb = np.asarray(zb, float)
    keep = (0.0, best)

    def at(t):
        loss, ratio = score(zb + t * u)
        rec["evals"] += 1
        return loss, ratio

    t_in, t_out, t, prev = 0.0, None, EDGE_STEP, best
    while t <= EDGE_MAX:
        loss, ratio = at(t)
        if not (math.isfinite(loss) and ratio <= 1.0):
            t_out = t
            break
        if loss < keep[1]:
            keep = (t, loss)
        if loss > prev:
            break
        t_in, prev, t = t, loss, 2 * t
    for _ in range(EDGE_BISECT if t_out is not None else 0):
        mid = 0.5 * (t_in + t_out)
        loss, ratio = at(mid)
        if math.isfinite(loss) and ratio <= 1.0:
            t_in = mid
            if loss < keep[1]:
                keep = (mid, loss)
        else:
            t_out = mid
    rec.update(t=keep[0], heldout_loss_after=keep[1])
    return (zb + keep[0] * u).astype(np.asarray(z0).dtype), keep[1], rec


def binding(budget, train_ratio: float, heldout_ratio: float) -> dict:
    """report.json's ``budget``: the final gains' mean torque TV over the reference
    gains' on the training (first) and held-out batches, each over the budget (1.0: on
    the edge), and whether the budget binds (held-out at least ``BINDING`` of it)."""
    if budget is None:
        return {"tv_budget": None, "binding": False}
    tr, ho = train_ratio / budget, heldout_ratio / budget
    return {
        "tv_budget": budget,
        "train_tv_ratio": train_ratio,
        "heldout_tv_ratio": heldout_ratio,
        "train_over_budget": tr,
        "heldout_over_budget": ho,
        "binding": bool(ho >= BINDING),
    }


def budget_line(budget: dict | None, edge: dict | None) -> str:
    """The printed report's line on the chatter budget: whether it binds at the end, the
    final torque TV over the budget on the training and held-out batches, and what the
    edge search did ("" for a run without a budget record)."""
    if not budget or budget.get("tv_budget") is None:
        return ""
    b = budget
    text = (
        f"chatter budget {b['tv_budget']:g}x: {'binding' if b['binding'] else 'not binding'}"
        f" (final torque TV {b['heldout_tv_ratio']:.2f}x the reference's held-out, "
        f"{b['heldout_over_budget']:.3f} of the budget; training {b['train_tv_ratio']:.2f}x, "
        f"{b['train_over_budget']:.3f})"
    )
    if edge and edge.get("mode", "off") != "off":
        text += f"; edge search {edge['mode']}: step {edge.get('t', 0.0):.3g} in log-gain, "
        text += f"{edge.get('evals', 0)} held-out evaluations"
    return text
