"""Carry tuned gains to a robot: a ROS 2 parameter file (with its golden vectors in a
second YAML file) and a C99 header with the law itself and a test main
(wmr_jax/io/export_c.py), docs/your_robot.md.

Golden vectors are controller inputs and the torques the JAX controller computes for them,
stepped as ``loop.closed_loop`` steps it (the first step, the torque limit), in float64
from the float64 values of the gains and the nominal model as they are written: a float64
firmware implementation of the same law matches them to round-off (about 1e-12
relative); ``law_numpy.Law`` is the same law in plain NumPy.
"""

from __future__ import annotations

import math
import re
import types

import jax
import jax.numpy as jnp
import numpy as np

from wmr_jax import controllers as _ctrl
from wmr_jax._util import check_positive_int, check_time_step, clean_floats
from wmr_jax.controllers.base import Gains, Obs, RefSample
from wmr_jax.io import COORDINATES, export_c, export_py, load_gains_file, stored_settings
from wmr_jax.io.export_c import num as _num
from wmr_jax.model.params import RobotParams

FORMATS = ("yaml", "yaml-golden", "c", "c-test", "py")
# the ROS 2 file's names for the model: diff_drive_controller's for b and r, and the rest
# under ``nominal`` (symbol, name, unit)
ROS_MODEL = (("b", "wheel_separation", "m"), ("r", "wheel_radius", "m"))
ROS_NOMINAL = (
    ("m", "mass", "kg"),
    ("K", "first_moment_x", "kg m, K = m (d - x_G)"),
    ("K_y", "first_moment_y", "kg m, K_y = -m g_y"),
    ("I", "yaw_inertia", "kg m^2, about the tracked point P"),
    ("Iw", "wheel_inertia", "kg m^2, incl. the reflected rotor"),
    ("d", "point_offset", "m, P ahead of the axle midpoint"),
)
_NODE = re.compile(r"/\*\*|/?([A-Za-z_][A-Za-z0-9_]*/)*[A-Za-z_][A-Za-z0-9_]*")


WRAP_STEPS = {2: 1, 5: -1}  # steps whose measured heading is a full turn off (+1 / -1)
LIMIT_STEP = 3  # the step driven past the torque limit


def _inputs(nominal64: RobotParams, n: int, seed: int, td: float):
    """n measured states near the consistent circle and the n reference samples at the same
    instants (float64); at WRAP_STEPS the measured heading is a full turn off (the wrap)."""
    from wmr_jax.paths import circle

    rng = np.random.default_rng(seed)
    ref = circle().sample(nominal64, n * td, td)
    q_r, qd_r, qdd_r = (np.asarray(a)[:n] for a in (ref.q, ref.qd, ref.qdd))
    scale = np.array([0.02, 0.02, 0.05, 0.3, 0.3])
    obs = []
    for k in range(n):
        q = q_r[k] + rng.normal(size=5) * scale
        q[2] += 2.0 * math.pi * WRAP_STEPS.get(k, 0)
        obs.append((q, qd_r[k] + rng.normal(size=5) * scale))
    return obs, (q_r, qd_r, qdd_r)


def _push(obs, k: int, f: float):
    """obs with step k's position off by f * (0.2 m, 0.2 m) and wheel rates by f * 2 rad/s."""
    q, qd = (a.copy() for a in obs[k])
    q[:2] += 0.2 * f
    qd[3:] += np.array([2.0, -2.0]) * f
    return obs[:k] + [(q, qd)] + obs[k + 1 :]


def golden_vectors(
    controller_name: str,
    nominal: RobotParams,
    gains: Gains,
    td: float,
    n: int = 6,
    seed: int = 0,
    *,
    sat="hard",
    alloc="weighted",
    torque_max: float | None = None,
) -> dict:
    """Inputs and outputs of ``n`` consecutive controller steps as the closed loop runs them,
    computed in float64 by the JAX controller.

    As in ``loop.closed_loop``: init(obs_0) with the first step's measurement, then step k
    gets obs (q_k, qd_k, tau_prev = the previous step's torque after the limit, zeros
    first) and the reference sample at t_k, and its command is clipped to +-torque_max
    (None: no limit). Step 2 (and 5) measure the heading a full turn off (+2 pi, -2 pi);
    step 3 is pushed off the path until its command exceeds the limit on both sides
    (one wheel above +torque_max, the other below -torque_max).

    Returns {"controller", "td", "sat", "alloc", "torque_max", "coordinates", "init": {q,
    qd, tau_prev}, "steps": [{q, qd, tau_prev, ref_q, ref_qd, ref_qdd, tau_cmd, tau,
    state}, ...], "state_size"} (state: the controller state's leaves after the step,
    flattened, e.g. SMC-TD's previous velocity; torque_max None or a float)."""
    td = check_time_step("td", td)
    n = check_positive_int("n", n)
    tmax = math.inf if torque_max is None else float(torque_max)
    if not tmax > 0:
        raise ValueError(f"torque_max must be positive (N m), got {torque_max!r}")
    sat_name = _ctrl.saturation(sat).name
    alloc_name = _ctrl.allocation.get(alloc).name
    law = _ctrl.get(controller_name, sat=sat, alloc=alloc)
    fields = law.Gains._fields
    gv = {k: np.asarray(clean_floats(np.asarray(getattr(gains, k))), float) for k in fields}
    with jax.enable_x64(True):
        nominal64 = RobotParams(**nominal.to_dict())
        g64 = law.Gains(*(jnp.asarray(gv[k], jnp.float64) for k in fields))
        ctrl = _bound(law, nominal64, td)
        obs, refs = _inputs(nominal64, n, seed, td)
        steps = _past_limit(ctrl, g64, obs, refs, tmax)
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
        "torque_max": None if math.isinf(tmax) else tmax,
        "coordinates": list(COORDINATES),
        "init": {"q": steps[0]["q"], "qd": steps[0]["qd"], "tau_prev": [0.0, 0.0]},
        "steps": steps,
        "state_size": len(steps[0]["state"]),
    }


def _bound(law, nominal, td):
    """The controller's init(obs) and jitted step(state, obs, ref, gains) with the nominal
    model and td bound."""
    return types.SimpleNamespace(
        init=lambda obs: law.init(nominal, td, obs),
        step=jax.jit(lambda st, obs, ref, g: law.step(nominal, td, st, obs, ref, g)),
    )


def _past_limit(ctrl, g64, obs, refs, tmax: float) -> list:
    """``_steps`` with step LIMIT_STEP pushed off the path (doubling) until its command
    passes both limits (no push without a limit or with fewer steps)."""
    steps, f = _steps(ctrl, g64, obs, refs, tmax), 1.0
    while LIMIT_STEP < len(obs) and math.isfinite(tmax) and _within(steps[LIMIT_STEP], tmax):
        f *= 2.0
        if f > 1e6:
            raise ValueError(f"cannot drive a golden vector past torque_max = {tmax}")
        steps = _steps(ctrl, g64, _push(obs, LIMIT_STEP, f), refs, tmax)
    return steps


def _within(step: dict, tmax: float) -> bool:
    """Whether the step's command stays off one of the limits (+torque_max or -torque_max)."""
    return max(step["tau_cmd"]) <= tmax or min(step["tau_cmd"]) >= -tmax


def _steps(ctrl, g64, obs, refs, tmax: float) -> list:
    """The controller steps over ``obs`` (float64: call with x64 enabled), each as its
    inputs, its command, its torque after the limit and its state's leaves, flattened."""
    tau_prev = np.zeros(2)
    state = ctrl.init(Obs(jnp.asarray(obs[0][0]), jnp.asarray(obs[0][1]), jnp.zeros(2)))
    steps = []
    for k, (q, qd) in enumerate(obs):
        ref = tuple(np.asarray(r[k]) for r in refs)
        cmd, state = ctrl.step(
            state,
            Obs(jnp.asarray(q), jnp.asarray(qd), jnp.asarray(tau_prev)),
            RefSample(*(jnp.asarray(r) for r in ref)),
            g64,
        )
        cmd = np.asarray(cmd, float)
        tau = np.clip(cmd, -tmax, tmax)  # loop.closed_loop: the applied torque
        leaves = [np.ravel(np.asarray(a, float)) for a in jax.tree_util.tree_leaves(state)]
        flat = np.concatenate(leaves) if leaves else np.zeros(0)
        steps.append(
            {
                "q": q.tolist(),
                "qd": qd.tolist(),
                "tau_prev": tau_prev.tolist(),
                "ref_q": ref[0].tolist(),
                "ref_qd": ref[1].tolist(),
                "ref_qdd": ref[2].tolist(),
                "tau_cmd": cmd.tolist(),
                "tau": tau.tolist(),
                "state": flat.tolist(),
            }
        )
        tau_prev = tau
    return steps


def _content(gains: Gains, td: float, nominal: RobotParams, wheel_signs=None) -> dict:
    """``wheel_signs``: {"left", "right"} forward signs of the wheel joints, or None."""
    return {
        "gains": {k: clean_floats(np.asarray(getattr(gains, k))) for k in gains._fields},
        "td": check_time_step("td", td),
        "nominal": nominal.to_dict(),
        "wheel_signs": None if wheel_signs is None else _signs(wheel_signs),
    }


def _signs(s) -> dict:
    if not isinstance(s, dict) or any(s.get(k) not in (1, -1) for k in ("left", "right")):
        raise ValueError(f"wheel_signs must be {{left: 1 or -1, right: 1 or -1}}, got {s!r}")
    return {"left": int(s["left"]), "right": int(s["right"])}


def _sign_lines(signs) -> list:
    """The law node's wheel signs (robot file ``wheel_signs``), as doubles."""
    if signs is None:
        return ["    # wheel signs not stated: a positive joint velocity/effort is forward"]
    return [
        "    # the joints' forward signs: effort = sign * torque, wheel rate = sign * joint rate",
        f"    wheel_sign_left: {_num(float(signs['left']))}",
        f"    wheel_sign_right: {_num(float(signs['right']))}",
    ]


# ------------------------------------------------------------------------------- YAML
def _seq(a) -> str:
    return "[" + ", ".join(_num(v) for v in a) + "]"


def check_node(node: str) -> str:
    """A ROS 2 node name ('wmr_controller'), a fully qualified one ('/robot/wmr') or '/**'."""
    if not isinstance(node, str) or not _NODE.fullmatch(node):
        raise ValueError(
            f"node must be a ROS 2 node name (letters, digits, '_', not starting with a "
            f"digit; '/ns/name' or '/**' also), got {node!r}"
        )
    return node


def to_yaml(
    gains: Gains,
    td: float,
    nominal: RobotParams,
    golden: dict,
    *,
    node: str = "wmr_controller",
    wheel_signs=None,
) -> str:
    """A ROS 2 parameter file ``node: {ros__parameters: {...}}``: controller, sat, alloc,
    ``update_rate`` [Hz] = 1 / td, diff_drive_controller's ``wheel_separation`` and
    ``wheel_radius``, ``torque_max`` (absent: no limit), ``wheel_sign_left``/``_right``
    (``wheel_signs``, when stated), the gains and the other model parameters under
    ``nominal`` by name (ROS_NOMINAL). Every number is a double. ``golden``
    (``golden_vectors``) gives the settings; its vectors go to ``to_golden_yaml``."""
    c, node = _content(gains, td, nominal, wheel_signs), check_node(node)
    tmax = golden.get("torque_max")
    L = [
        f"# wmr-jax export: {golden['controller']} parameters (golden vectors: a separate file,"
        " wmr export --format yaml-golden)",
        "# coordinates: " + ", ".join(COORDINATES) + "; SI units",
        f"{node}:",
        "  ros__parameters:",
        f'    controller: "{golden["controller"]}"',
        f'    sat: "{golden["sat"]}"',
        f'    alloc: "{golden["alloc"]}"',
        f"    update_rate: {_num(1.0 / c['td'])}  # Hz, the controller runs every 1/rate s",
    ]
    L += [f"    {name}: {_num(c['nominal'][k])}  # {unit}" for k, name, unit in ROS_MODEL]
    L.append(
        "    # no torque limit"
        if tmax is None
        else f"    torque_max: {_num(tmax)}  # N m per wheel"
    )
    L += _sign_lines(c["wheel_signs"])
    L += ["    coordinates: [" + ", ".join(f'"{k}"' for k in COORDINATES) + "]", "    gains:"]
    L += [f"      {k}: {_seq(v)}" for k, v in c["gains"].items()]
    L.append("    nominal:  # the controller's model besides wheel_separation and wheel_radius")
    L += [f"      {name}: {_num(c['nominal'][k])}  # {unit}" for k, name, unit in ROS_NOMINAL]
    return "\n".join(L) + "\n"


def to_golden_yaml(golden: dict) -> str:
    """The golden vectors as a plain YAML document (not a parameter file): the settings and
    ``steps``, a list of {q, qd, tau_prev, ref_q, ref_qd, ref_qdd, tau_cmd, tau, state}."""
    tmax = golden.get("torque_max")
    L = [
        "# wmr-jax golden vectors: the law's inputs and torques, computed by the JAX controller"
        " in float64;",
        "# step 0 is a first step (init on its own measurement); tau = clip(tau_cmd, torque_max)",
        f'controller: "{golden["controller"]}"',
        f"td: {_num(golden['td'])}",
        f'sat: "{golden["sat"]}"',
        f'alloc: "{golden["alloc"]}"',
        "torque_max: " + ("null" if tmax is None else _num(tmax)),
        "coordinates: [" + ", ".join(f'"{k}"' for k in COORDINATES) + "]",
        "steps:",
    ]
    for s in golden["steps"]:
        items = [(k, v) for k, v in s.items() if len(v) or k != "state"]
        L += [("  - " if i == 0 else "    ") + f"{k}: {_seq(v)}" for i, (k, v) in enumerate(items)]
    return "\n".join(L) + "\n"


def to_c_header(
    gains: Gains, td: float, nominal: RobotParams, golden: dict, wheel_signs=None
) -> str:
    """The C99 header with the law (``export_c.to_c_header``) for these gains."""
    return export_c.to_c_header(_content(gains, td, nominal, wheel_signs), golden)


def to_c_test(golden: dict, *, header: str = "wmr_gains.h") -> str:
    """The C99 test main over ``golden`` (``export_c.to_c_test``)."""
    return export_c.to_c_test(golden, header=header)


# ----------------------------------------------------------------------- from a file
def _torque_max(meta: dict, given):
    """The torque limit: given, else the gains file's (``torque_max``, ``limits.torque_max``
    or the tuned robot's ``robot.limits.torque_max``), else None (no limit)."""
    if given is not None:
        return float(given)
    lim = meta.get("limits")
    rob = meta.get("robot")
    if not isinstance(lim, dict) and isinstance(rob, dict):  # wmr tune's robot record
        lim = rob.get("limits")
    stored = lim.get("torque_max") if isinstance(lim, dict) else meta.get("torque_max")
    return None if stored is None or not math.isfinite(float(stored)) else float(stored)


def _wheel_signs(meta: dict, given):
    """The wheel signs: given, else the gains file's tuned robot's (``robot.wheel_signs``)."""
    rob = meta.get("robot")
    return given if given is not None or not isinstance(rob, dict) else rob.get("wheel_signs")


def export_gains_file(
    gains_path,
    fmt: str,
    *,
    nominal: RobotParams | None = None,
    controller: str | None = None,
    td: float | None = None,
    sat=None,
    alloc=None,
    n: int = 6,
    seed: int = 0,
    node: str = "wmr_controller",
    torque_max: float | None = None,
    header: str = "wmr_gains.h",
    wheel_signs=None,
) -> str:
    """The text of one export of a gains file, ``fmt`` one of FORMATS: 'yaml' (the ROS 2
    parameter file, node ``node``), 'yaml-golden' (its golden vectors), 'c' (the C header
    with the law), 'c-test' (the C test main that includes ``header``), 'py' (the law in
    NumPy with its golden vectors, a script that checks itself).

    controller, td, sat and alloc default to the values stored in the file (schema 1); an
    argument that contradicts a stored value is refused; with neither, controller and td
    are required and sat/alloc default to 'hard'/'weighted'. ``nominal`` defaults to the
    model stored in the file (the one the gains were tuned with), else Drishti; torque_max
    [N m per wheel] and wheel_signs ({left, right}: 1/-1) to the file's, else none."""
    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    check_node(node)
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
        vals["controller"],
        nominal,
        g,
        vals["td"],
        n,
        seed,
        sat=vals["sat"],
        alloc=vals["alloc"],
        torque_max=_torque_max(meta, torque_max),
    )
    signs = _wheel_signs(meta, wheel_signs)
    if fmt == "yaml":
        return to_yaml(g, vals["td"], nominal, gold, node=node, wheel_signs=signs)
    if fmt == "yaml-golden":
        return to_golden_yaml(gold)
    if fmt == "c":
        return to_c_header(g, vals["td"], nominal, gold, signs)
    if fmt == "py":
        return export_py.to_python(_content(g, vals["td"], nominal), gold)
    return to_c_test(gold, header=header)
