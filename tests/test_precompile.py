"""The tuner's step compiled in a background thread during setup (tuners/precompile.py):
the real first step then compiles nothing of its own, an error in the thread surfaces in
the caller, and compiles in other threads do not count in a run's time budget."""

import threading
import time
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tuning as T
import wmr_jax as W
from tuning.store import timing
from tuning.tuners import precompile
from tuning.tuners.batches import setup
from tuning.tuners.objective import Objective


@pytest.mark.slow
def test_precompiled_step_is_the_real_steps_program(compiles):
    """With a chatter budget (a placeholder reference TV stands in): the thread compiles
    the training step; the first real step, on the real reference, compiles no step of
    its own (a placeholder of another dtype, shape or placement would compile again).
    A horizon no other test uses: nothing is compiled before."""
    problem = W.Problem.build(t_final=1.17, sat="hard")
    scenarios = T.Scenarios(n_train=2, n_heldout=2, n_test=2, actuator=False)
    tuner, objective = T.Adam(), Objective()
    param = T.Search().parameterization(problem.spec.controller)
    z0 = np.asarray(param.from_gains(param.base))
    ctx, *_, join = setup(problem, scenarios, tuner, objective, param, 3, z0=z0)
    join()
    assert compiles["jit(_adam_step)"] == 1, compiles
    ref = ctx.train.tv_ref
    assert ref is not None and not np.allclose(np.asarray(ref), 1.0)
    stand_in = precompile.placeholder(ctx.train.batch, True).tv_ref
    assert (stand_in.shape, stand_in.dtype, stand_in.sharding) == (
        ref.shape,
        ref.dtype,
        ref.sharding,
    )
    compiles.clear()
    method = tuner.build(ctx)
    state, info = method.step(method.init(z0), 0)
    method.step(state, 1)
    assert np.isfinite(info.train)
    assert "jit(_adam_step)" not in compiles and "jit(simulate_batch)" not in compiles, compiles


def test_no_precompile_without_a_start_or_steps():
    assert not precompile.wanted(0) and precompile.wanted(3)


def test_background_error_surfaces_in_the_caller():
    def boom():
        raise ValueError("in the thread")

    join = precompile.background(boom, "test-thread")
    with pytest.raises(ValueError, match="in the thread"):
        join()
    assert precompile.background(lambda: 7, "test-thread")() == 7


def test_placeholder_reference_is_ones_in_the_batch_dtype():
    for dtype in (np.float32, np.float16):  # what placeholder reads of a Batch
        batch = SimpleNamespace(n=3, scenario=SimpleNamespace(tau_max=np.zeros((3, 2), dtype)))
        d = precompile.placeholder(batch, True)
        assert d.tv_ref.shape == (3,) and d.tv_ref.dtype == jnp.zeros(1, dtype).dtype
    np.testing.assert_array_equal(np.asarray(d.tv_ref), 1.0)
    assert precompile.placeholder(batch, False).tv_ref is None


def test_compiles_in_another_thread_are_not_in_the_budget():
    """A compile in a background thread while a phase runs in the main thread is not
    counted (the main thread counts the time it waits for it, where it waits)."""
    budget = timing.Budget()
    f = jax.jit(lambda x: jnp.sin(x) * 3.0 + 1.125)  # a program no other test compiles
    with budget.phase("work"):
        th = threading.Thread(target=lambda: f(jnp.arange(7.0)).block_until_ready())
        th.start()
        th.join()
    assert budget.seconds["compile"] == 0.0
    with budget.phase("work"):
        f(jnp.arange(9.0)).block_until_ready()  # a new shape: compiled in this thread
    assert budget.seconds["compile"] > 0.0


def test_startup_is_a_phase_of_the_process_wall_clock():
    rec = timing.Budget().record(2.0, startup_s=1.5)
    assert list(rec["phases"])[0] == "startup" and rec["phases"]["startup"] == 1.5
    assert rec["wall_s"] == 3.5 and rec["accounted"] == pytest.approx(1.5 / 3.5, abs=1e-4)
    assert "startup" not in timing.Budget().record(2.0)["phases"]
    age = time.perf_counter() - timing.process_start()  # this process: pytest's start
    assert 0 < age < 24 * 3600
