"""What the MuJoCo check reports (tuning/studies/mujoco_check.py, docs/mujoco.md): its
flags (``FLAG_RULE``), the printed table, each scenario's error in both engines, the
worst scenario, and the two figures: both engines per scenario (``engines_figure``) and
the worst scenario's trajectories in a top view (``worst_figure``)."""

from __future__ import annotations

import math

import numpy as np

from tuning.studies import mujoco_band as _band
from tuning.studies import stress as _stress
from wmr_jax.simulation.status import OK, TIPPED

FLAG_RATIO = 3.0
FLAG_RULE = (
    "flag: the tuned set is not better than the reference in MuJoCo (factor <= 1), "
    "falls (TIPPED) or diverges in any MuJoCo scenario, leaves the agreement band in "
    f"any scenario, or the reduced model's factor exceeds MuJoCo's by more than "
    f"{FLAG_RATIO:g}x"
)


def flags(report: dict) -> list:
    """[(point name, set, why)] by ``FLAG_RULE``."""
    out = []
    red = report.get("reduced", {}).get("points")
    for i, p in enumerate(report["points"]):
        for name, imp in p.get("improvement", {}).items():
            fm = imp["factor"]
            why = []
            if fm is None or fm <= 1:
                why.append("not better than " + report["reference"] + " in MuJoCo")
            if red is not None:
                rp = red[i]
                fr = rp["improvement"][name]["factor"]
                if fr is not None and fm is not None and fm > 0 and fr / fm > FLAG_RATIO:
                    why.append(f"reduced model {fr / fm:.1f}x more optimistic")
            why += _band.verdict(p, name)
            if why:
                out.append((p["stress"]["name"], name, "; ".join(why)))
    return out


def _tip_lines(report: dict, other) -> list:
    """The tip-over agreement of set ``other``: a line per point where either engine had a
    scenario tip over, or one line saying none did."""
    rows, seen = [], False
    for p in report["points"]:
        a = p.get("support", {}).get(other, {}).get("agreement")
        seen = seen or a is not None
        if a is not None and any(a.values()):
            rows.append(
                f"  tipped ({other}) at {p['stress']['name']}: both engines {len(a['both'])}, "
                f"reduced only {len(a['reduced_only'])}, MuJoCo only {len(a['mujoco_only'])}"
            )
    return rows or ([f"  tipped ({other}): no scenario in either engine"] if seen else [])


def _f(v, nd=2):
    return "n/a" if v is None else f"{v:.{nd}f}"


def table(report: dict, names=None) -> str:
    """Per stress point: each set's mean avg path error [mm] in the reduced model and in
    MuJoCo, the factor of the first non-reference set over the reference in each, its TV
    ratio in MuJoCo, MuJoCo's divergences and the flag."""
    names = names or list(report["points"][0]["summary"])
    ref = report["reference"]
    other = next((n for n in names if n != ref), None)
    red = report.get("reduced", {}).get("points")
    flagged = {(a, b) for a, b, _ in report.get("flags", [])}
    head = f"{'stress':26s}" + "".join(f"{'red ' + n:>12s}" for n in names) + f"{'red x':>8s}"
    head += "".join(f"{'mj ' + n:>12s}" for n in names) + f"{'mj x':>8s}{'mj TV':>7s}{'div':>5s}"
    head += f"{'band':>6s}"
    lines = [head]
    for i, p in enumerate(report["points"]):
        nm = p["stress"]["name"]
        cells = f"{nm:26s}"
        for src in (red[i] if red else None, p):
            for n in names:
                v = None if src is None else src["summary"][n]["avg_path_err_mm"]["mean"]
                cells += f"{_f(v, 3):>12s}"
            f = None if src is None or other is None else src["improvement"][other]["factor"]
            cells += f"{_f(f, 1):>8s}"
        tv = p.get("tv_ratio", {}).get(other)
        div = "/".join(str(p["summary"][n]["diverged"]) for n in names)
        b = p.get("band", {}).get(other)
        cells += f"{_f(tv, 2):>7s}{div:>5s}{'-' if b is None else len(b['outside']):>6}"
        cells += "  FLAG" if (nm, other) in flagged else ""
        lines.append(cells)
    lines.append(FLAG_RULE)
    if report.get("floor_mm"):
        floors = ", ".join(f"{n} {v:.3f} mm" for n, v in report["floor_mm"].items())
        lines.append(_band.BAND_RULE + f"; floor {floors}; band: scenarios outside")
    for nm, n, why in report.get("flags", []):
        lines.append(f"  {nm}: {n}: {why}")
    lines += _tip_lines(report, other) + _stress.status_lines(report)
    s = f"MuJoCo {report['mujoco_version']}: {report['n_scenarios']} scenarios x "
    s += f"{len(report['points'])} points x {len(names)} sets in {report['seconds']:.1f} s"
    if "reduced_seconds" in report:
        s += f"; reduced model {report['reduced_seconds']:.1f} s"
    lines.append(s)
    return "\n".join(lines)


# ------------------------------------------------------------------ per scenario, figures
def per_scenario(runs: dict, red: dict) -> dict:
    """Each set's every scenario at one point: {set: {"mujoco_mm", "mujoco_status",
    "reduced_mm", "reduced_status"}} (avg path error [mm]; a failed scenario's error is
    the one up to its failure)."""

    def lists(r):
        e = np.asarray(r["avg_path_err_mm"], float)
        return [float(v) for v in e], [int(v) for v in np.asarray(r["status"])]

    out = {}
    for n in runs:
        (em, sm), (er, sr) = lists(runs[n]), lists(red[n])
        out[n] = {"mujoco_mm": em, "mujoco_status": sm, "reduced_mm": er, "reduced_status": sr}
    return out


def _rank(sm: int, em: float, bound: float) -> tuple:
    """How far a scenario is from agreement: a fall in MuJoCo first, then a divergence,
    then MuJoCo's error over its band bound."""
    level = 2 if sm == TIPPED else (1 if sm != OK else 0)
    ratio = em / bound if bound > 0 else math.inf
    return (level, -math.inf if not math.isfinite(em) else ratio)


def worst(report: dict, name: str) -> dict | None:
    """The scenario of set ``name`` (at any point) furthest from the engines' agreement
    (``_rank``: fell in MuJoCo, else diverged, else the largest MuJoCo error over the
    band's bound ``BAND_RATIO`` x the reduced model's + the floor), or None when the
    report has no per-scenario errors."""
    floor = float(report.get("floor_mm", {}).get(name, 0.0))
    best = None
    for j, p in enumerate(report["points"]):
        sc = p.get("scenarios", {}).get(name)
        for i in range(len(sc["mujoco_mm"]) if sc else 0):
            bound = _band.BAND_RATIO * sc["reduced_mm"][i] + floor
            key = _rank(sc["mujoco_status"][i], sc["mujoco_mm"][i], bound)
            if best is None or key > best[0]:
                best = (key, j, i, bound)
    if best is None:
        return None
    _, j, i, bound = best
    p, sc = report["points"][j], report["points"][j]["scenarios"][name]
    return {
        "set": name,
        "point": p["stress"]["name"],
        "stress": p["stress"],
        "scenario": i,
        "mujoco_mm": sc["mujoco_mm"][i],
        "mujoco_status": sc["mujoco_status"][i],
        "reduced_mm": sc["reduced_mm"][i],
        "reduced_status": sc["reduced_status"][i],
        "bound_mm": bound,
        "rule": "fell in MuJoCo, else diverged, else the largest MuJoCo error over its band",
    }


def _fig(**kw):
    from matplotlib.figure import Figure

    return Figure(layout="tight", **kw)


# (label, marker, colour, filled) of a scenario by its statuses in (MuJoCo, reduced model)
_KINDS = (
    ("both finished", "o", "C0", True),
    ("fell in MuJoCo (TIPPED)", "v", "C3", True),
    ("diverged in MuJoCo", "X", "C3", True),
    ("tipped/diverged in the reduced model only", "s", "C1", False),
)


def _kind(sm: int, sr: int) -> int:
    if sm == TIPPED:
        return 1
    if sm != OK:
        return 2
    return 3 if sr != OK else 0


def _log_axes(ax) -> None:
    """Log axes labelled at 1, 2, 5 x 10^k as plain numbers (no crowded minor labels)."""
    from matplotlib import ticker

    ax.set(xscale="log", yscale="log")
    for a in (ax.xaxis, ax.yaxis):
        a.set_major_locator(ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
        a.set_major_formatter(ticker.FuncFormatter(lambda v, _: f"{v:g}"))
        a.set_minor_formatter(ticker.NullFormatter())


def engines_figure(report: dict):
    """Both engines per scenario: for each set, MuJoCo's avg path error against the
    reduced model's in every scenario at every point (log axes), the statuses marked, the
    line of equal errors and, for a set with a floor, the agreement band's bound."""
    names = list(report["points"][0].get("scenarios", {}))
    fig = _fig(figsize=(5.2 * max(len(names), 1), 4.6))
    axes = np.atleast_1d(fig.subplots(1, max(len(names), 1)))
    for ax, name in zip(axes, names, strict=False):
        sc = [p["scenarios"][name] for p in report["points"]]
        em = np.concatenate([s["mujoco_mm"] for s in sc])
        er = np.concatenate([s["reduced_mm"] for s in sc])
        kind = np.array([_kind(a, b) for s in sc for a, b in
                         zip(s["mujoco_status"], s["reduced_status"], strict=True)])  # fmt: skip
        pos = np.r_[em, er][np.isfinite(np.r_[em, er]) & (np.r_[em, er] > 0)]
        lo = 0.5 * float(np.min(pos)) if pos.size else 1e-3
        for k, (lab, mk, col, filled) in enumerate(_KINDS):
            sel = kind == k
            if np.any(sel):
                ax.scatter(np.maximum(er[sel], lo), np.maximum(em[sel], lo), marker=mk, s=22,
                           c=col if filled else "none", edgecolors=col,
                           label=f"{lab} ({int(np.sum(sel))})")  # fmt: skip
        hi = max(2.0 * float(np.max(pos, initial=lo)), lo * 10)
        x = np.geomspace(lo, hi, 50)
        ax.plot(x, x, "k:", lw=1, label="equal errors")
        floor = report.get("floor_mm", {}).get(name)
        if floor is not None:
            ax.plot(x, _band.BAND_RATIO * x + floor, "C2--", lw=1.2,
                    label=f"band: {_band.BAND_RATIO:g} x reduced + {floor:.3f} mm")  # fmt: skip
        _log_axes(ax)
        ax.set(title=f"{name}: {len(sc)} points x "
               f"{report['n_scenarios']} scenarios", xlabel="reduced model: avg path error [mm]",
               ylabel="MuJoCo: avg path error [mm]")  # fmt: skip
        ax.legend(fontsize=7)
    return fig


def _paths(ax, traj: dict) -> None:
    """The reference and both engines' paths of P on ``ax`` (an X where a run failed)."""
    ref = np.asarray(traj["reference"])
    ax.plot(ref[:, 0], ref[:, 1], "k--", lw=1.2, label="reference")
    for key, col, lab in (("reduced", "C0", "reduced model"), ("mujoco", "C1", "MuJoCo")):
        xy, status = np.asarray(traj[key]), traj[key + "_status"]
        ax.plot(xy[:, 0], xy[:, 1], color=col, lw=1.2, label=f"{lab} ({status})")
        ax.plot(xy[-1, 0], xy[-1, 1], "X" if status != "ok" else "o", color=col, ms=7)
    ax.set(xlabel="x [m]", ylabel="y [m]", aspect="equal")


def worst_figure(report: dict, traj: dict):
    """The worst scenario (``worst``) in a top view: the reference, the reduced model's
    and MuJoCo's paths of the tracked point (left; middle: zoomed where MuJoCo's error is
    largest), and the path error in each engine over time (right). ``traj``:
    ``mujoco_check.worst_runs``'s record."""
    w = report["worst"]
    fig = _fig(figsize=(15, 4.8))
    ax, ax_z, ax_e = fig.subplots(1, 3)
    t, ref = np.asarray(traj["t"]), np.asarray(traj["reference"])
    err = {}
    for key, col, lab in (("reduced", "C0", "reduced model"), ("mujoco", "C1", "MuJoCo")):
        xy = np.asarray(traj[key])
        m = min(len(xy), len(ref))
        err[key] = 1e3 * np.hypot(*(xy[:m] - ref[:m]).T)
        ax_e.plot(t[:m], err[key], color=col, lw=1, label=lab)
    _paths(ax, traj)
    _paths(ax_z, traj)
    e = np.where(t[: err["mujoco"].size] >= float(traj.get("t0", 0.0)), err["mujoco"], -1.0)
    k = int(np.argmax(e)) if e.size else 0  # inside the metrics' window
    half = max(4e-3 * float(e[k]) if e.size else 0.0, 0.01)  # m: 4x the error, >= 1 cm
    ax_z.set(xlim=(ref[k, 0] - half, ref[k, 0] + half), ylim=(ref[k, 1] - half, ref[k, 1] + half))
    ax_z.locator_params(nbins=4)
    ax_z.set_title(f"zoomed at MuJoCo's largest error (t = {t[k]:.1f} s)", fontsize=9)
    ax.set_title(f"worst scenario: #{w['scenario']} at {w['point']}, {w['set']} gains",
                 fontsize=9)  # fmt: skip
    ax.legend(fontsize=8)
    ax_e.set(xlabel="t [s]", ylabel="path error of P [mm]")
    ax_e.set_title(f"avg: MuJoCo {w['mujoco_mm']:.3f} mm, reduced {w['reduced_mm']:.3f} mm "
                   f"(band bound {w['bound_mm']:.3f} mm)", fontsize=9)  # fmt: skip
    ax_e.legend(fontsize=8)
    return fig


def write_figures(out_dir: str, report: dict, traj: dict | None, fmt: str = "png") -> list:
    """``mujoco_engines.FMT`` (``engines_figure``) and, with the worst scenario's runs,
    ``mujoco_worst.FMT`` (``worst_figure``) in ``out_dir``; returns the names written
    (none when the report has no per-scenario errors: a check without the reduced model)."""
    import os

    from tuning.store.files import save_figure

    if "scenarios" not in report["points"][0]:
        return []
    names = [f"mujoco_engines.{fmt}"]
    save_figure(engines_figure(report), os.path.join(out_dir, names[0]), dpi=110)
    if traj is not None and report.get("worst") is not None:
        names.append(f"mujoco_worst.{fmt}")
        save_figure(worst_figure(report, traj), os.path.join(out_dir, names[1]), dpi=110)
    return names


# ------------------------------------------------------------------ the verdict of a tune
def record(report: dict, name: str = "tuned") -> dict:
    """What a tune's report.json keeps of the MuJoCo check of set ``name`` against the
    reference (``wmr tune --check mujoco``): per point each set's statuses, MuJoCo's and
    the reduced model's factor and the band; the falls and divergences of every set over
    the grid, the scenarios outside the band, the flags, the worst scenario and the
    verdict ("pass" or "flagged")."""
    red = report.get("reduced", {}).get("points")
    sets = list(report["points"][0]["summary"])
    falls, diverged, outside, points = dict.fromkeys(sets, 0), dict.fromkeys(sets, 0), [], []
    for i, p in enumerate(report["points"]):
        nm = p["stress"]["name"]
        for s in sets:
            st = p["status_fractions"][s]
            falls[s] += st["tipped"]["count"]
            diverged[s] += st["diverged"]["count"]
        b = p.get("band", {}).get(name)
        outside += [[nm, int(k)] for k in (b["outside"] if b else [])]
        fr = None if red is None else red[i].get("improvement", {}).get(name, {}).get("factor")
        points.append({
            "name": nm,
            "status_counts": p["status_counts"],
            "mujoco_factor": p.get("improvement", {}).get(name, {}).get("factor"),
            "reduced_factor": fr,
            "mean_mm": {s: p["summary"][s]["avg_path_err_mm"]["mean"] for s in sets},
            "band": b,
        })  # fmt: skip
    flags = [list(f) for f in report.get("flags", []) if f[1] == name]
    return {
        "set": name,
        "reference": report["reference"],
        "mujoco_version": report["mujoco_version"],
        "n_scenarios": report["n_scenarios"],
        "seconds": report["seconds"],
        "points": points,
        "falls": falls,
        "diverged": diverged,
        "floor_mm": report.get("floor_mm", {}).get(name),
        "outside_band": outside,
        "band_rule": report["band_rule"],
        "flag_rule": report["flag_rule"],
        "flags": flags,
        "worst": report.get("worst"),
        "verdict": "flagged" if flags else "pass",
    }


def report_flags(rec: dict) -> list:
    """The lines a tune's report adds to its ``flags``: a fall or divergence of the
    checked set in MuJoCo, and scenarios outside the agreement band."""
    n, s = rec["n_scenarios"] * len(rec["points"]), rec["set"]
    out = []
    if rec["falls"][s] or rec["diverged"][s]:
        out.append(f"MuJoCo: the {s} gains fell in {rec['falls'][s]} and diverged in "
                   f"{rec['diverged'][s]} of {n} runs (scenarios x stress points)")  # fmt: skip
    if rec["outside_band"]:
        out.append(f"MuJoCo: {len(rec['outside_band'])} of {n} runs of the {s} gains outside "
                   "the agreement band")  # fmt: skip
    return out


def verdict_lines(rec: dict) -> list:
    """The printed verdict of ``record``: factors in both engines over the grid, falls,
    divergences, the band, then each flag."""
    s, ref = rec["set"], rec["reference"]

    def span(key):
        v = [p[key] for p in rec["points"] if p[key] is not None]
        return "n/a" if not v else f"{min(v):.1f}-{max(v):.1f}x"

    n = len(rec["points"])
    lines = [
        f"MuJoCo check ({rec['n_scenarios']} scenarios x {n} stress points, "
        f"{rec['seconds']:.0f} s): {s} vs {ref}: MuJoCo {span('mujoco_factor')}, reduced "
        f"model {span('reduced_factor')} better",
        "  falls (TIPPED): " + ", ".join(f"{k} {v}" for k, v in rec["falls"].items())
        + "; diverged: " + ", ".join(f"{k} {v}" for k, v in rec["diverged"].items()),
        f"  agreement band (floor {_f(rec['floor_mm'], 3)} mm): "
        f"{len(rec['outside_band'])} runs outside",
        f"  verdict: {rec['verdict']}",
    ]  # fmt: skip
    lines += [f"  FLAG {nm}: {why}" for nm, _, why in rec["flags"]]
    return lines
