"""A CPU split into host devices (``wmr_jax.xla.host_devices``; ``wmr tune`` splits into 2
by default): ``wmr_jax.spread`` shards a batch over them, and evaluation, the training
loss and its gradient give the one-device numbers (to round-off: XLA vectorises a
narrower batch per device); a whole ``wmr tune`` run is compared in test_distributed.py.
Each check runs in a fresh process, since the split must be asked for before JAX starts."""

import os

import numpy as np
import pytest
from helpers import python_json

from wmr_jax.xla import host_devices

pytestmark = pytest.mark.slow  # spawns processes / runs the notebooks or a peer: the slow tier

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

SCRIPT = r"""
import json, sys
import jax, jax.numpy as jnp, numpy as np
import wmr_jax
from wmr_jax.simulation import run as P
from tuning.autotune import Scenarios
from tuning.tuners import objective as O
from tuning.tuners.objective import Data, Objective
from tuning.tuners.parameterize import Parameterization
from tuning.tuners.parameterize import Bounds
assert jax.local_device_count() == 2, jax.devices()
prob = wmr_jax.Problem.build("circle", "smctd", t_final=2.0, sat="hard")
train, held, _ = Scenarios(n_train=4, n_heldout=6, seed=3).batches(prob.t_final)
g = wmr_jax.gains()
spread = wmr_jax.spread(held)
odd = wmr_jax.spread(held.take(np.arange(5)))
out = {
    "spread_devices": len(spread.scenario.tau_max.sharding.device_set),
    "odd_devices": len(odd.scenario.tau_max.sharding.device_set),
}
m2, s2 = wmr_jax.evaluate(prob, g, held)  # chunks of 32, spread over both devices
P.spread = lambda b: b  # the same chunks on device 0 alone
m1, s1 = wmr_jax.evaluate(prob, g, held, chunk=32)
out["eval"] = {k: [np.asarray(m1[k]).tolist(), np.asarray(m2[k]).tolist()] for k in m1}
out["status"] = [s1.tolist(), s2.tolist()]
param = Parameterization("smctd", False, Bounds(), g)
z = jnp.asarray(param.from_gains(g))
p = prob.for_batch(train)
vg = jax.jit(jax.value_and_grad(O.z_loss))
obj = Objective(tv_budget=None)
v1, g1 = vg(z, p, param, obj, Data(train))
v2, g2 = vg(z, p, param, obj, Data(wmr_jax.spread(train)))
out["loss"] = [float(v1), float(v2)]
out["grad"] = [np.asarray(g1).tolist(), np.asarray(g2).tolist()]
print(json.dumps(out))
"""


def _env(**kw):
    env = dict(os.environ, JAX_PLATFORMS="cpu", JAX_ENABLE_X64="0", MPLBACKEND="Agg", **kw)
    env.pop("XLA_FLAGS", None)
    return env


def test_two_host_devices_give_the_one_device_numbers():
    env = _env()
    host_devices(2, env)
    out = python_json(SCRIPT, env=env, timeout=900, cwd=ROOT)
    assert out["spread_devices"] == 2 and out["odd_devices"] == 1
    assert out["status"][0] == out["status"][1]
    for k, (one, two) in out["eval"].items():
        np.testing.assert_allclose(two, one, rtol=2e-5, atol=1e-6, err_msg=k)
    np.testing.assert_allclose(out["loss"][1], out["loss"][0], rtol=2e-5)
    np.testing.assert_allclose(out["grad"][1], out["grad"][0], rtol=1e-4, atol=1e-6)
    assert np.linalg.norm(out["grad"][0]) > 0


COMPILES = r"""
import collections, json, sys
import jax
import tuning as T
import wmr_jax as W
from tuning.studies.stress import Stress
from tuning.tuners.objective import Objective
assert jax.local_device_count() == 2, jax.devices()
seen = collections.Counter()
def listener(event, duration, **kw):
    if event == "/jax/core/compile/backend_compile_duration":
        seen[kw.get("fun_name", "?")] += 1
jax.monitoring.register_event_duration_secs_listener(listener)
grid = (Stress("none"), Stress("delay 10 ms", delay=0.01), Stress("gains x0.8", gains_scale=0.8))
res = T.tune(
    W.Problem.build(t_final=1.5, sat="hard"),
    T.Scenarios(n_train=4, n_heldout=4, n_test=4, actuator=True),
    tuner="adam",
    objective=Objective(tv_budget=None),
    stopping=T.Stopping(steps=4, eval_every=1, checkpoint_every=100),
    run=T.RunOptions(out=sys.argv[1], progress=False, plots=True, stress=grid),
)
out = {"compiles": dict(seen), "steps": len(res.history), "stress": "stress" in res.report}
print(json.dumps(out))
"""


def test_two_devices_compile_the_training_step_and_the_evaluation_once(tmp_path):
    """On 2 host devices the training step's outputs come back replicated over both, so
    its inputs are placed that way from the first step (``wmr_jax.replicate``); and the
    stress grid's unstressed points run the actuator path, so held-out, test and stress
    evaluations share one program. Before either, each compiled twice (~9 s and ~3.5 s
    of the main job's first run). The tracking figures' runs come out of the test
    evaluation (``evaluate(..., keep=(0,))``): no program of their own (2.9 s)."""
    env = _env()
    host_devices(2, env)
    out = python_json(COMPILES, str(tmp_path / "run"), env=env, timeout=900, cwd=ROOT)
    c = out["compiles"]
    assert out["steps"] == 4 and out["stress"]
    assert c.get("jit(_adam_step)") == 1, c
    # one closed-loop program: evaluate's, no other for the tracking figures' runs
    assert [k for k in c if "simulate_batch" in k] == ["jit(simulate_batch)"], c
    assert c["jit(simulate_batch)"] == 1, c
    assert (tmp_path / "run" / "tracking_tuned.png").stat().st_size > 1000


def test_host_devices_bad_count_is_named():
    for bad in (0, -1, 2.0, True, "2"):
        with pytest.raises(ValueError, match="host devices"):
            host_devices(bad, {})
    env = {"XLA_FLAGS": "--foo --xla_force_host_platform_device_count=4"}
    assert host_devices(3, env) == "--foo --xla_force_host_platform_device_count=3"
