"""``Spec.slots``: the closed loop evaluates only the payload, slip and skid slots in use.

The slots left out hold exact zeros (no mass, no slip ratio, no skid velocity), so the
loop with its slots trimmed is the loop over all slots to round-off (float64, forward and
gradient, both plant paths); the program is smaller; a slot count that would drop an
effect is refused; and the tuner's batches share one layout."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wmr_jax as W
from wmr_jax.model import scenario as S
from wmr_jax.model.actuator import Actuator
from wmr_jax.model.payload import N_ITEMS
from wmr_jax.model.scenario import ALL_SLOTS
from wmr_jax.simulation.spec import check_slots, resolve

T_FINAL, SUB = 3.0, 4


def _scenario(actuator=False):
    """Items in slots 0 and 3 (slot 3 present from 1.0 s to 2.2 s), a slip event on the
    left wheel in slot 1, a skid in slot 0; the other slots empty."""
    sc = S.paper()
    pl = sc.payload._replace(
        mass=sc.payload.mass.at[0].set(4.0).at[3].set(2.5),
        px=sc.payload.px.at[0].set(0.1).at[3].set(-0.2),
        py=sc.payload.py.at[3].set(0.08),
        t_on=sc.payload.t_on.at[3].set(1.0),
        t_off=sc.payload.t_off.at[0].set(jnp.inf).at[3].set(2.2),
    )
    sl = sc.slip._replace(t0=sc.slip.t0.at[1].set(0.7), dur=sc.slip.dur.at[1].set(0.5))._replace(
        kappa_l=sc.slip.kappa_l.at[1].set(0.3)
    )
    sk = sc.skid._replace(
        t0=sc.skid.t0.at[0].set(1.5), dur=sc.skid.dur.at[0].set(0.4), v=sc.skid.v.at[0].set(0.05)
    )
    sc = sc._replace(payload=pl, slip=sl, skid=sk)
    if actuator:
        sc = sc._replace(actuator=Actuator.make(0.03, 0.02))
    return sc


def _run(sc, slots, gains=None):
    nominal = W.RobotParams.drishti()
    ref = W.paths.get("circle").sample(nominal, T_FINAL, 0.1)
    spec = W.Spec.for_scenario(sc, substeps=SUB)._replace(slots=slots)
    g = W.gains() if gains is None else gains
    return W.closed_loop(W.Problem.from_reference(ref, nominal, spec), nominal, g, sc)


def test_active_slots_counts_up_to_the_last_slot_in_use():
    assert S.active_slots(S.paper()) == (0, 0, 0)
    assert S.active_slots(_scenario()) == (4, 2, 1)
    exp = S.experiment(0, 5.0)  # the LRF and 6 steps, 3 random slips
    assert S.active_slots(exp) == (7, 3, 0)
    # a batch: the slots any scenario uses
    assert S.active_slots(S.stack([S.paper(), _scenario(), exp])) == (7, 3, 1)
    assert S.active_slots(S.paper(), exp) == (7, 3, 0)
    assert W.Spec.for_scenario(_scenario()).slots == (4, 2, 1)


@pytest.mark.slow
@pytest.mark.usefixtures("x64")
@pytest.mark.parametrize("actuator", [False, True])
def test_trimmed_slots_are_all_slots_to_round_off(actuator):
    sc = _scenario(actuator)
    full, trim = _run(sc, ALL_SLOTS), _run(sc, None)
    assert W.Spec.for_scenario(sc).slots == (4, 2, 1)
    # the effects in the kept slots act: without them the run differs
    bare = _run(sc._replace(payload=S.paper().payload, skid=S.paper().skid), None)
    assert np.max(np.abs(np.asarray(bare.q) - np.asarray(full.q))) > 1e-4
    for a, b in ((full.q, trim.q), (full.qdot, trim.qdot), (full.tau, trim.tau)):
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=1e-12, atol=1e-12)
    for k in full.metrics:
        np.testing.assert_allclose(trim.metrics[k], full.metrics[k], rtol=1e-12, atol=1e-12)


@pytest.mark.slow
@pytest.mark.usefixtures("x64")
def test_gradient_with_trimmed_slots_is_the_full_gradient():
    sc = _scenario(actuator=True)

    def loss(lam, slots):
        g = W.gains()._replace(lam=lam)
        return _run(sc, slots, g).metrics["avg_path_err_mm"]

    lam = W.gains().lam
    g_full = jax.grad(loss)(lam, ALL_SLOTS)
    g_trim = jax.grad(loss)(lam, (4, 2, 1))
    assert np.all(np.isfinite(g_full)) and np.max(np.abs(g_full)) > 0
    np.testing.assert_allclose(g_trim, g_full, rtol=1e-10, atol=1e-12)


def test_the_trimmed_program_is_smaller():
    """The paper scenario (no items, slips or skids): the lowered program without the
    slots has far fewer operations than the one over all of them."""
    sc = S.paper()
    nominal = W.RobotParams.drishti()
    ref = W.paths.get("circle").sample(nominal, 1.0, 0.1)

    def ops(slots):
        spec = W.Spec.for_scenario(sc, substeps=2, save=False)._replace(slots=slots)
        f = jax.jit(
            lambda g: (
                W.closed_loop(W.Problem.from_reference(ref, nominal, spec), nominal, g, sc).metrics
            )
        )
        return f.lower(W.gains()).as_text().count(" = ")

    full, trim = ops(ALL_SLOTS), ops((0, 0, 0))
    assert trim < 0.8 * full, (trim, full)


def test_too_few_slots_is_refused_with_the_slot_named():
    sc = _scenario()
    with pytest.raises(ValueError, match="uses 4 payload items but spec.slots evaluates 3"):
        resolve(W.Spec(slots=(3, 2, 1)), sc)
    with pytest.raises(ValueError, match="uses 1 skid events"):
        resolve(W.Spec(slots=(4, 2, 0)), sc)
    for bad in ((1, 2), (N_ITEMS + 1, 0, 0), (-1, 0, 0), (True, 0, 0), (1.5, 0, 0), "abc", 3):
        with pytest.raises(ValueError, match="spec.slots must be"):
            check_slots(bad)
    assert resolve(W.Spec(slots=(8, 4, 4)), sc).slots == (8, 4, 4)  # more is allowed


def test_traced_scenarios_get_every_slot():
    seen = []

    def f(sc):
        seen.append(resolve(W.Spec(), sc).slots)
        return sc.tau_max

    jax.jit(f)(S.paper())
    assert seen == [ALL_SLOTS]
    assert resolve(W.Spec(), S.paper()).slots == (0, 0, 0)


def _batch(*scenarios):
    p = W.RobotParams.drishti()
    params = jax.tree_util.tree_map(lambda x: jnp.stack([x] * len(scenarios)), p)
    return W.Batch(params, S.stack(list(scenarios)))


def test_problem_slots_cover_every_batch_given():
    prob = W.Problem.build(t_final=2.0)
    a = _batch(S.paper(), _scenario())
    b = _batch(S.experiment(0, 2.0), S.experiment(1, 2.0))
    assert prob.for_batch(a).spec.slots == (4, 2, 1)
    both = prob.with_slots(a, b)
    assert both.spec.slots == (7, 3, 1)
    # for_batch keeps what the problem holds, so both batches take one program
    assert both.for_batch(a).spec.slots == both.for_batch(b).spec.slots == (7, 3, 1)
    assert prob.with_spec(slots=(8, 0, 0)).for_batch(a).spec.slots == (8, 2, 1)


@pytest.mark.slow
def test_a_traced_effect_beyond_the_slots_is_reported_not_simulated():
    """A problem whose slots came from the paper scenario (none), then run on a traced
    batch with a payload item: the run is marked UNSIMULATED, never silently wrong; with
    slots=None the item is simulated."""
    prob = W.Problem.build(t_final=1.0).with_spec(substeps=2)
    paper = _batch(S.paper())
    prob0 = prob.for_batch(paper)
    assert prob0.spec.slots == (0, 0, 0)
    item = _batch(_scenario())
    run = jax.jit(lambda p, b: W.simulate_batch(p, W.gains(), b))
    bad = run(prob0, item)
    assert int(bad.status[0]) == W.Status.UNSIMULATED
    assert W.STATUS_NAMES[int(bad.status[0])] == "effect beyond spec.slots, not simulated"
    assert np.all(np.isfinite(np.asarray(bad.metrics["avg_path_err_mm"])))
    ok = run(prob0.with_spec(slots=None), item)
    assert int(ok.status[0]) == W.Status.OK
    assert int(run(prob0, paper).status[0]) == W.Status.OK  # the slots' own scenario runs
    with pytest.raises(ValueError, match="spec.slots evaluates 0"):
        resolve(prob0.spec, _scenario())  # concrete: refused before building
