"""The two-phase tuner (tuning/tuners/hybrid.py): CMA-ES for ``explore`` generations,
then Adam from the harness's best held-out point; early stopping does not end the first
phase; a checkpoint taken in either phase resumes to the uninterrupted run's result."""

import os

import numpy as np
import pytest
from helpers import small_tune

import wmr_jax
from tuning import tuners
from tuning.autotune import tune
from tuning.store import checkpoint
from tuning.tuners import CMA, Adam, Hybrid

pytest.importorskip("cma")

HYB = Hybrid(explore=2, cma=CMA(popsize=4), adam=Adam(resample=1))


def test_the_first_phase_is_not_stopped_early():
    # patience 1 with a 99 % improvement required: every evaluation after the first fails
    # to improve, so only the rule "not in the first phase" keeps steps 1 and 2
    res = tune(**small_tune(tuner=HYB, steps=6, eval_every=1, patience=1, min_delta=0.99))
    h = res.history
    assert res.report["stop_reason"] == "early stopping"
    assert h[:, 0].tolist() == [0, 1, 2]  # stopped at Adam's first step, not at step 0
    assert np.isfinite(h[2, 3]) and np.all(np.isnan(h[:2, 3]))  # a gradient from step 2 on


def test_adam_starts_at_the_best_heldout_point_of_the_search():
    res = tune(**small_tune(tuner=HYB, steps=3, eval_every=1, min_delta=0.0))
    h = res.history
    g0 = res.default_gains
    start = np.concatenate([np.asarray(getattr(g0, k)) for k in ("lam", "psi", "eps")])
    # the candidates scored before the switch: the start (scored first), steps 0 and 1
    held = [res.report["heldout_loss_default"], h[0, 2], h[1, 2]]
    best = [start, h[0, 7:], h[1, 7:]][int(np.argmin(held))]
    assert int(np.argmin(held)) > 0  # the search moved: the check below can tell
    # Adam's first candidate is its starting point (the average of one iterate)
    np.testing.assert_allclose(h[2, 7:], best, rtol=1e-6)


class _Kill(Exception):
    pass


@pytest.mark.slow
@pytest.mark.parametrize("dies_after", [1, 3])  # before the switch (k_next = 2), after it
def test_resume_in_either_phase_matches_the_uninterrupted_run(tmp_path, dies_after):
    kw = dict(steps=5, seed=1, eval_every=1, checkpoint_every=1, tuner=HYB)
    full = tune(**small_tune(**kw))

    def kill(k, info, held):
        if k == dies_after:
            raise _Kill

    out = str(tmp_path / "hybrid")
    with pytest.raises(_Kill):
        tune(**small_tune(out=out, callback=kill, **kw))
    _, h, m = checkpoint.load(os.path.join(out, checkpoint.FILENAME))
    assert int(h["k_next"]) == dies_after + 1 and int(m["phase"]) == (dies_after >= 2)
    res = tune(**small_tune(out=out, resume=True, **kw))
    for k in wmr_jax.Gains._fields:
        np.testing.assert_array_equal(
            np.asarray(getattr(res.gains, k)), np.asarray(getattr(full.gains, k))
        )
    np.testing.assert_array_equal(res.history[:, 1:4], full.history[:, 1:4])


def test_hybrid_configuration_errors_name_the_field():
    t = tuners.get("hybrid", lr=0.2, resample=2, popsize=6)
    assert (t.adam.lr, t.adam.resample, t.cma.popsize, t.explore) == (0.2, 2, 6, 40)
    with pytest.raises(ValueError, match="Hybrid.explore"):
        Hybrid(explore=0)
    with pytest.raises(ValueError, match="Hybrid.adam"):
        Hybrid(adam=CMA())
    with pytest.raises(ValueError, match="no Adam step after 2 CMA-ES generations"):
        tune(**small_tune(tuner=HYB, steps=2))
