"""wmr_jax.xla.traces: a jitted function whose traced program is kept on disk gives the plain
jax.jit results bit for bit, is not traced again by a fresh process (a new wrapper with
the in-process table empty), keys on what changes the program, and survives a bad file."""

import dataclasses
import os
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wmr_jax
from wmr_jax import controllers as C
from wmr_jax.xla import traces

TRACED = []


def _f(x, scale, *, power):
    TRACED.append(1)  # runs at trace time only
    return {"y": jnp.sin(x) * scale**power, "n": (jnp.sum(x),)}


@pytest.fixture
def store(tmp_path):
    traces.enable(str(tmp_path))
    yield tmp_path
    traces.enable(None)


def test_stored_program_is_the_plain_program_and_is_not_traced_again(store):
    x = jnp.linspace(0.0, 1.0, 7)
    plain = jax.jit(_f, static_argnames=("power",))(x, 2.0, power=3)
    TRACED.clear()
    first = traces.reusable(_f, static_argnames=("power",))(x, 2.0, power=3)
    assert len(TRACED) >= 1 and len(os.listdir(store)) == 2  # program and output tree
    TRACED.clear()
    fresh = traces.reusable(_f, static_argnames=("power",))  # as in a new process
    again = fresh(x, 2.0, power=3)
    assert TRACED == []
    for r in (first, again):
        np.testing.assert_array_equal(r["y"], plain["y"])
        np.testing.assert_array_equal(r["n"][0], plain["n"][0])
    fresh(x, 2.0, power=2)  # another static value: another program
    fresh(jnp.ones(3), 2.0, power=3)  # another shape: another program
    assert len(os.listdir(store)) == 6


def test_source_change_keys_a_new_program(store, monkeypatch):
    x = jnp.ones(4)
    traces.reusable(_f, static_argnames=("power",))(x, 1.0, power=1)
    monkeypatch.setitem(traces._SOURCES, __name__.split(".")[0], "changed")
    TRACED.clear()
    traces.reusable(_f, static_argnames=("power",))(x, 1.0, power=1)
    assert len(TRACED) >= 1 and len(os.listdir(store)) == 4


def test_bad_stored_file_falls_back_to_tracing(store):
    x = jnp.arange(5.0)
    want = jax.jit(_f, static_argnames=("power",))(x, 3.0, power=2)["y"]
    traces.reusable(_f, static_argnames=("power",))(x, 3.0, power=2)
    for name in os.listdir(store):
        (store / name).write_bytes(b"not a program")
    got = traces.reusable(_f, static_argnames=("power",))(x, 3.0, power=2)["y"]
    np.testing.assert_array_equal(got, want)


@pytest.mark.slow
def test_evaluate_through_a_stored_trace_is_bit_for_bit(store):
    prob = wmr_jax.Problem.build("circle", "smctd", t_final=1.0, sat="hard")
    batch, _ = wmr_jax.model.distributions.sample(
        wmr_jax.Distribution(t_final=1.0), jax.random.PRNGKey(1), 3
    )
    g = wmr_jax.gains()
    traces.enable(None)
    m0, s0 = wmr_jax.evaluate(prob, g, batch)
    traces.enable(str(store))
    m1, s1 = wmr_jax.evaluate(prob, g, batch)  # exports and runs the stored program
    assert len(os.listdir(store)) >= 2
    np.testing.assert_array_equal(s0, s1)
    for k in m0:
        np.testing.assert_array_equal(m0[k], m1[k], err_msg=k)


def test_static_nodes_round_trip_as_data():
    """The static NamedTuples of a pytree (register_static: Spec, Label) are leafless nodes
    whose values are in the treedef: stored as data and read back as the same treedef."""
    import json

    prob = wmr_jax.Problem.build("circle", "smctd", t_final=1.0, sat="hard")
    prob = prob.with_spec(slots=(1, 0, 2))  # a tuple inside a static value
    t = jax.tree_util.tree_structure((prob, wmr_jax.gains()))
    back = traces.data_to_tree(json.loads(json.dumps(traces.tree_to_data(t))))
    assert back == t and "Spec[" in repr(back)
    assert jax.tree_util.tree_leaves(prob.spec) == []
    other = jax.tree_util.tree_structure(prob.with_spec(sat="smooth"))
    assert other != jax.tree_util.tree_structure(prob)  # the static values key the tree


def test_a_stored_tree_of_an_unknown_type_is_refused():
    with pytest.raises(ValueError, match="unknown type"):
        traces.data_to_tree(["wmr_jax.simulation.problem:Gone", None, []])


def test_a_stored_tree_of_another_version_of_a_type_is_refused():
    """A tree stored when Problem was a dataclass (static fields as aux data, six children)
    no longer fits the NamedTuple: refused (the store then traces again), never rebuilt
    with wrong static values."""
    spec = {"nt": "wmr_jax.simulation.spec:Spec", "v": list(wmr_jax.Spec())}
    old = ["wmr_jax.simulation.problem:Problem", {"tuple": [spec, 3.0, "circle"]}, ["*"] * 6]
    with pytest.raises(ValueError, match="does not fit"):
        traces.data_to_tree(old)
    plain = ["wmr_jax.simulation.spec:Spec", None, ["*"] * len(wmr_jax.Spec._fields)]
    with pytest.raises(ValueError, match="does not fit"):  # Spec is static now
        traces.data_to_tree(plain)


@dataclasses.dataclass(frozen=True)
class _Clipped(C.SMCTD):
    """A user's controller with a configuration field of its own (module level: a stored
    tree names its type, looked up, never imported)."""

    name: ClassVar[str] = "clipped"
    limit: float = 3.0


def test_a_controller_configuration_round_trips_as_data():
    """A controller object in a static node is stored as its trace_data (every field, the
    saturation and allocation by name) and rebuilt as an equal object, a subclass's own
    configuration fields included."""
    import json

    for ctrl in (C.get("pid", sat="hard", alloc="literal"), _Clipped(sat="hard", limit=2.5)):
        data = traces._aux_to_data(ctrl)
        back = traces._data_to_aux(json.loads(json.dumps(data)))
        assert back == ctrl and type(back) is type(ctrl)
