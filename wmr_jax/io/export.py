"""Carry tuned gains to a robot: a ROS 2 style YAML parameter file and a C header, each
with the gains, t_d, the nominal model and golden vectors (controller inputs and the
torques the JAX controller computes for them), so an embedded implementation can be
checked against the simulator (docs/your_robot.md; an example C check is
examples/smctd_check.c).

Golden vectors are computed in float64 from the float64 values of the gains and the
nominal model as they are written, so a float64 firmware implementation of the same law
should match them to round-off (about 1e-12 relative).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from wmr_jax import controllers as _ctrl
from wmr_jax._util import check_positive_int, check_time_step, clean_floats
from wmr_jax.controllers.base import Gains, Obs, RefSample
from wmr_jax.io import COORDINATES, load_gains_file, stored_settings
from wmr_jax.model.params import RobotParams

_NOMINAL_KEYS = ("m", "K", "I", "Iw", "d", "b", "r", "K_y")


def _inputs(nominal64: RobotParams, n: int, seed: int, td: float):
    """n + 1 measured states near the consistent circle and n reference samples (float64)."""
    from .paths import circle

    rng = np.random.default_rng(seed)
    ref = circle().sample(nominal64, (n + 1) * td, td)
    q_r, qd_r, qdd_r = (np.asarray(a) for a in (ref.q, ref.qd, ref.qdd))
    obs = []
    for k in range(n + 1):
        q = q_r[k] + rng.normal(size=5) * np.array([0.02, 0.02, 0.05, 0.3, 0.3])
        qd = qd_r[k] + rng.normal(size=5) * np.array([0.02, 0.02, 0.05, 0.3, 0.3])
        obs.append((q, qd))
    return obs, (q_r[1 : n + 1], qd_r[1 : n + 1], qdd_r[1 : n + 1])


def golden_vectors(
    controller_name: str,
    nominal: RobotParams,
    gains: Gains,
    td: float,
    n: int = 4,
    seed: int = 0,
    *,
    sat="hard",
    alloc="weighted",
) -> dict:
    """Inputs and outputs of ``n`` consecutive controller steps, computed in float64.

    Returns {"controller", "td", "sat", "alloc", "coordinates", "init": {q, qd, tau_prev},
    "steps": [{q, qd, tau_prev, ref_q, ref_qd, ref_qdd, tau, state}, ...], "state_size"}:
    ``init`` is passed to init(obs0); step k gets obs (q, qd, tau_prev = the previous step's
    tau, zeros first) and the reference sample, and returns tau (N m) and the controller
    state (its leaves flattened, e.g. SMC-TD's previous velocity)."""
    td = check_time_step("td", td)
    n = check_positive_int("n", n)
    sat_name = _ctrl.saturation(sat).name
    alloc_name = _ctrl.allocation.get(alloc).name
    nom = {k: v for k, v in nominal.to_dict().items()}
    gv = {k: np.asarray(clean_floats(np.asarray(getattr(gains, k))), float) for k in Gains._fields}
    with jax.enable_x64(True):
        nominal64 = RobotParams(**nom)
        g64 = Gains(*(jnp.asarray(gv[k], jnp.float64) for k in Gains._fields))
        ctrl = _ctrl.make(controller_name, nominal64, td, sat=sat, alloc=alloc)
        obs, refs = _inputs(nominal64, n, seed, td)
        steps = _steps(ctrl, g64, obs, refs, n)
    for s in steps:
        if not all(math.isfinite(v) for key in s for v in s[key]):
            raise ValueError(
                f"golden vectors of {controller_name!r} are not finite; check the "
                "gains and the nominal model"
            )
    return {
        "controller": controller_name,
        "td": td,
        "sat": sat_name,
        "alloc": alloc_name,
        "coordinates": list(COORDINATES),
        "init": {"q": obs[0][0].tolist(), "qd": obs[0][1].tolist(), "tau_prev": [0.0, 0.0]},
        "steps": steps,
        "state_size": len(steps[0]["state"]),
    }


def _steps(ctrl, g64, obs, refs, n: int) -> list:
    """The ``n`` controller steps from ``obs[0]`` (float64: call with x64 enabled), each as
    its inputs, its torque and its state's leaves, flattened."""
    rq, rqd, rqdd = refs
    tau_prev = np.zeros(2)
    state = ctrl.init(Obs(jnp.asarray(obs[0][0]), jnp.asarray(obs[0][1]), jnp.zeros(2)))
    step = jax.jit(ctrl.step)
    steps = []
    for k in range(n):
        q, qd = obs[k + 1]
        tau, state = step(
            state,
            Obs(jnp.asarray(q), jnp.asarray(qd), jnp.asarray(tau_prev)),
            RefSample(jnp.asarray(rq[k]), jnp.asarray(rqd[k]), jnp.asarray(rqdd[k])),
            g64,
        )
        leaves = [np.ravel(np.asarray(a, float)) for a in jax.tree_util.tree_leaves(state)]
        flat = np.concatenate(leaves) if leaves else np.zeros(0)
        steps.append(
            {
                "q": q.tolist(),
                "qd": qd.tolist(),
                "tau_prev": tau_prev.tolist(),
                "ref_q": rq[k].tolist(),
                "ref_qd": rqd[k].tolist(),
                "ref_qdd": rqdd[k].tolist(),
                "tau": np.asarray(tau, float).tolist(),
                "state": flat.tolist(),
            }
        )
        tau_prev = np.asarray(tau, float)
    return steps


def _content(gains: Gains, td: float, nominal: RobotParams, golden: dict) -> dict:
    return {
        "gains": {k: clean_floats(np.asarray(getattr(gains, k))) for k in Gains._fields},
        "td": check_time_step("td", td),
        "nominal": nominal.to_dict(),
        "golden": golden,
    }


# ------------------------------------------------------------------------------- YAML
def _num(v: float) -> str:
    """A float as YAML 1.1/1.2 both read as a double (always a '.' in the mantissa)."""
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"cannot export a non-finite value ({v})")
    s = repr(v)
    mant, _, exp = s.partition("e")
    if "." not in mant:
        mant += ".0"
    return mant + ("e" + exp if exp else "")


def _seq(a) -> str:
    return "[" + ", ".join(_num(v) for v in a) + "]"


def to_yaml(
    gains: Gains, td: float, nominal: RobotParams, golden: dict, *, node: str = "wmr_controller"
) -> str:
    """A ROS 2 parameter file (``node: ros__parameters: ...``); nested maps become dotted
    parameter names (gains.lam, golden.step_0.tau, ...); every number is a double."""
    c = _content(gains, td, nominal, golden)
    L = [
        f"# wmr-jax export: {golden['controller']} gains, td, nominal model, golden vectors",
        "# coordinates: " + ", ".join(COORDINATES),
        f"{node}:",
        "  ros__parameters:",
        f'    controller: "{golden["controller"]}"',
        f"    td: {_num(c['td'])}",
        f'    sat: "{golden["sat"]}"',
        f'    alloc: "{golden["alloc"]}"',
        "    coordinates: [" + ", ".join(f'"{k}"' for k in COORDINATES) + "]",
        "    gains:",
    ]
    L += [f"      {k}: {_seq(v)}" for k, v in c["gains"].items()]
    L += ["    nominal:"] + [f"      {k}: {_num(v)}" for k, v in c["nominal"].items()]
    L += [
        "    golden:",
        f"      n: {len(golden['steps'])}",
        f"      state_size: {golden['state_size']}",
    ]
    L += [f"      init_{k}: {_seq(v)}" for k, v in golden["init"].items()]
    for i, s in enumerate(golden["steps"]):
        L.append(f"      step_{i}:")
        L += [f"        {k}: {_seq(v)}" for k, v in s.items() if len(v) or k != "state"]
    return "\n".join(L) + "\n"


# ---------------------------------------------------------------------------- C header
def _c(v) -> str:
    s = _num(v)
    return s


def _carr(name: str, rows) -> str:
    rows = [list(r) for r in rows]
    if len(rows) == 1:
        return f"static const double {name}[{len(rows[0])}] = {{{', '.join(map(_c, rows[0]))}}};"
    body = ",\n    ".join("{" + ", ".join(map(_c, r)) + "}" for r in rows)
    return f"static const double {name}[{len(rows)}][{len(rows[0])}] = {{\n    {body}}};"


def to_c_header(
    gains: Gains, td: float, nominal: RobotParams, golden: dict, *, prefix: str = "WMR"
) -> str:
    """A C header of static const arrays (C99), with an include guard: gains, td, nominal
    model and golden vectors (``PREFIX_GOLDEN_Q[n][5]``, ``..._TAU[n][2]``, ...)."""
    if not prefix.isidentifier() or not prefix.isupper():
        raise ValueError(f"prefix must be an upper-case C identifier, got {prefix!r}")
    c = _content(gains, td, nominal, golden)
    P, steps = prefix, golden["steps"]
    L = [
        f"/* wmr-jax export: {golden['controller']} gains, td, nominal model, golden vectors.",
        "   Coordinates: " + ", ".join(COORDINATES) + "; SI units. */",
        f"#ifndef {P}_GAINS_H",
        f"#define {P}_GAINS_H",
        "",
        f"#define {P}_N_COORD 5",
        f"#define {P}_N_GOLDEN {len(steps)}",
        f"#define {P}_STATE_SIZE {golden['state_size']}",
        f'static const char {P}_CONTROLLER[] = "{golden["controller"]}";',
        f'static const char {P}_SAT[] = "{golden["sat"]}";',
        f'static const char {P}_ALLOC[] = "{golden["alloc"]}";',
        f"static const double {P}_TD = {_c(c['td'])};",
    ]
    L += [_carr(f"{P}_{k.upper()}", [v]) for k, v in c["gains"].items()]
    L += [
        f"static const double {P}_NOMINAL_{k.upper()} = {_c(v)};" for k, v in c["nominal"].items()
    ]
    L += [_carr(f"{P}_GOLDEN_INIT_{k.upper()}", [v]) for k, v in golden["init"].items()]
    for k in ("q", "qd", "tau_prev", "ref_q", "ref_qd", "ref_qdd", "tau"):
        L.append(_carr(f"{P}_GOLDEN_{k.upper()}", [s[k] for s in steps]))
    if golden["state_size"]:
        L.append(_carr(f"{P}_GOLDEN_STATE", [s["state"] for s in steps]))
    L += ["", f"#endif /* {P}_GAINS_H */"]
    return "\n".join(L) + "\n"


# ----------------------------------------------------------------------- from a file
def export_gains_file(
    gains_path,
    fmt: str,
    *,
    nominal: RobotParams | None = None,
    controller: str | None = None,
    td: float | None = None,
    sat=None,
    alloc=None,
    n: int = 4,
    seed: int = 0,
) -> str:
    """The YAML (``fmt='yaml'``) or C header (``fmt='c'``) text for a gains file.

    controller, td, sat and alloc default to the values stored in the file (schema 1); an
    argument that contradicts a stored value is refused; with neither, controller and td
    are required and sat/alloc default to 'hard'/'weighted'. ``nominal`` defaults to the
    model stored in the file (the one the gains were tuned with), else Drishti."""
    if fmt not in ("yaml", "c"):
        raise ValueError(f"format must be 'yaml' or 'c', got {fmt!r}")
    g, meta = load_gains_file(gains_path)
    vals = stored_settings(meta, {"controller": controller, "td": td, "sat": sat, "alloc": alloc})
    vals["sat"] = vals["sat"] or "hard"
    vals["alloc"] = vals["alloc"] or "weighted"
    for key in ("controller", "td"):
        if vals[key] is None:
            raise ValueError(f"gains file {str(gains_path)!r} does not store {key}; give it")
    if nominal is None and isinstance(meta.get("nominal"), dict):
        nominal = RobotParams.from_dict(meta["nominal"], where=f"{str(gains_path)!r} nominal")
    nominal = RobotParams.drishti() if nominal is None else nominal
    gold = golden_vectors(
        vals["controller"], nominal, g, vals["td"], n, seed, sat=vals["sat"], alloc=vals["alloc"]
    )
    out = to_yaml if fmt == "yaml" else to_c_header
    return out(g, vals["td"], nominal, gold)
