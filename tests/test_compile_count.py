"""A tuning run compiles each of its programs once: the number of XLA compilations,
counted with ``jax.monitoring``, does not grow with the number of steps, held-out
evaluations or training batches, and no program name is compiled twice within one run.

The run uses a horizon no other test uses (the closed loop's reference differs), so its
closed-loop programs cannot come from an earlier test in this process."""

import collections

import pytest

import tuning as T
import wmr_jax as W
from tuning.tuners.objective import Objective


@pytest.mark.slow
def test_steps_and_evaluations_do_not_recompile(compiles):
    """Nine steps, held-out every step, a fresh training batch every 4 steps (the default
    resampling): after step 2 the run compiles nothing, through two resamplings and seven
    more held-out evaluations; the training step and the held-out/test evaluation are one
    program each."""
    after = {}

    def count(k, info, held):
        after[k] = sum(compiles.values())

    T.tune(
        W.Problem.build(t_final=1.3, sat="hard"),
        T.Scenarios(n_train=2, n_heldout=2, n_test=2, actuator=False),
        tuner=T.Adam(resample=4),
        objective=Objective(tv_budget=None),
        stopping=T.Stopping(steps=9, eval_every=1, patience=100, checkpoint_every=100),
        run=T.RunOptions(progress=False, plots=False, stress=None, callback=count),
    )
    assert sorted(after) == list(range(9)), after
    assert compiles["jit(_adam_step)"] == 1 and compiles["jit(simulate_batch)"] == 1, compiles
    assert after[1] > 0 and after[8] == after[1], (after, collections.Counter(compiles))
