"""The chatter budget's edge search (tuning/tuners/edge.py) and the run's time budget
(tuning/store/timing.py), on synthetic scores and tiny programs (no closed loop)."""

import math
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tuning.store import timing
from tuning.tuners import Stopping
from tuning.tuners import edge as E
from tuning.tuners.harness import HISTORY_COLUMNS, RunResult

NC = len(HISTORY_COLUMNS)


def _quadratic_on_a_budget(edge_t: float, opt_t: float):
    """A score along the ray from z0=0 through zb=(1, 1): the loss falls towards
    ``opt_t`` (distance along the unit direction past zb), the TV ratio grows linearly
    and reaches the budget (1.0) at ``edge_t``."""
    u = np.ones(2) / np.sqrt(2.0)
    zb = np.ones(2)
    calls = []

    def score(z):
        t = float(np.dot(np.asarray(z) - zb, u))
        calls.append(t)
        return 1.0 + (t - opt_t) ** 2, 0.8 + 0.2 * t / edge_t

    return zb, score, calls


def test_search_stops_on_the_budget_when_accuracy_still_improves_there():
    zb, score, calls = _quadratic_on_a_budget(edge_t=0.3, opt_t=5.0)
    best = score(zb)[0]
    z, loss, rec = E.search("ray", np.zeros(2), zb, best, np.zeros((0, NC + 2)), NC, score)
    t = rec["t"]
    # the bracket (0.2, 0.4) bisected 3 times: the last point inside is within 0.025
    assert 0.3 - 0.2 / 2**E.EDGE_BISECT <= t <= 0.3 + 1e-9
    assert score(z)[1] <= 1.0 and loss < best
    assert loss == pytest.approx(1.0 + (t - 5.0) ** 2, rel=1e-6)
    assert rec["evals"] == len(calls) - 2  # the two calls here are not the search's


def test_search_keeps_the_interior_optimum_when_the_budget_is_far():
    zb, score, _ = _quadratic_on_a_budget(edge_t=100.0, opt_t=0.2)
    best = score(zb)[0]
    z, loss, rec = E.search("ray", np.zeros(2), zb, best, np.zeros((0, NC + 2)), NC, score)
    assert rec["t"] == pytest.approx(0.2)  # 0.05, 0.1, 0.2 fall; 0.4 rises: stop
    assert loss == pytest.approx(1.0)


def test_search_returns_the_start_when_nothing_beats_it():
    zb, score, _ = _quadratic_on_a_budget(edge_t=0.01, opt_t=-5.0)  # every step is worse
    best = score(zb)[0]
    z, loss, rec = E.search("ray", np.zeros(2), zb, best, np.zeros((0, NC + 2)), NC, score)
    np.testing.assert_array_equal(z, zb)
    assert loss == best and rec["t"] == 0.0


def test_travel_direction_is_the_last_steps_way():
    cands = np.array([[0.0, 0.0], [0.0, 1.0], [1.0, 1.0], [2.0, 1.0]])
    hist = np.column_stack([np.zeros((4, NC)), cands])
    u = E.direction("travel", np.zeros(2), cands[2], hist, NC)
    np.testing.assert_allclose(u, np.array([1.0, 1.0]) / np.sqrt(2.0))  # from row 0
    assert E.direction("travel", np.zeros(2), cands[0], hist, NC) is None  # no earlier one
    assert E.direction("ray", cands[1], cands[1], hist, NC) is None  # zb is the start


def test_finish_without_a_budget_or_search_leaves_the_result():
    rr = RunResult(np.ones(2), 1.0, np.zeros((1, NC + 2)), {}, "steps", 0.0)

    def fail(z):
        raise AssertionError("no evaluation without a budget")

    out, edge, budget = E.finish("ray", None, rr, np.zeros(2), NC, fail, fail)
    assert out is rr and budget == {"tv_budget": None, "binding": False}
    out, edge, budget = E.finish(
        "off", 1.8, rr, np.zeros(2), NC, lambda z: (1.0, 1.8), lambda z: 1.62
    )
    assert out is rr and edge == {"mode": "off"}
    assert budget["binding"] and budget["heldout_over_budget"] == pytest.approx(1.0)
    assert budget["train_over_budget"] == pytest.approx(0.9)
    assert "binding (final torque TV 1.80x" in E.budget_line(budget, edge)


def test_stopping_refuses_an_unknown_edge_mode():
    with pytest.raises(ValueError, match="Stopping.edge: unknown 'far'"):
        Stopping(edge="far")


def test_the_edge_search_is_adams_default_and_off_for_the_others():
    from tuning.tuners import CMA, LBFGS, Adam

    assert E.mode(Stopping(), Adam()) == "ray"
    assert E.mode(Stopping(), CMA()) == "off" and E.mode(Stopping(), LBFGS()) == "off"
    assert E.mode(Stopping(edge="off"), Adam()) == "off"
    assert E.mode(Stopping(edge="travel"), CMA()) == "travel"


def test_a_schedule_refuses_the_edge_search():
    from tuning.scheduled import tune_schedule

    with pytest.raises(ValueError, match="Stopping.edge is for fixed gains"):
        tune_schedule(stopping=Stopping(edge="ray"))


def test_time_budget_takes_compiles_out_of_their_phase():
    b = timing.Budget()
    t0 = time.perf_counter()
    scale = float(np.random.default_rng().uniform(1, 2))  # a new constant: a new program
    with b.phase("outer"):
        time.sleep(0.05)
        with b.phase("inner"):
            jax.jit(lambda x: jnp.sin(x) * scale)(jnp.arange(3.0)).block_until_ready()
    wall = time.perf_counter() - t0
    rec = b.record(wall)
    ph = rec["phases"]
    assert ph["compile"] > 0  # the jit's trace, lowering and compile
    assert 0.05 <= ph["outer"] < 0.05 + 0.5 * wall  # the sleep, not the inner phase
    total = ph["compile"] + ph["outer"] + ph["inner"]
    assert total == pytest.approx(wall, abs=0.01)
    assert rec["accounted"] == pytest.approx(sum(b.seconds.values()) / wall, abs=1e-3)
    assert "compile" in timing.line(rec) and "% of" in timing.line(rec)


def test_time_budget_ignores_compiles_outside_its_phases():
    b = timing.Budget()
    scale = float(np.random.default_rng().uniform(3, 4))
    jax.jit(lambda x: x * scale)(jnp.ones(2)).block_until_ready()
    assert b.seconds["compile"] == 0.0 and not math.isnan(b.record(1.0)["accounted"])


@pytest.mark.slow
def test_tune_reports_the_budget_the_edge_search_and_the_time_budget():
    """A tiny run with the edge search: its held-out TV ratio recomputed from the gains,
    the chosen point inside the budget, and phases covering the wall-clock."""
    import dataclasses

    from helpers import small_tune

    import wmr_jax
    from tuning import tune

    kw = small_tune(steps=3)
    kw["stopping"] = dataclasses.replace(kw["stopping"], edge="ray")
    res = tune(**kw)
    rep = res.report
    edge, budget = rep["edge"], rep["budget"]
    assert edge["mode"] == "ray" and edge["evals"] >= 1
    assert edge["heldout_loss_after"] == pytest.approx(rep["heldout_loss_tuned"])
    assert edge["heldout_loss_after"] <= edge["heldout_loss_before"]
    hard = kw["problem"].with_spec(sat="hard")
    train, heldout, test = kw["scenarios"].batches(hard.t_final)
    hard = hard.with_slots(train, heldout, test).for_batch(heldout)
    tv = [
        np.mean(wmr_jax.evaluate(hard, g, heldout)[0]["torque_tv"])
        for g in (res.gains, res.default_gains)
    ]
    assert budget["heldout_tv_ratio"] == pytest.approx(tv[0] / tv[1], rel=1e-4)
    assert budget["heldout_over_budget"] == pytest.approx(tv[0] / tv[1] / 1.8, rel=1e-4)
    if edge["t"] > 0:
        assert budget["heldout_over_budget"] <= 1.0
    tb = rep["time_budget"]
    assert {"compile", "setup", "training", "held-out", "test", "writing"} <= set(tb["phases"])
    assert 0.9 <= tb["accounted"] <= 1.0 + 1e-3
    assert "time budget [s]: compile" in res.table and "chatter budget 1.8x" in res.table
