"""Memory and time of one value-and-gradient of the tuning objective vs the horizon.

    python benchmarks/bench_grad_memory.py [T ...]   (default 12.5 25 50 100 s; 16 scenarios)

The function is the one the gradient tuners differentiate (``tuning.tuners.objective.z_loss``:
the default ``Objective``, chatter budget included, of SMC-TD on the circle, smooth sat, over
16 'paper' scenarios).
Reports XLA's temporary buffer size of the compiled function (what reverse mode keeps:
with the checkpointed scan body it grows linearly in the horizon, ~1 KB per control step
for 16 scenarios in float32) and the time of one compiled call.
"""

import sys
import time

import jax
import jax.numpy as jnp

import wmr_jax
from tuning.tuners import Objective, Parameterization
from tuning.tuners.objective import Data, z_loss
from wmr_jax.model import distributions


def one(T, S=16):
    problem = wmr_jax.Problem.build("circle", "smctd", t_final=T)
    batch, _ = distributions.sample(distributions.preset("paper", T), jax.random.PRNGKey(0), S)
    param = Parameterization("smctd")
    # the budget's reference torque TV per scenario: its values do not change the cost
    data = Data(batch, jnp.ones(S, problem.ref.t.dtype))
    args = (problem, param, Objective(), data)
    z = param.from_gains(wmr_jax.gains())
    c = jax.jit(jax.value_and_grad(z_loss)).lower(z, *args).compile()
    ma = c.memory_analysis()
    c(z, *args)[1].block_until_ready()
    t = time.perf_counter()
    c(z, *args)[1].block_until_ready()
    dt = time.perf_counter() - t
    temp = getattr(ma, "temp_size_in_bytes", float("nan"))
    print(
        f"T={T:6.1f} s  steps={problem.n_steps:5d}  scenarios={S}  "
        f"XLA temp={temp / 1e6:7.3f} MB  grad={dt:.3f} s",
        flush=True,
    )


if __name__ == "__main__":
    for T in [float(x) for x in sys.argv[1:]] or [12.5, 25.0, 50.0, 100.0]:
        one(T)
