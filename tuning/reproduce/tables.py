"""The check of the paper's claim, the average-error ratios, and ``tables.md``: Tables I/II
in the paper's layout with the paper's numbers beside ours, the switching gains, the
ablation and the check."""

from __future__ import annotations

import numpy as np

from .config import (
    ABLATIONS,
    CHECK_KEYS,
    CONTROLLERS,
    PAPER_TABLE1,
    PAPER_TABLE2,
    PATHS,
    SMC_VARIANTS,
    STUDIES,
    TUNED,
    Config,
)


# -------------------------------------------------------------------------------- the check
def _seeds_all_hold(metrics: dict, smc_key: str, td_key: str, n_seeds: int) -> int:
    """How many experiment seeds have SMC-TD below SMC in every checked item."""
    wins = 0
    for i in range(n_seeds):
        ok = all(
            metrics[p]["experiment"][td_key]["seeds"][k][i]
            < metrics[p]["experiment"][smc_key]["seeds"][k][i]
            for p in PATHS
            for k in CHECK_KEYS[p]
        )
        wins += int(ok)
    return wins


def check(metrics: dict, smc_key: str, td_key: str = "smctd", n_seeds: int = 1) -> dict:
    """Does SMC-TD beat SMC in average and maximum error on both paths?

    ``metrics[path][study][controller]``. Returns per study: per path and key a bool, the
    overall answer, and for the experiment the number of seeds where every item holds."""
    out = {}
    for study in STUDIES:
        items = {}
        for path in PATHS:
            a, b = metrics[path][study][smc_key], metrics[path][study][td_key]
            for k in CHECK_KEYS[path]:
                items[f"{path}_{k}"] = bool(b[k] < a[k])
        res = {"items": items, "all": all(items.values())}
        if study == "experiment" and "seeds" in metrics[PATHS[0]][study][smc_key]:
            res["seeds_all_hold"] = _seeds_all_hold(metrics, smc_key, td_key, n_seeds)
            res["n_seeds"] = n_seeds
        out[study] = res
    return out


def ratios(metrics: dict, smc_key: str, td_key: str = "smctd") -> dict:
    """SMC / SMC-TD average-error ratios (the paper: 3.3-4.1x in its experiment)."""
    out = {}
    for study in STUDIES:
        r = {}
        for path in PATHS:
            for k in CHECK_KEYS[path]:
                if k.startswith("avg"):
                    b = metrics[path][study][td_key][k]
                    r[f"{path}_{k}"] = metrics[path][study][smc_key][k] / max(b, 1e-9)
        out[study] = r
    return out


def check_lines(results: dict) -> list[str]:
    """One line per SMC variant and study: the verdict, seeds that hold, lost paths."""
    lines = []
    variants = [(k, CONTROLLERS[k], "smctd", "SMC-TD") for k in SMC_VARIANTS]
    if "smc_tuned" in results["check"]:
        variants.append(("smc_tuned", TUNED["smc_tuned"], "smctd_tuned", TUNED["smctd_tuned"]))
    for key, lab, td_key, td_lab in variants:
        for study in STUDIES:
            c = results["check"][key][study]
            failed = [k for k, v in c["items"].items() if not v]
            verdict = (
                "YES, reproduced"
                if c["all"]
                else "NO, not reproduced (SMC-TD not better in: " + ", ".join(failed) + ")"
            )
            extra = ""
            if "seeds_all_hold" in c:
                extra = f"; all items hold in {c['seeds_all_hold']}/{c['n_seeds']} seeds"
            lost = [p for p in PATHS if results["metrics"][p][study][key]["lost_path"]]
            lost_td = [p for p in PATHS if results["metrics"][p][study][td_key]["lost_path"]]
            if lost:
                extra += f"; SMC lost the path (> 1 m) on {', '.join(lost)}"
            if lost_td:
                extra += f"; SMC-TD lost the path (> 1 m) on {', '.join(lost_td)}"
            lines.append(f"{study}, {lab} vs {td_lab}: {verdict}{extra}")
    return lines


# ----------------------------------------------------------------------------- tables.md
def _fmt(v, nd=2):
    return f"{v:.{nd}f}" if abs(v) < 1e4 else f"{v:.3g}"


def _row(label, m, keys, status=True):
    cells = []
    for k in keys:
        cells += [_fmt(m[k + "_mm"], 1 if m[k + "_mm"] >= 100 else 2), _fmt(m[k + "_pct"], 2)]
    note = ""
    if status and m.get("lost_path"):
        note = " (lost the path)"
    return f"| {label}{note} | " + " | ".join(cells) + " |"


def _seed_mean(m: dict, keys, size_m) -> dict:
    out = {}
    for k in keys:
        v = float(np.mean(m["seeds"][k + "_mm"]))
        out[k + "_mm"] = v
        out[k + "_pct"] = v / (10.0 * size_m)
    return out


def _labels(results: dict) -> tuple[list, dict]:
    """The controller rows of ours (the tuned ones when present) and their labels."""
    present = results["metrics"]["circle"]["simulation"]
    return list(CONTROLLERS) + [k for k in TUNED if k in present], dict(CONTROLLERS, **TUNED)


def _intro(results: dict, cfg: Config) -> list[str]:
    lit = " (paper-literal references)" if cfg.literal else ""
    t = results["settings"]["t_final_s"]
    return [
        f"# Tables I and II: ours beside the paper{lit}",
        "",
        f"Settings: Lambda = {cfg.lam:g}, td = {cfg.td:g} s, psi = {cfg.psi:g}, "
        f"eps = {cfg.eps:g}, {cfg.sat} sat, nominal mass 35 kg; circle {t['circle']:g} s, "
        f"lawn mower {t['lawnmower']:g} s. Experiment analogue: seed 0 "
        f"(the plotted run); mean over {cfg.n_seeds} seeds below. Percentages: of the 3 m "
        f"circle diameter and of 2.4 m for the lawn mower (the paper's Table II % are "
        f"printed as published).",
        "",
    ]


def _table_rows(results, cfg, path, keys, paper, paper_title, ncol) -> list[str]:
    """Paper rows, then ours (experiment seed 0, simulation, experiment seed mean)."""
    M = results["metrics"]
    rows_ours, label = _labels(results)
    out = [f"| **{paper_title}** |" + " |" * ncol]
    for c, lab in (("smc", "SMC"), ("smctd", "SMC-TD")):
        out.append(_row(lab, paper[c], keys, status=False))
    for study, title in (
        ("experiment", "Ours, experiment analogue (section V), seed 0"),
        ("simulation", "Ours, simulation study (section IV)"),
    ):
        out.append(f"| **{title}** |" + " |" * ncol)
        for c in rows_ours:
            out.append(_row(label[c], M[path][study][c], keys))
    out.append(f"| **Ours, experiment analogue, mean over {cfg.n_seeds} seeds** |" + " |" * ncol)
    size = M[path]["size_m"]
    for c in rows_ours:
        mean = _seed_mean(M[path]["experiment"][c], keys, size)
        out.append(_row(label[c], mean, keys, status=False))
    return out


def _paper_tables(results: dict, cfg: Config) -> list[str]:
    """Table I (circle, x and y error) and Table II (lawn mower, path error)."""
    k1 = ("avg_x_err", "max_x_err", "avg_y_err", "max_y_err")
    hdr = (
        "| Controller | x avg [mm] | x avg [%] | x max [mm] | x max [%] | y avg [mm] "
        "| y avg [%] | y max [mm] | y max [%] |"
    )
    L = ["## Table I: circular path, x_c and y_c position error", "", hdr, "|" + "---|" * 9]
    L += _table_rows(results, cfg, "circle", k1, PAPER_TABLE1, "Paper, experiment (Table I)", 8)
    L.append("")
    k2 = ("avg_path_err", "max_path_err")
    L += [
        "## Table II: lawn mower path, path error (Euclidean)",
        "",
        "| Controller | avg [mm] | avg [%] | max [mm] | max [%] |",
        "|" + "---|" * 5,
    ]
    L += _table_rows(results, cfg, "lawnmower", k2, PAPER_TABLE2, "Paper, experiment (Table II)", 4)
    L.append("")
    return L


def _gain_tables(results: dict) -> list[str]:
    """SMC's switching gains from (23), and the tuned gains when there are some."""
    L = [
        "## Switching gains",
        "",
        "| Path | Study | SMC G from (23), (x, y, phi, theta_r, theta_l) [m/s^2, rad/s^2] |",
        "|---|---|---|",
    ]
    for p in PATHS:
        for s in STUDIES:
            g = results["settings"]["G_bound"][p][s]
            L.append(f"| {p} | {s} | " + ", ".join(f"{x:.3g}" for x in g) + " |")
    L.append("")
    if "tuned_gains" in results:
        L += [
            "## Tuned gains (fair comparison; (x, y, phi, theta_r, theta_l))",
            "",
            "| Path | Controller | lam [1/s] | psi or G [m/s^2] | eps [m/s] |",
            "|---|---|---|---|---|",
        ]
        for p in PATHS:
            for c, g in results["tuned_gains"][p].items():
                cells = (", ".join(f"{x:.3g}" for x in g[k]) for k in ("lam", "psi", "eps"))
                L.append(f"| {p} | {c} | " + " | ".join(cells) + " |")
        L.append("")
    return L


def _ablation_table(results: dict) -> list[str]:
    label = _labels(results)[1]
    L = [
        "## Why: the experiment analogue (seed 0) with one effect removed, or only one kept",
        "",
        "Average path error [mm] (max in parentheses).",
        "",
        "| Scenario | " + " | ".join(f"{label[c]}, {p}" for p in PATHS for c in CONTROLLERS) + " |",
        "|" + "---|" * (1 + len(PATHS) * len(CONTROLLERS)),
    ]
    for a in ABLATIONS:
        cells = []
        for p in PATHS:
            for c in CONTROLLERS:
                m = results["ablation"][p][a][c]
                cells.append(f"{_fmt(m['avg_path_err_mm'], 1)} ({_fmt(m['max_path_err_mm'], 0)})")
        L.append(f"| {a.replace('_', ' ')} | " + " | ".join(cells) + " |")
    L.append("")
    return L


def tables_md(results: dict, cfg: Config) -> str:
    """The text of tables.md."""
    L = (
        _intro(results, cfg)
        + _paper_tables(results, cfg)
        + _gain_tables(results)
        + _ablation_table(results)
    )
    L += ["## Does SMC-TD beat SMC in average and maximum error on both paths?", ""]
    L += [f"- {line}" for line in check_lines(results)]
    L.append("")
    return "\n".join(L)
