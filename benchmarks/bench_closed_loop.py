"""Closed-loop throughput: python benchmarks/bench_closed_loop.py [--quick] [--devices N]

SMC-TD, td = 0.1 s, 10 RK4 substeps, circle, paper payload (section IV |sin| profile).
Prints one table:
  forward substeps/s in float32 and float64 at batch 4096 (1 device and N host devices,
  the batch sharded over a Mesh), compile time; the tuner's batch (16 scenarios) over the
  same horizon, best and median of 30 runs per device count; value_and_grad of the mean
  path error w.r.t. the gains and its share of the forward rate; the compiled temp memory
  of forward and reverse mode against the horizon (memory_analysis()); the plain NumPy
  closed loop (tests/numpy_reference.py) and the speed ratio; scaling with batch size and
  horizon.

XLA flags are set here, before JAX starts: the CPU is split into N devices (default: all
cores) with --xla_force_host_platform_device_count; --classic-emitters adds the flag of
wmr_jax/xla/__init__.py (XLA's classic CPU fusion emitters) to compare.
Also prints the per-substep rate for 1, 2, 5, 10, 20, 50 RK4 substeps per control period.
Throughput in RK4 substeps per second = scenarios * control steps * substeps / wall time
(best of a few runs, after compilation).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import time

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--quick", action="store_true", help="smaller sweeps (about a minute or two)")
ap.add_argument(
    "--devices", type=int, default=os.cpu_count() or 1, help="host devices (default: cores)"
)
ap.add_argument("--batch", type=int, default=4096)
ap.add_argument("--substeps-only", action="store_true", help="only the substeps sweep")
ap.add_argument(
    "--classic-emitters",
    action="store_true",
    help="--xla_cpu_use_fusion_emitters=false (wmr_jax/xla/__init__.py)",
)
ap.add_argument(
    "--cliff",
    action="store_true",
    help="only the minimal reproducer of the one-substep cliff (docs/performance.md)",
)
ap.add_argument("--horizon", type=float, default=None, help="substeps sweep/--mujoco horizon [s]")
ap.add_argument(
    "--numba",
    action="store_true",
    help="only the hand-written Numba peer (benchmarks/numba_loop.py; needs numba)",
)
ap.add_argument("--mujoco", action="store_true", help="only the MuJoCo peer (mujoco_peer.py)")
ap.add_argument(
    "--parts",
    action="store_true",
    help="only the cost of sin/cos per element (XLA's and wmr_jax.xla._trig's) and the forward "
    "rate with all payload/slip/skid slots against only those used "
    "(docs/performance_log.md#only-the-slots-in-use-specslots)",
)
ap.add_argument(
    "--kernels",
    type=int,
    metavar="SUBSTEPS",
    default=None,
    help="only a per-kernel profile of the forward program (batch --batch, 1 device, 2 s "
    "horizon) at SUBSTEPS substeps: XLA's CPU kernel timings via jax.profiler "
    "(docs/performance_log.md#per-kernel-profiles-2026-12-15)",
)
args = ap.parse_args()
os.environ["XLA_FLAGS"] = (
    os.environ.get("XLA_FLAGS", "")
    + f" --xla_force_host_platform_device_count={args.devices}"
    + (" --xla_cpu_use_fusion_emitters=false" if args.classic_emitters else "")
    + (" --xla_cpu_enable_xprof_traceme=true" if args.kernels is not None else "")
).strip()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from jax.sharding import Mesh, NamedSharding  # noqa: E402
from jax.sharding import PartitionSpec as P  # noqa: E402

sys.path.insert(
    0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "tests")
)
sys.path.insert(
    0, os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
)  # this checkout's code, not an installed copy
import numpy_reference as NR  # noqa: E402

import wmr_jax  # noqa: E402
from wmr_jax.model import scenario as S  # noqa: E402

TD, SUB = 0.1, 10


def SCENARIO():
    """The benchmark's scenario, the same for JAX and the Numba peer: the paper's |sin|
    payload (section IV) and typical wheel friction."""
    return S.paper()._replace(friction=wmr_jax.model.disturbances.Friction.typical())


REPEAT = 2 if args.quick else 3
rows = []


def row(what, value, note=""):
    rows.append((what, value, note))
    print(f"{what:58s} {value:>14s}  {note}", flush=True)


def setup(batch, t_final, x64):
    jax.config.update("jax_enable_x64", x64)
    nominal = wmr_jax.RobotParams.drishti()
    ref = wmr_jax.paths.get("circle").sample(nominal, t_final, TD)
    sc = SCENARIO()
    scb = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (batch,) + x.shape), sc)
    return nominal, ref, scb


def batched(nominal, ref, save=False, substeps=SUB, slots=None, nest_min=None):
    # the paper scenario has no sensor noise and no actuator: the static flags drop both,
    # and its slots (no payload items, slip or skid events): Spec.slots = (0, 0, 0)
    spec = wmr_jax.Spec.for_scenario(
        SCENARIO(), controller="smctd", td=TD, substeps=substeps, save=save
    )
    if slots is not None:
        spec = spec._replace(slots=slots)
    if nest_min is not None:
        spec = spec._replace(nest_min=nest_min)

    def one(gains, sc):
        return wmr_jax.closed_loop(
            wmr_jax.Problem.from_reference(ref, nominal, spec), nominal, gains, sc
        )

    return jax.vmap(one, in_axes=(None, 0))


def place(tree, mesh):
    return jax.device_put(tree, NamedSharding(mesh, P("s")))


def times(f, *a, repeat=None):
    """Wall seconds of ``repeat`` (default REPEAT) calls of f(*a), each to completion."""
    out = []
    for _ in range(REPEAT if repeat is None else repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(f(*a))
        out.append(time.perf_counter() - t0)
    return np.array(out)


def timed(f, *a):
    return times(f, *a).min()


def forward(batch, t_final, x64, devices, substeps=SUB, slots=None, repeat=None):
    """(RK4 substeps/s of the best run, compile seconds, memory analysis); with ``repeat``
    the rate of every one of that many runs instead of the best."""
    nominal, ref, scb = setup(batch, t_final, x64)
    mesh = Mesh(np.array(devices), ("s",))
    run = batched(nominal, ref, substeps=substeps, slots=slots)
    f = jax.jit(lambda g, sc: run(g, sc).metrics["avg_path_err_mm"])
    g = wmr_jax.gains()
    scb = place(scb, mesh)
    t0 = time.perf_counter()
    c = f.lower(g, scb).compile()
    t_comp = time.perf_counter() - t0
    rates = batch * (ref.t.shape[0] - 1) * substeps / times(c, g, scb, repeat=repeat)
    return (rates.max() if repeat is None else rates), t_comp, c.memory_analysis()


def tuner_batch_rows(t_final, one_dev, all_dev, n=30):
    """The tuner's batch (16 scenarios) over the tuning horizon: one run is 10-20 ms, so
    the best of a few runs is the machine's noise; best and median of n runs, per device
    count."""
    for devs in (one_dev, all_dev) if len(all_dev) > 1 else (one_dev,):
        r, tc, _ = forward(16, t_final, False, devs, repeat=n)
        row(
            f"forward float32, batch 16, horizon {t_final:g} s, {len(devs)} device(s)",
            f"{r.max() / 1e6:.2f} M/s",
            f"best of {n}; median {np.median(r) / 1e6:.2f} M/s; compile {tc:.1f} s",
        )


def grad(batch, t_final, x64, devices, only_memory=False, nest_min=None):
    nominal, ref, scb = setup(batch, t_final, x64)
    mesh = Mesh(np.array(devices), ("s",))
    run = batched(nominal, ref, nest_min=nest_min)

    def loss(lam, sc):
        return jnp.mean(run(wmr_jax.gains()._replace(lam=lam), sc).metrics["avg_path_err_mm"])

    lam = wmr_jax.gains().lam
    scb = place(scb, mesh)
    t0 = time.perf_counter()
    c = jax.jit(jax.value_and_grad(loss)).lower(lam, scb).compile()
    t_comp = time.perf_counter() - t0
    if only_memory:
        return None, t_comp, c.memory_analysis()
    n = ref.t.shape[0] - 1
    return batch * n * SUB / timed(c, lam, scb), t_comp, c.memory_analysis()


def mib(ma):
    return f"{ma.temp_size_in_bytes / 2**20:.1f} MiB" if ma is not None else "n/a"


def cliff(batch=1024):
    """One RK4 step of the fast plant, vmapped: straight-line with the state sliced from and
    stacked into a (batch, 7) array, as the body of a 2-step scan, and on tuples."""
    from jax import lax

    from wmr_jax.model.integrate import rk4_step_tv
    from wmr_jax.model.plant import make_plant

    exo, rhs = make_plant(wmr_jax.RobotParams.drishti(), S.paper())
    R = exo(jnp.asarray(1.0))

    def step(y, tau):
        return rk4_step_tv(rhs(tau), y, 0.01, R, R, R)

    y0 = jax.random.normal(jax.random.PRNGKey(0), (batch, 7))
    tau = jnp.ones((batch, 2))
    cases = {
        "f(y), sliced/stacked": (lambda y, t: jnp.stack(rhs(t)(tuple(y), R)), 1),
        "f(f(f(f(y)))), sliced/stacked": (
            lambda y, t: jnp.stack(rhs(t)(rhs(t)(rhs(t)(rhs(t)(tuple(y), R), R), R), R)),
            4,
        ),
        "RK4 step, sliced/stacked": (lambda y, t: jnp.stack(step(tuple(y), t)), 1),
        "RK4 step in a 2-step scan": (
            lambda y, t: jnp.stack(
                lax.scan(lambda c, _: (step(c, t), None), tuple(y), None, length=2)[0]
            ),
            2,
        ),
    }
    for name, (fn, nf) in cases.items():
        c = jax.jit(jax.vmap(fn)).lower(y0, tau).compile()
        dt = timed(c, y0, tau)
        row(
            f"cliff: {name}, batch {batch}",
            f"{dt / batch / nf * 1e9:.0f} ns",
            "per state and f/step",
        )


def main():
    if args.cliff:
        print(f"XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r}; load average {os.getloadavg()}")
        return cliff()
    B = args.batch if not args.quick else min(args.batch, 1024)
    T = 25.0 if not args.quick else 10.0
    all_dev, one_dev = jax.devices(), jax.devices()[:1]
    nd = len(all_dev)
    print(f"XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r}; load average {os.getloadavg()}")
    print(
        f"jax {jax.__version__}, {nd} host device(s) on {os.cpu_count()} cores; circle, "
        f"paper payload, SMC-TD td={TD}, {SUB} substeps, horizon {T} s, batch {B}"
    )
    print(f"{'measurement':58s} {'value':>14s}  note")
    fwd = {}
    for x64, name in () if args.substeps_only else ((False, "float32"), (True, "float64")):
        for devs, dn in ((one_dev, "1 device"), (all_dev, f"{nd} devices")):
            if dn != "1 device" and nd == 1:
                continue
            rate, tc, _ = forward(B, T, x64, devs)
            fwd[(name, dn)] = rate
            row(f"forward {name}, batch {B}, {dn}", f"{rate / 1e6:.2f} M/s", f"compile {tc:.1f} s")
    best_dn = f"{nd} devices" if nd > 1 else "1 device"
    if not args.substeps_only:
        tuner_batch_rows(T, one_dev, all_dev)
        numba_rows(B, T, fwd, best_dn)
        mujoco_rows(B, T, fwd, best_dn)
    # substeps per control period: per-substep throughput (float32, all devices)
    T_sub = args.horizon or (5.0 if args.quick else 10.0)
    sub_rates = {}
    for ns in (1, 2, 5, 10, 20, 50):
        rate, tc, _ = forward(B, T_sub, False, all_dev, substeps=ns)
        sub_rates[ns] = rate
        row(
            f"forward float32, batch {B}, {ns} substeps, horizon {T_sub:g} s, {best_dn}",
            f"{rate / 1e6:.2f} M/s",
            f"compile {tc:.1f} s",
        )
    worst = min(sub_rates, key=sub_rates.get)
    row(
        "substeps 1..50: best / worst per-substep rate",
        f"{max(sub_rates.values()) / sub_rates[worst]:.2f}x",
        f"worst at {worst} substeps",
    )
    numba_substeps(B, T_sub)
    if args.substeps_only:
        return
    for x64, name in ((False, "float32"), (True, "float64")):
        rate, tc, _ = grad(B, T, x64, all_dev)
        row(
            f"value_and_grad(mean path err, gains.lam) {name}, {best_dn}",
            f"{rate / 1e6:.2f} M/s",
            f"{100 * rate / fwd[(name, best_dn)]:.0f}% of forward; compile {tc:.1f} s",
        )
    # memory against horizon (compiled temp buffers, batch 256, float32)
    for Th in (25.0, 200.0) if args.quick else (12.5, 25.0, 50.0, 100.0, 200.0, 400.0):
        _, _, mf = forward(256, Th, False, one_dev) if not args.quick else (None, None, None)
        _, _, mg = grad(256, Th, False, one_dev, only_memory=True)
        # contrast: one checkpointed scan (O(N) memory)
        _, _, mflat = grad(256, Th, False, one_dev, only_memory=True, nest_min=10**9)
        row(
            f"temp memory, batch 256, horizon {Th:g} s ({int(Th / TD)} steps)",
            mib(mg),
            f"reverse mode as shipped; always single-level {mib(mflat)}; forward {mib(mf)}",
        )
    # NumPy reference: per-scenario Python loop, float64
    jax.config.update("jax_enable_x64", True)
    nominal, ref, scb = setup(1, 2.0, True)
    g = wmr_jax.gains()
    gd = {k: np.asarray(getattr(g, k)) for k in g._fields}
    scd = NR.scenario_dict(S.paper())
    pd = NR.params_dict(nominal)
    n_sc = 2
    t0 = time.perf_counter()
    for _ in range(n_sc):
        NR.closed_loop(pd, pd, gd, scd, ref.t, ref.q, ref.qd, ref.qdd, TD, SUB)
    np_rate = n_sc * (ref.t.shape[0] - 1) * SUB / (time.perf_counter() - t0)
    row(
        "NumPy reference (per-scenario loop, float64)",
        f"{np_rate / 1e3:.2f} k/s",
        f"JAX f64 {best_dn} is {fwd[('float64', best_dn)] / np_rate:.0f}x, f32 "
        f"{fwd[('float32', best_dn)] / np_rate:.0f}x faster",
    )
    # scaling with batch size and horizon (float32, all devices)
    for b in (1, 64, 1024, 4096) if args.quick else (1, 16, 256, 1024, 4096, 16384):
        devs = all_dev if b % nd == 0 else one_dev
        rate, tc, _ = forward(b, 5.0, False, devs)
        row(
            f"forward float32, batch {b}, horizon 5 s, {len(devs)} device(s)",
            f"{rate / 1e6:.3f} M/s",
            f"compile {tc:.1f} s",
        )
    for Th in (5.0, 50.0) if args.quick else (5.0, 25.0, 100.0):
        rate, tc, _ = forward(1024, Th, False, all_dev)
        row(
            f"forward float32, batch 1024, horizon {Th:g} s",
            f"{rate / 1e6:.2f} M/s",
            f"compile {tc:.1f} s",
        )


# ------------------------------------------ the hand-written peer: a Numba loop (issue 15)
def numba_peer(batch, t_final, threads, substeps=SUB):
    """The closed loop as a plain scalar Numba ``@njit(parallel=True)`` loop over the
    scenarios, float64 (benchmarks/numba_loop.py): circle, SMC-TD, the paper's |sin|
    payload and typical wheel friction (Friction.typical: the Numba loop computes friction
    whatever its values, as wmr_jax's fast plant does), ``threads`` Numba threads.
    Returns (RK4 substeps/s, best of REPEAT after a warm-up call; warm-up seconds, which
    include compiling the loop, or loading it from Numba's cache, on the first call of
    the process)."""
    import numba

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import numba_loop as NL

    nominal, ref, _ = setup(1, t_final, True)
    sc = SCENARIO()
    f64 = np.float64

    def per_scenario(x):
        return np.ascontiguousarray(np.broadcast_to(np.asarray(x, f64), (batch,) + np.shape(x)))

    pl, fr = sc.payload, sc.friction
    args_ = (
        NL.params_array(nominal),
        NL.gains_array(wmr_jax.gains()),
        *(np.asarray(a, f64) for a in (ref.t, ref.q, ref.qd, ref.qdd)),
        TD,
        substeps,
        *(per_scenario(a) for a in (pl.sin_amp, pl.sin_freq, pl.sin_px, pl.sin_py)),
        *(per_scenario(a) for a in (fr.viscous, fr.coulomb, fr.omega_c)),
    )
    numba.set_num_threads(threads)
    t0 = time.perf_counter()
    _, _, status = NL.closed_loop(*args_)
    t_warm = time.perf_counter() - t0
    if np.any(status != 0):
        raise RuntimeError(f"Numba peer: {int(np.sum(status != 0))} scenarios diverged")
    best = float("inf")
    for _ in range(REPEAT):
        t0 = time.perf_counter()
        NL.closed_loop(*args_)
        best = min(best, time.perf_counter() - t0)
    n = ref.t.shape[0] - 1
    return batch * n * substeps / best, t_warm


def numba_rows(B, T, fwd, best_dn):
    """The Numba peer in the main table, with the JAX/Numba ratios (skipped, with a row
    saying so, when numba is not installed: pip install -e ".[bench]")."""
    try:
        import numba
    except ImportError:
        row("Numba peer", "skipped", 'numba not installed (pip install -e ".[bench]")')
        return
    th = numba.config.NUMBA_NUM_THREADS
    rate, tw = numba_peer(B, T, th)
    row(
        f"Numba @njit(parallel) loop, float64, batch {B}, {th} threads",
        f"{rate / 1e6:.2f} M/s",
        f"numba {numba.__version__}; warm-up {tw:.1f} s",
    )
    for name in ("float64", "float32"):
        row(
            f"JAX {name} ({best_dn}) / Numba float64",
            f"{fwd[(name, best_dn)] / rate:.2f}x",
            "same closed loop, same process",
        )


def numba_substeps(B, T):
    """The Numba peer's per-substep rate at 1 and at 50 substeps (float64): how much of a
    control step the hand-written loop spends outside the RK4 substeps, the bar for the
    JAX sweep's best / worst ratio (skipped without numba)."""
    try:
        import numba
    except ImportError:
        row("Numba substeps sweep", "skipped", 'numba not installed (pip install -e ".[bench]")')
        return
    th = numba.config.NUMBA_NUM_THREADS
    rates = {ns: numba_peer(B, T, th, substeps=ns)[0] for ns in (1, 50)}
    for ns, rate in rates.items():
        row(
            f"Numba loop, float64, batch {B}, {ns} substeps, horizon {T:g} s",
            f"{rate / 1e6:.2f} M/s",
            f"{th} threads",
        )
    row("Numba substeps 50 / 1 per-substep rate", f"{rates[50] / rates[1]:.2f}x", "same process")


def numba_main():
    """--numba: the Numba peer's rows, 1 thread and all of Numba's threads."""
    import numba

    B = args.batch if not args.quick else min(args.batch, 1024)
    T = 25.0 if not args.quick else 10.0
    print(f"numba {numba.__version__}, {os.cpu_count()} cores; load average {os.getloadavg()}")
    print(f"{'measurement':58s} {'value':>14s}  note")
    for th in sorted({1, numba.config.NUMBA_NUM_THREADS}):
        rate, tw = numba_peer(B, T, th)
        row(
            f"Numba @njit(parallel) loop, float64, batch {B}, {th} threads",
            f"{rate / 1e6:.2f} M/s",
            f"horizon {T:g} s; warm-up {tw:.1f} s (the first compiles or loads the cache)",
        )


def mujoco_rows(B, T, fwd=None, best_dn=None):
    """The MuJoCo peer's rows and ratios (benchmarks/mujoco_peer.py: table_rows), or skipped."""
    if importlib.util.find_spec("mujoco") is None:
        return row("MuJoCo peer", "skipped", 'mujoco not installed (pip install -e ".[bench]")')
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    MP = importlib.import_module("mujoco_peer")
    MP.table_rows(row, B, T, REPEAT, fwd, best_dn, quick=args.quick)


def parts_main():
    """--parts: what the log measures in docs/performance_log.md, sections "Only the slots
    in use" and "sin and cos as polynomials"."""
    from wmr_jax.model.scenario import ALL_SLOTS
    from wmr_jax.xla import _trig

    print(f"jax {jax.__version__}; load average {os.getloadavg()}")
    for x64, name in ((False, "float32"), (True, "float64")):
        jax.config.update("jax_enable_x64", x64)
        x = jnp.asarray(np.random.default_rng(0).uniform(-10, 10, 1 << 20))
        for what, f in (
            ("jnp.tanh", jnp.tanh),
            ("jnp.sin", jnp.sin),
            ("jnp.cos", jnp.cos),
            ("jnp.arctan2", lambda v: jnp.arctan2(v, 1.5)),
            ("_trig.sincos (both)", lambda v: jnp.add(*_trig.sincos(v))),
        ):
            g = jax.jit(f)
            jax.block_until_ready(g(x))
            best = min(timed(g, x) for _ in range(5))
            row(f"{what}, {name}", f"{1e9 * best / x.size:.2f} ns", "per element, 2^20 values")
    B, T = args.batch, args.horizon or 5.0
    for x64, name in ((False, "float32"), (True, "float64")):
        for label, slots in (("all slots", ALL_SLOTS), ("the slots used (none)", None)):
            rate, tc, _ = forward(B, T, x64, jax.devices(), slots=slots)
            row(
                f"forward {name}, batch {B}, horizon {T:g} s, {label}",
                f"{rate / 1e6:.2f} M/s",
                f"compile {tc:.1f} s",
            )


def kernels_main(substeps: int, top: int = 15):
    """--kernels: XLA's CPU runtime times each kernel (benchmarks/_kernels.py)."""
    import _kernels

    nominal, ref, scb = setup(args.batch, 2.0, False)
    run = batched(nominal, ref, substeps=substeps)
    g = wmr_jax.gains()
    c = jax.jit(lambda gains, sc: run(gains, sc).metrics).lower(g, scb).compile()
    jax.block_until_ready(c(g, scb))
    _, dur, calls = _kernels.profile(lambda: c(g, scb))
    total = sum(dur.values())
    n = ref.t.shape[0] - 1
    print(f"batch {args.batch}, {substeps} substeps, {n} control steps, 1 device, float32")
    note = f"{len(dur)} kernels, {sum(calls.values())} calls ({_kernels.copies(calls)} copies)"
    row("all kernels", f"{total / 1e3:.2f} ms", note)
    for name, us in dur.most_common(top):
        row(name[:58], f"{us / 1e3:.2f} ms", f"{100 * us / total:.0f} %, {calls[name]} calls")


if __name__ == "__main__":
    if args.kernels is not None:
        kernels_main(args.kernels)
    elif args.parts:
        parts_main()
    elif args.numba:
        numba_main()
    elif args.mujoco:
        mujoco_rows(args.batch, args.horizon)
    else:
        main()
