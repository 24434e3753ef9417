"""The figure rule (issue 37 item 6): every axes of every figure the tool writes has an x
and a y label with a unit in brackets ("time [s]", "scenarios [-]"), and a legend when it
has more than one labelled artist (lines, bars, scatters). Documented exceptions:

- a colorbar's axes: its one long-axis label, with a unit (the other axis has none);
- an axes whose x (y) axis is shared with another that carries the unit label (subplots
  with sharex/sharey label the outer axes only);
- a legend drawn on the figure (``fig.legend``) serves its axes.
"""

from __future__ import annotations

import re

UNIT = re.compile(r"\[[^\]]+\]")


def _shared_label(ax, which: str) -> bool:
    group = ax.get_shared_x_axes() if which == "x" else ax.get_shared_y_axes()
    get = "get_xlabel" if which == "x" else "get_ylabel"
    return any(o is not ax and UNIT.search(getattr(o, get)()) for o in group.get_siblings(ax))


def problems(fig, name: str = "figure") -> list:
    """What breaks the rule, one line per breach (empty: the figure passes)."""
    out = []
    has_fig_legend = bool(fig.legends) or any(bool(s.legends) for s in fig.subfigs)
    for i, ax in enumerate(fig.get_axes()):
        where = f"{name} axes {i} ({ax.get_title() or 'untitled'})"
        if not ax.get_visible() or not ax.axison:
            continue
        cbar = getattr(ax, "_colorbar", None)
        if cbar is not None:
            label = ax.get_ylabel() if cbar.orientation == "vertical" else ax.get_xlabel()
            if not UNIT.search(label):
                out.append(f"{where}: colorbar label {label!r} has no [unit]")
            continue
        for which in ("x", "y"):
            label = ax.get_xlabel() if which == "x" else ax.get_ylabel()
            if not UNIT.search(label) and not _shared_label(ax, which):
                out.append(f"{where}: {which} label {label!r} has no [unit]")
        labels = ax.get_legend_handles_labels()[1]
        if len(labels) > 1 and ax.get_legend() is None and not has_fig_legend:
            out.append(f"{where}: {len(labels)} labelled artists and no legend")
    return out
