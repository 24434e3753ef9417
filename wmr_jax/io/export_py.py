"""The Python export: one standalone file (NumPy only) with the law of ``law_numpy`` (its
source, verbatim), the gains, the nominal model, the torque limit and the golden vectors;
run as a script it replays them and exits 0 when every torque is within 1e-9 N m.

A reference for a firmware engineer to prototype or step through, independent of JAX and
of this package (``wmr export --format py``)."""

from __future__ import annotations

import inspect
import json

from wmr_jax.controllers import law_numpy

_MAIN = '''

# --------------------------------------------------------------- the exported settings
GAINS = {gains}
NOMINAL = {nominal}
SETTINGS = {settings}
GOLDEN = {golden}


def law() -> Law:
    """The exported law, initialised."""
    return Law(GAINS, NOMINAL, **SETTINGS)


def check(tol: float = 1e-9) -> float:
    """The largest torque difference [N m] of the law over the golden steps."""
    lw, worst = law(), 0.0
    for s in GOLDEN:
        tau = lw.step(s["q"], s["qd"], s["ref_q"], s["ref_qd"], s["ref_qdd"])
        worst = max(worst, float(np.max(np.abs(tau - np.asarray(s["tau"])))))
    return worst


if __name__ == "__main__":
    import sys

    err = check()
    print(f"worst error {{err:.3g}} N m over {{len(GOLDEN)}} golden steps (tolerance 1e-9)")
    sys.exit(0 if err <= 1e-9 else 1)
'''


def to_python(content: dict, golden: dict) -> str:
    """The standalone Python file for ``content`` (export._content: gains, td, nominal) and
    ``golden`` (export.golden_vectors)."""
    if golden["controller"] not in ("smctd", "tdc"):
        raise ValueError(
            f"the Python export carries the SMC-TD / TDC law; controller "
            f"{golden['controller']!r} has none (use --format yaml)"
        )
    settings = {
        "td": content["td"],
        "sat": golden["sat"],
        "alloc": golden["alloc"],
        "controller": golden["controller"],
        "torque_max": golden["torque_max"],
    }
    keys = ("q", "qd", "ref_q", "ref_qd", "ref_qdd", "tau")
    steps = [{k: s[k] for k in keys} for s in golden["steps"]]
    head = f"# wmr-jax export: the {golden['controller']} law in NumPy (python FILE: check)\n"
    return (
        head
        + inspect.getsource(law_numpy)
        + _MAIN.format(
            gains=repr(content["gains"]),
            nominal=repr(content["nominal"]),
            settings=repr(settings),
            golden=json.dumps(steps, indent=1),
        )
    )
