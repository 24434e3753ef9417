"""Memory and time of one value-and-gradient of the tuning objective vs the horizon.

    python benchmarks/bench_grad_memory.py [T ...]   (default 12.5 25 50 100 s; 16 scenarios)

Reports XLA's temporary buffer size of the compiled function (what reverse mode keeps:
with the checkpointed scan body it grows linearly in the horizon, ~1 KB per control step
for 16 scenarios in float32) and the time of one compiled call.
"""
import sys
import time

import jax

import wmr_jax
from tuning import api
from tuning import objective as O
from tuning.parameterize import Parameterization


def one(T, S=16):
    prob = O.make_problem("circle", "smctd", t_final=T)
    data = api.sample_data("paper", jax.random.PRNGKey(0), S, T)
    p = Parameterization("smctd")
    f = jax.jit(jax.value_and_grad(O.make_loss(prob, O.ObjectiveConfig(), p, data)))
    z = p.from_gains(wmr_jax.gains())
    c = f.lower(z).compile()
    ma = c.memory_analysis()
    c(z)[1].block_until_ready()
    t = time.perf_counter()
    c(z)[1].block_until_ready()
    dt = time.perf_counter() - t
    temp = getattr(ma, "temp_size_in_bytes", float("nan"))
    print(f"T={T:6.1f} s  steps={int(round(T / 0.1)):5d}  scenarios={S}  "
          f"XLA temp={temp / 1e6:7.3f} MB  grad={dt:.3f} s", flush=True)


if __name__ == "__main__":
    for T in [float(x) for x in sys.argv[1:]] or [12.5, 25.0, 50.0, 100.0]:
        one(T)
