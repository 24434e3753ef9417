"""The check-tdc report as text lines and as a figure (matplotlib's object API)."""

from __future__ import annotations

import numpy as np


def summary_lines(rep: dict) -> list[str]:
    c27, c36, d = rep["condition_27"], rep["condition_36"], rep["delta"]

    def yes(b):
        return "holds" if b else "FAILS"

    lines = [
        f"check-tdc: {rep['controller']} ({rep['alloc']}) on {rep['path']}, payload "
        f"{rep['payload']}, {rep['scenarios']} scenario(s), td {rep['td']} s, "
        f"{rep['t_final']:g} s, nominal {rep['nominal_mass_kg']:g} kg, gamma {rep['gamma']:g}",
        f"(27) full 5x5   max ||I - M^-1 M_hat||  = {c27['full_5x5']['worst_norm']:.4f}  "
        f"(spectral radius {c27['full_5x5']['worst_spectral_radius']:.4f})  "
        f"{yes(c27['full_5x5']['holds'])}",
        f"(27) reduced    max ||I - H^-1 H_hat||  = {c27['reduced_2x2']['worst_norm']:.4f}  "
        f"(spectral radius {c27['reduced_2x2']['worst_spectral_radius']:.4f})  "
        f"{yes(c27['reduced_2x2']['holds'])}",
        f"{'':14s}" + "".join(f" {c:>9s}" for c in rep["coords"]),
        f"{'delta (32)':14s}" + "".join(f" {x:9.4g}" for x in d["per_coordinate"]),
        f"{'psi':14s}" + "".join(f" {x:9.4g}" for x in c36["psi"]),
        f"{'margin (36)':14s}" + "".join(f" {x:9.4g}" for x in c36["margin"]),
        f"(36) psi >= delta + gamma: {yes(c36['holds'])}"
        + (
            ""
            if c36["holds"]
            else "  (fails for "
            + ", ".join(
                c
                for c, ok in zip(rep["coords"], c36["holds_per_coordinate"], strict=False)
                if not ok
            )
            + ")"
        ),
    ]
    for r in rep["per_scenario"]:
        if r["status"] != "ok":
            lines.append(f"scenario {r['index']} diverged ({r['status']}) at t = {r['t_fail']:g} s")
    f = rep["failing"]
    for name, key in (
        ("failing (27)", "condition_27"),
        ("failing (36)", "condition_36"),
        ("that diverged", "diverged"),
    ):
        if f[key]:
            lines.append(f"scenarios {name}: {f[key]}")
    lines.append("all conditions hold" if rep["holds"] else "some conditions FAIL")
    return lines


def plot(rep: dict):
    """Figure: (27) over time, the TDE error per coordinate over time for the worst
    scenario, and delta against psi - gamma per coordinate. Needs ``keep_runs``."""
    from matplotlib.figure import Figure

    runs = rep["_runs"]
    fig = Figure(figsize=(16, 4.5), layout="tight")
    ax = fig.subplots(1, 3)
    for i, r in enumerate(runs):

        def lab(s, i=i):
            return s if i == 0 else None

        t = r["t"][: r["c27"]["full_norm"].shape[0]]
        ax[0].plot(
            t, r["c27"]["full_norm"], color="C0", alpha=0.6, label=lab("full ||I - M^-1 M_hat||")
        )
        ax[0].plot(
            t,
            r["c27"]["reduced_norm"],
            color="C1",
            alpha=0.6,
            label=lab("reduced ||I - H^-1 H_hat||"),
        )
    ax[0].axhline(1.0, color="k", ls="--", lw=1, label="bound (27)")
    ax[0].set_xlabel("time [s]")
    ax[0].set_ylabel("norm [-]")
    ax[0].set_title("condition (27), all scenarios")
    ax[0].legend(fontsize=8)
    need = np.asarray(rep["condition_36"]["psi"]) - rep["gamma"]
    worst = rep["delta"]["worst_scenario"]
    for j, c in enumerate(rep["coords"]):
        if worst[j] is None:
            continue
        r = runs[worst[j]]
        t = r["t"][1:-1]
        e = np.where(r["mask"], r["err"][:, j], np.nan)
        ax[1].semilogy(
            t, np.maximum(e, 1e-9), color=f"C{j}", lw=0.8, label=f"{c} (scen. {worst[j]})"
        )
        ax[1].axhline(max(need[j], 1e-9), color=f"C{j}", ls=":", lw=1)
    ax[1].set_xlabel("time [s]")
    ax[1].set_ylabel("|xi(t) - xi(t - td)| [m/s^2, rad/s^2]")
    ax[1].set_title("TDE error (32); dotted: psi - gamma")
    ax[1].legend(fontsize=8)
    x = np.arange(5)
    ax[2].bar(x - 0.2, rep["delta"]["per_coordinate"], 0.4, label="delta (worst)")
    ax[2].bar(x + 0.2, need, 0.4, label="psi - gamma")
    ax[2].set_xticks(x, rep["coords"])
    ax[2].set_yscale("log")
    ax[2].set_xlabel("coordinate [-]")
    ax[2].set_ylabel("delta, psi - gamma [m/s^2, rad/s^2]")
    ax[2].set_title("(36): need delta <= psi - gamma")
    ax[2].legend(fontsize=8)
    fig.suptitle(
        f"check-tdc: {rep['controller']} on {rep['path']}, payload {rep['payload']}, "
        f"nominal {rep['nominal_mass_kg']:g} kg — {'holds' if rep['holds'] else 'FAILS'}"
    )
    return fig
