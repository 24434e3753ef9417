"""The agreement band between the engines (docs/mujoco.md): MuJoCo's path error of a set
of gains in a scenario is expected within ``BAND_RATIO`` x the reduced model's error in
the same scenario plus the floor that MuJoCo's contact creep alone gives: MuJoCo's error
of those gains on the ideal plant (no payload, friction, delay or noise) of the nominal
robot, measured per robot and per set of gains (``mujoco_check.ideal_floor``). A scenario
outside the band is flagged; one that either engine did not finish is not compared (its
status is reported and flagged on its own)."""

from __future__ import annotations

import numpy as np

from wmr_jax.simulation.status import OK

BAND_RATIO = 1.5
BAND_RULE = (
    f"agreement band: MuJoCo's avg path error of the tuned set in each scenario <= "
    f"{BAND_RATIO:g} x the reduced model's + the floor (MuJoCo's error on the ideal plant)"
)


def band(mj: dict, red: dict, floor_mm: float) -> dict:
    """The band check of one set at one point: ``mj`` and ``red`` the per-scenario results
    of MuJoCo and the reduced model ({"avg_path_err_mm": (S,), "status": (S,)}),
    ``floor_mm`` the floor [mm]. Returns {"floor_mm", "ratio", "compared" (scenarios both
    finished), "outside" (their indices), "worst" (the largest MuJoCo error over its
    bound, None if none compared)}."""
    e_mj = np.asarray(mj["avg_path_err_mm"], float)
    e_red = np.asarray(red["avg_path_err_mm"], float)
    both = (np.asarray(mj["status"]) == OK) & (np.asarray(red["status"]) == OK)
    bound = BAND_RATIO * e_red + float(floor_mm)
    out = np.flatnonzero(both & (e_mj > bound))
    worst = float(np.max(e_mj[both] / bound[both])) if np.any(both) else None
    return {
        "floor_mm": float(floor_mm),
        "ratio": BAND_RATIO,
        "compared": int(np.sum(both)),
        "outside": out.tolist(),
        "worst": worst,
    }


def verdict(point: dict, name: str) -> list:
    """Why the MuJoCo check flags set ``name`` at one report point: any scenario that fell
    (TIPPED) or diverged, and any outside the agreement band."""
    why = []
    n_bad = point["summary"][name]["diverged"]
    if n_bad:
        reasons = ", ".join(point.get("diverged_reasons", {}).get(name, [])) or "diverged"
        why.append(f"{n_bad} scenario(s) fell or diverged in MuJoCo ({reasons})")
    b = point.get("band", {}).get(name)
    if b is not None and b["outside"]:
        why.append(
            f"{len(b['outside'])} scenario(s) outside the agreement band (worst "
            f"{b['worst']:.2f}x its bound, floor {b['floor_mm']:.3f} mm)"
        )
    return why


def tip_agreement(mj_status, red_status) -> dict:
    """Which scenarios fell over in MuJoCo (TIPPED) and which the reduced model's support
    check (``wmr_jax.simulation.support_check``) calls TIPPED: indices in both, in the
    reduced model only, in MuJoCo only."""
    from wmr_jax.simulation.status import TIPPED

    mj = np.asarray(mj_status) == TIPPED
    red = np.asarray(red_status) == TIPPED
    return {
        "both": np.flatnonzero(mj & red).tolist(),
        "reduced_only": np.flatnonzero(red & ~mj).tolist(),
        "mujoco_only": np.flatnonzero(mj & ~red).tolist(),
    }
