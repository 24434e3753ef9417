"""A tuning run compiles each of its programs once (issue 15, item 3): the number of XLA
compilations, counted with ``jax.monitoring``, does not grow with the number of steps
or held-out evaluations, and no program name is compiled twice within one run.

Each run uses a horizon of its own (the closed loop's reference differs), so its
closed-loop programs cannot be reused from an earlier run in this process. A first run
compiles the small eager operations (PRNG draws, broadcasts) that later runs reuse."""

import collections

import pytest

import tuning as T
import wmr_jax as W
from tuning.tuners.objective import Objective


def _tune(t_final: float, steps: int):
    problem = W.Problem.build(t_final=t_final, sat="hard")
    return T.tune(
        problem,
        T.Scenarios(n_train=2, n_heldout=2, n_test=2, actuator=False),
        tuner="adam",
        objective=Objective(tv_budget=None),
        stopping=T.Stopping(steps=steps, eval_every=1, checkpoint_every=100),
        run=T.RunOptions(progress=False, plots=False, stress=None),
    )


@pytest.mark.slow
def test_steps_and_evaluations_do_not_recompile(compiles):
    _tune(1.1, steps=6)  # compiles the eager operations (of every code path) too
    compiles.clear()
    _tune(1.2, steps=2)
    short = collections.Counter(compiles)
    compiles.clear()
    _tune(1.3, steps=6)
    long = collections.Counter(compiles)
    # the training step and the held-out/test evaluation: one program each per run
    for run in (short, long):
        assert run["jit(_adam_step)"] == 1 and run["jit(simulate_batch)"] == 1, run
    # three times the steps and held-out evaluations compile nothing more (the small
    # eager operations on the reference arrays compile per new horizon, if at all)
    assert sum(long.values()) <= sum(short.values()), (short, long)
