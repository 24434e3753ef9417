"""The declarations (wmr_jax/model/quantity.py): every quantity a user writes is declared
once with units and a range; the draws are keyed by name, so adding a quantity changes no
other draw; a plausible-range refusal names the likely unit slip."""

import dataclasses
import math
import zlib

import jax
import numpy as np
import pytest

import wmr_jax
from wmr_jax.model import _robot_file as RF
from wmr_jax.model import distributions as D
from wmr_jax.model import quantity as Q
from wmr_jax.model import robot as R


def all_declared():
    return list(D.QUANTITIES) + list(RF.BODY) + list(R.LIMITS)


@pytest.mark.parametrize("q", all_declared(), ids=lambda q: q.name)
def test_every_quantity_states_units_constraint_and_range(q):
    assert q.units and q.doc
    assert q.constraint in Q.CONSTRAINTS
    if q.kind in ("range", "prob"):
        assert q.off is not None, "a drawn quantity needs an off value"
        assert q.check(q.off, "off") == q.off, "the off value must pass its own checks"
    if q in RF.BODY or q in R.LIMITS:
        if q.kind in ("scalar", "points"):
            assert q.plausible is not None, "a robot-file number needs a plausible range"
    if q.default is not None and q.kind not in ("names", "text"):
        assert q.check(q.default, "default") is not None
    for v in q.bad_values():
        with pytest.raises(ValueError, match=q.name):
            q.check(v, "here")


def test_a_quantity_without_units_is_refused_at_declaration():
    with pytest.raises(ValueError, match="units"):
        Q.Quantity("x", "", "a thing")


def test_no_two_declarations_share_a_name_within_a_table():
    for group in (D.QUANTITIES, RF.BODY, R.LIMITS):
        names = [q.name for q in group]
        assert len(names) == len(set(names))


@pytest.mark.parametrize(
    "key,value,hint",
    [
        ("wheel_radius", 3.3, "centimetres? 0.033 m"),
        ("track_width", 288.0, "millimetres? 0.288 m"),
        ("mass", 1550.0 * 10, "grams? 15.5 kg"),
    ],
)
def test_plausible_range_names_the_unit_slip(key, value, hint):
    with pytest.raises(ValueError) as e:
        RF.PHYSICAL[key].check(value, "robot.toml: [robot]")
    assert f"{key} = {value:g} m" in str(e.value) or f"{key} = {value:g} kg" in str(e.value)
    assert hint in str(e.value)


def test_unknown_key_says_did_you_mean():
    with pytest.raises(ValueError, match="did you mean wheel_radius"):
        RF.params_kwargs({"wheel_radiu": 0.1}, "[robot]")


def test_off_is_the_ideal_plant():
    off = D.Distribution.off()
    b, table = D.sample(off, jax.random.PRNGKey(3), 8)
    for k, v in table.items():
        assert np.all(np.asarray(v) == 0.0), k
    assert np.all(np.asarray(b.scenario.payload.mass) == 0.0)


def test_adding_a_quantity_changes_no_other_draw(monkeypatch):
    """A new declared range (drawn from its own name's key) leaves every other drawn value
    of every scenario bit for bit as it was."""

    @dataclasses.dataclass(frozen=True)
    class WithExtra(D.Distribution):
        extra_mass: tuple = Q.field(
            (0.0, 1.0), units="kg", kind="range", constraint="nonneg", off=(0.0, 0.0), doc="x"
        )

    key = jax.random.PRNGKey(11)
    before = jax.vmap(lambda i: D._draw_one(D.Distribution(), jax.random.fold_in(key, i)))(
        np.arange(16)
    )
    extra = Q.declared(WithExtra)
    monkeypatch.setattr(D, "QUANTITIES", extra)
    monkeypatch.setattr(D, "RANGES", tuple(q for q in extra if q.kind == "range"))
    after = jax.vmap(lambda i: D._draw_one(WithExtra(), jax.random.fold_in(key, i)))(np.arange(16))
    assert set(after) == set(before) | {"extra_mass"}
    assert np.ptp(np.asarray(after["extra_mass"])) > 0  # it is drawn
    for k, v in before.items():
        np.testing.assert_array_equal(
            np.asarray(jax.random.key_data(v) if k == "key" else v),
            np.asarray(jax.random.key_data(after[k]) if k == "key" else after[k]),
            err_msg=k,
        )


def test_draw_keys_are_stable_hashes():
    # crc32 of the name: the same in every process (Python's hash() is salted)
    assert Q.name_hash("payload_mass") == zlib.crc32(b"payload_mass") & 0x7FFFFFFF
    assert len({Q.name_hash(q.name) for q in D.QUANTITIES}) == len(D.QUANTITIES)


def test_scaled_follows_the_declared_scale():
    r = R.Robot(wmr_jax.RobotParams.drishti(), caster_x=-0.187)  # half Drishti's depth
    d = R.scaled(D.Distribution(), r)
    f = R.scale_factors(r)
    assert f["length"] == pytest.approx(0.5)
    for q in D.QUANTITIES:
        if q.scale and q.kind == "range":
            lo, hi = getattr(D.Distribution(), q.name)
            assert getattr(d, q.name) == pytest.approx((lo * f[q.scale], hi * f[q.scale]))
    assert math.isinf(d.torque_limit)


def test_the_docs_table_is_generated_from_the_declarations():
    """docs/quantities.md is what ``python -m wmr_jax.io.quantities_doc`` writes."""
    import os

    from wmr_jax.io import quantities_doc

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    with open(os.path.join(root, "docs", "quantities.md"), encoding="utf-8") as f:
        assert f.read() == quantities_doc.render(), (
            "docs/quantities.md is stale: python -m wmr_jax.io.quantities_doc > docs/quantities.md"
        )


def test_friction_asymmetry_loads_the_right_wheel_and_turns_the_robot_right():
    """The effect added through docs/extending.md: a drawn asymmetry a puts (1 + a) of the
    drawn friction on the right wheel and (1 - a) on the left; under equal torques the
    robot, driving straight ahead, then turns towards the more braked right wheel
    (heading decreasing), by a rate that grows with a. Off (a = 0) it changes nothing,
    bit for bit."""
    import jax.numpy as jnp

    import wmr_jax

    off = D.Distribution.off()
    base = dataclasses.replace(off, viscous=(0.6, 0.6), coulomb=(0.2, 0.2))
    asym = dataclasses.replace(base, friction_asym=(0.3, 0.3))
    key = jax.random.PRNGKey(5)
    b0, t0 = D.sample(base, key, 4)
    b1, t1 = D.sample(asym, key, 4)
    v0 = np.asarray(b0.scenario.friction.viscous)
    np.testing.assert_allclose(np.asarray(b1.scenario.friction.viscous), v0 * [1.3, 0.7])
    np.testing.assert_allclose(
        np.asarray(b1.scenario.friction.coulomb),
        np.asarray(b0.scenario.friction.coulomb) * [1.3, 0.7],
    )
    for k in set(t0) - {"friction_asym"}:  # every other drawn value as it was
        np.testing.assert_array_equal(np.asarray(t0[k]), np.asarray(t1[k]), err_msg=k)
    same = D.sample(dataclasses.replace(base, friction_asym=(0.0, 0.0)), key, 4)[0]
    np.testing.assert_array_equal(np.asarray(same.scenario.friction.viscous), v0)

    p = wmr_jax.RobotParams.drishti()
    torques = jnp.full((40, 2), 3.0)
    heading = []
    for a in (0.0, 0.2, 0.4):
        d = dataclasses.replace(base, friction_asym=(a, a))
        scen = jax.tree_util.tree_map(lambda x: x[0], D.sample(d, key, 1)[0].scenario)
        res = wmr_jax.simulate_open_loop(p, torques, 0.05, scenario=scen, substeps=2)
        heading.append(float(res.q[-1, 2] - res.q[0, 2]))
    assert abs(heading[0]) < 1e-6 and 0 > heading[1] > heading[2], heading


def test_set_flags_parse_by_declaration_and_reach_the_distribution():
    """``--set`` values are parsed by their quantity's kind and applied after the robot
    scaling (tuning's Scenarios.resolve), so the study draws from them."""
    from tuning.cli.sets import parse_sets
    from tuning.tuners.scenarios import Scenarios

    sets = parse_sets(["payload_mass=0:5", "step_prob=0.25", "encoders=true", "base=none"])
    assert sets == (
        ("payload_mass", (0.0, 5.0)),
        ("step_prob", 0.25),
        ("encoders", True),
        ("base", "none"),
    )
    d = Scenarios(overrides=sets).resolve(25.0)
    assert (d.payload_mass, d.step_prob, d.encoders, d.base) == ((0.0, 5.0), 0.25, True, "none")
    assert d.delay == D.ACTUATOR_RANGES["delay"]  # the rest as the default resolves it
    _, table = D.sample(d, jax.random.PRNGKey(0), 64)
    assert float(np.max(table["payload_mass"])) <= 5.0
    with pytest.raises(ValueError, match="did you mean payload_mass"):
        Scenarios(overrides=(("payload_mas", (0.0, 1.0)),))
