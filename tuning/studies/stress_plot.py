"""The stress report's figure (``stress.png``): where the tuned gains stop being better.

Top left, the improvement factor of the compared gains over the reference (``x better``:
the reference's mean avg path error / theirs, on the scenarios both finished) as a heat
map over the grid's actuator points (input delay x torque lag, the nominal model and the
gains unscaled); top right, the same factor at every point of the grid. A point is
flagged where the compared gains are no better (factor below 1) or diverge in some
scenario. Bottom, each set's mean avg path error and torque total variation per point.
"""

from __future__ import annotations

import math

import numpy as np


def _factor(p: dict, name: str) -> float:
    f = p.get("improvement", {}).get(name, {}).get("factor")
    return math.nan if f is None else float(f)


def _flag(p: dict, name: str) -> str:
    div = p["summary"][name]["diverged"]
    f = _factor(p, name)
    out = []
    if math.isfinite(f) and f < 1.0:
        out.append("worse")
    if div:
        out.append(f"{div} div")
    return ", ".join(out)


def actuator_grid(report: dict, name: str):
    """(delays [s], lags [s], factor (lags x delays), flags) of the points that change only
    the actuator (nominal_scale 1, gains_scale 1); NaN where the grid has no point."""
    pts = [
        p
        for p in report["points"]
        if p["stress"]["nominal_scale"] == 1.0 and p["stress"]["gains_scale"] == 1.0
    ]
    delays = sorted({p["stress"]["delay"] for p in pts})
    lags = sorted({p["stress"]["tau_lag"] for p in pts})
    fac = np.full((len(lags), len(delays)), np.nan)
    flags = np.full(fac.shape, "", dtype=object)
    for p in pts:
        i, j = lags.index(p["stress"]["tau_lag"]), delays.index(p["stress"]["delay"])
        fac[i, j], flags[i, j] = _factor(p, name), _flag(p, name)
    return delays, lags, fac, flags


def _heat(ax, fig, report: dict, name: str) -> None:
    delays, lags, fac, flags = actuator_grid(report, name)
    span = np.nanmax(np.abs(np.log2(fac))) if np.isfinite(fac).any() else 1.0
    span = max(float(span), 0.5)
    im = ax.imshow(np.log2(fac), origin="lower", cmap="RdYlGn", vmin=-span, vmax=span)
    for i in range(len(lags)):
        for j in range(len(delays)):
            f = fac[i, j]
            text = "not in grid" if not math.isfinite(f) else f"{f:.2g}x"
            if flags[i, j]:
                text += f"\n{flags[i, j]}"
            ax.text(
                j,
                i,
                text,
                ha="center",
                va="center",
                fontsize=8,
                color="red" if flags[i, j] else "black",
            )
    ax.set_xticks(range(len(delays)), [f"{1e3 * d:g}" for d in delays])
    ax.set_yticks(range(len(lags)), [f"{1e3 * v:g}" for v in lags])
    ax.set(
        xlabel="input delay [ms]",
        ylabel="torque lag [ms]",
        title=f"{name} vs {report['reference']}: x better (log colour scale)",
    )
    bar = fig.colorbar(im, ax=ax)
    ticks = np.arange(-math.floor(span), math.floor(span) + 1)
    bar.set_ticks(ticks, labels=[f"{2.0**t:g}x" for t in ticks])
    bar.set_label("improvement factor [x better] (1x: no better)")


def _factors(ax, report: dict, name: str) -> None:
    labels = [p["stress"]["name"] for p in report["points"]]
    f = np.array([_factor(p, name) for p in report["points"]])
    y = np.arange(len(labels))
    flags = [_flag(p, name) for p in report["points"]]
    colors = ["tab:red" if fl else "tab:green" for fl in flags]
    ax.barh(y, np.nan_to_num(f), color=colors, label=f"{name} vs {report['reference']}")
    ax.axvline(1.0, color="k", ls="--", lw=1, label="no better (1x)")
    for yi, fi, fl in zip(y, f, flags, strict=True):
        if fl:
            ax.annotate(
                fl,
                (0 if not math.isfinite(fi) else fi, yi),
                color="red",
                fontsize=8,
                xytext=(3, 0),
                textcoords="offset points",
                va="center",
            )
    ax.set_yticks(y, labels)
    ax.invert_yaxis()
    ax.set(xlabel="improvement factor [x better]", ylabel="stress point [-]")
    ax.set_title("every stress point")
    ax.legend(fontsize=8, loc="best", framealpha=0.9)


def _absolute(axs, report: dict, names) -> None:
    labels = [p["stress"]["name"] for p in report["points"]]
    x = np.arange(len(labels))
    w = 0.8 / max(len(names), 1)
    for j, n in enumerate(names):
        for ax, key in zip(axs, ("avg_path_err_mm", "torque_tv"), strict=True):
            v = [p["summary"][n][key]["mean"] for p in report["points"]]
            v = np.array([np.nan if a is None else a for a in v], float)
            ax.bar(x + (j - (len(names) - 1) / 2) * w, v, w, label=n)
    axs[0].set(ylabel="mean avg path error [mm]", yscale="log")
    axs[1].set(ylabel="mean torque TV [N m]", yscale="log")
    for ax in axs:
        ax.set_xticks(x, labels, rotation=30, ha="right", fontsize=8)
        ax.set_xlabel("stress point [-]")
        ax.grid(True, which="both", axis="y", alpha=0.3)
        ax.legend(fontsize=8)


def plot(report: dict, names=None):
    """The stress figure of a report of ``stress.run`` (see the module docstring). The
    compared set is the first one that is not the reference; ``names``: the sets in the
    bottom panels (default: all). Returns a Figure."""
    from matplotlib.figure import Figure

    names = names or list(report["points"][0]["summary"])
    other = [n for n in names if n != report["reference"]]
    fig = Figure(figsize=(14, 10), layout="constrained")
    top, bottom = fig.subfigures(2, 1, height_ratios=(1.1, 1.0))
    if other and "improvement" in report["points"][0]:
        a, b = top.subplots(1, 2)
        _heat(a, top, report, other[0])
        _factors(b, report, other[0])
    _absolute(bottom.subplots(1, 2), report, names)
    fig.suptitle(f"stress report: {report['n_scenarios']} scenarios, hard saturation")
    return fig
