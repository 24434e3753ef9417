"""The chatter budget's reference gains (``Search.tv_reference``): the budget is relative
to them, not to wherever the search starts, and ``wmr tune --init DIR/gains.json`` keeps
the reference of the run that wrote the file, so continuing from tuned gains does not
raise the budget by ``tv_budget`` each time (docs/tuning.md)."""

import json
import os

import numpy as np
from helpers import small_tune

import wmr_jax
from tuning import report as R
from tuning.autotune import Search, tune
from tuning.cli import build_parser
from tuning.cli.tune import build
from tuning.tuners import Objective


def test_budget_is_relative_to_the_reference_and_init_keeps_it(tmp_path):
    g = wmr_jax.gains()
    hot = g._replace(lam=3.0 * g.lam, eps=0.3 * g.eps)  # a thinner layer: more torque TV
    kw = dict(steps=1, objective=Objective(tv_budget=1.0))
    own = tune(**small_tune(search=Search(init=hot), **kw))
    out = str(tmp_path / "run")
    ref = tune(**small_tune(search=Search(init=hot, tv_reference=g), out=out, **kw))
    assert own.report["config"]["search"]["tv_reference"] == R.gains_dict(hot)
    assert ref.report["config"]["search"]["tv_reference"] == R.gains_dict(g)
    # relative to itself the start spends exactly the budget (ratio 1: no penalty); relative
    # to the default gains it spends more and pays for it on the held-out batch
    tv = [r.test_default["torque_tv"].mean() for r in (own, ref)]
    assert tv[0] == tv[1] and tv[0] > 0
    assert ref.report["heldout_loss_default"] > own.report["heldout_loss_default"] + 1e-3
    # gains.json records the reference; --init from it keeps it (not the tuned gains)
    rec = json.load(open(os.path.join(out, "gains.json")))
    assert rec["tv_reference"] == R.gains_dict(g)
    args = build_parser().parse_args(["tune", "--init", os.path.join(out, "gains.json")])
    search = build(args)["search"]
    for k in wmr_jax.Gains._fields:
        np.testing.assert_allclose(getattr(search.tv_reference, k), getattr(g, k))
        np.testing.assert_allclose(getattr(search.init, k), getattr(ref.gains, k), rtol=1e-6)
    # a gains file of the user's own (no record) is its own reference
    mine = tmp_path / "mine.json"
    wmr_jax.io.save_gains(str(mine), hot, controller="smctd")
    assert (
        build(build_parser().parse_args(["tune", "--init", str(mine)]))["search"].tv_reference
        is None
    )
