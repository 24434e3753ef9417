"""The study: optionally tune both controllers alike, run both paths, check the claim,
write figures, tables.md and results.json."""

from __future__ import annotations

import os
import time

import jax
import numpy as np

import wmr_jax
from wmr_jax.io import atomic_write_bytes, read_json, write_json

from . import runs as _runs
from .config import (
    ABLATIONS,
    PAPER_RATIOS,
    PAPER_TABLE1,
    PAPER_TABLE2,
    PATHS,
    SMC_VARIANTS,
    STUDIES,
    Config,
)
from .figures import figures
from .tables import check, ratios, tables_md

# -------------------------------------------------------------------------- tuned gains


def _gain_vectors(g) -> dict:
    """The four gain vectors as lists of floats (results.json holds numbers, no prose)."""
    return {k: np.asarray(getattr(g, k), dtype=float).tolist() for k in g._fields}


def _mean(rep: dict, which: str) -> float | None:
    """The mean average path error [mm] of the tuner's test scenarios (diverged excluded)."""
    return rep[which]["avg_path_err_mm"]["mean"]


def _mm(v) -> str:
    return "n/a (all diverged)" if v is None else f"{v:.1f}"


def _tuned_gains(cfg: Config, paths: dict, log, tune=None) -> tuple[dict, dict]:
    """Tune SMC (lam, G, eps) and SMC-TD (lam, psi, eps) with the same tuner, budget and
    training scenarios (the tuner's 'experiment' distribution), per path. Our evaluation
    scenarios (the seeds of ``runs.scenarios``) are not among the tuner's draws.

    ``tune``: a function with the signature of ``tuning.autotune.tune`` (default: that one)."""
    from tuning.autotune import RunOptions, Scenarios
    from tuning.tuners import Adam, Stopping

    if tune is None:
        from tuning.autotune import tune
    n = cfg.tune_scenarios
    scen = Scenarios("experiment", n_train=n, n_heldout=n, n_test=n, seed=cfg.seed)
    gains, info = {}, {}
    for name, (_, t_final) in paths.items():
        gains[name], info[name] = {}, {}
        for c in ("smc", "smctd"):
            t0 = time.time()
            problem = wmr_jax.Problem.build(name, c, t_final=t_final, sat="smooth")
            res = tune(
                problem,
                scen,
                tuner=Adam(),
                stopping=Stopping(steps=cfg.tune_steps),
                run=RunOptions(progress=False, plots=False),
            )
            gains[name][c] = res.gains
            rep = res.report
            before, after = _mean(rep, "test_default"), _mean(rep, "test_tuned")
            info[name][c] = {
                "wall_s": time.time() - t0,
                "steps_done": rep["steps_done"],
                "tuner_test_default_avg_path_err_mm": before,
                "tuner_test_tuned_avg_path_err_mm": after,
                "tuner_test_default_diverged": rep["test_default"]["diverged"],
                "tuner_test_tuned_diverged": rep["test_tuned"]["diverged"],
            }
            log(
                f"  tuned {c} on {name} in {info[name][c]['wall_s']:.1f} s "
                f"(tuner's test scenarios: {_mm(before)} -> {_mm(after)} mm avg path error)"
            )
    return gains, info


def load_tuned(path: str) -> tuple[dict, dict]:
    """The tuned gains (and tuning info) of an earlier ``--tuned`` run's results.json."""
    d = read_json(path, "results file")
    tg = d.get("tuned_gains") if isinstance(d, dict) else None
    if not isinstance(tg, dict) or any(p not in tg for p in PATHS):
        raise ValueError(f"results file {path!r} has no tuned gains (run with --tuned first)")
    try:
        gains = {
            p: {
                c: wmr_jax.gains(**{k: tg[p][c][k] for k in ("lam", "psi", "eps", "w")})
                for c in ("smc", "smctd")
            }
            for p in PATHS
        }
    except (KeyError, TypeError) as e:
        raise ValueError(f"results file {path!r}: malformed tuned gains ({e})") from None
    return gains, d.get("tuning", {})


# -------------------------------------------------------------------------------- the study
def _settings(cfg: Config, paths: dict, runs: dict) -> dict:
    return {
        "literal": cfg.literal,
        "quick": cfg.quick,
        "td_s": cfg.td,
        "lam": cfg.lam,
        "psi_smctd": cfg.psi,
        "eps": cfg.eps,
        "G_smc_same": cfg.psi,
        "eta_bound": cfg.eta,
        "substeps": cfg.substeps,
        "nominal_mass_kg": 35.0,
        "sin_payload_amp_kg": 10.0,
        "sin_payload_period_s": 10.0,
        "n_seeds": cfg.n_seeds,
        "div_bound_m": cfg.div_bound,
        "t_final_s": {p: paths[p][1] for p in PATHS},
        "G_bound": {p: {s: runs[p]["G_bound"][s].tolist() for s in STUDIES} for p in PATHS},
    }


def _results(cfg: Config, paths: dict, runs: dict, extra, tune_info) -> dict:
    """results.json's content (less timing and files): settings, metrics, the paper's
    numbers, the ablation, the check and the ratios (and the tuned rows when present)."""
    metrics = {p: dict(runs[p]["metrics"], size_m=runs[p]["size_m"]) for p in PATHS}
    results = {
        "settings": _settings(cfg, paths, runs),
        "metrics": metrics,
        "paper": {"table1": PAPER_TABLE1, "table2": PAPER_TABLE2, "ratios": PAPER_RATIOS},
        "ablation": {p: runs[p]["ablation"] for p in PATHS},
    }
    results["check"] = {k: check(metrics, k, n_seeds=cfg.n_seeds) for k in SMC_VARIANTS}
    results["ratios"] = {k: ratios(metrics, k) for k in SMC_VARIANTS}
    if extra is not None:
        results["tuned_gains"] = {
            p: {c: _gain_vectors(g) for c, g in extra[p].items()} for p in PATHS
        }
        results["tuning"] = tune_info
        results["check"]["smc_tuned"] = check(
            metrics, "smc_tuned", "smctd_tuned", n_seeds=cfg.n_seeds
        )
        results["ratios"]["smc_tuned"] = ratios(metrics, "smc_tuned", "smctd_tuned")
    return results


def _extra_gains(cfg: Config, paths: dict, log, tuner):
    """The tuned gains and tuning info: reused (``cfg.tuned_from``), tuned, or (None, None)."""
    if cfg.tuned_from:
        extra = load_tuned(cfg.tuned_from)
        log(f"tuned gains from {cfg.tuned_from}")
        return extra
    if cfg.tuned:
        log(
            f"tuning SMC and SMC-TD with the same tuner and budget ({cfg.tune_steps} Adam "
            f"steps, {cfg.tune_scenarios} training scenarios) ..."
        )
        return _tuned_gains(cfg, paths, log, tuner)
    return None, None


def reproduce(cfg: Config, out_dir: str, log=print, tuner=None) -> dict:
    """Run everything, write figures, tables.md and results.json into ``out_dir``.

    ``tuner``: the tuning function for ``cfg.tuned``, with the signature of
    ``tuning.autotune.tune`` (default: that one)."""
    if not jax.config.jax_enable_x64:
        log("note: running in float32 (pass --dtype float64 for the reference numbers)")
    t_start = time.time()
    os.makedirs(out_dir, exist_ok=True)
    paths = _runs.paths(cfg)
    extra, tune_info = _extra_gains(cfg, paths, log, tuner)
    runs, timings = {}, {}
    for name, (path, t_final) in paths.items():
        t0 = time.time()
        runs[name] = _runs.run_path(
            cfg, name, path, t_final, None if extra is None else extra[name]
        )
        timings[f"{name}_s"] = time.time() - t0
        log(
            f"  {name}: {t_final:g} s horizon, {cfg.n_seeds + len(ABLATIONS)} scenarios, "
            f"{timings[f'{name}_s']:.1f} s"
        )
    results = _results(cfg, paths, runs, extra, tune_info)
    t0 = time.time()
    fig_dir = os.path.join(out_dir, "figures")
    os.makedirs(fig_dir, exist_ok=True)
    written = figures(runs, cfg, fig_dir)
    timings["figures_s"] = time.time() - t0
    atomic_write_bytes(os.path.join(out_dir, "tables.md"), tables_md(results, cfg).encode())
    timings["total_s"] = time.time() - t_start
    results["timing"] = timings
    results["files"] = {"figures": len(written)}
    write_json(os.path.join(out_dir, "results.json"), results)
    return results


def finite_numbers(obj, where="results"):
    """All numbers in a JSON-like object, with their location; for checks and tests."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from finite_numbers(v, f"{where}.{k}")
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            yield from finite_numbers(v, f"{where}[{i}]")
    elif isinstance(obj, (int, float)) and not isinstance(obj, bool):
        yield where, obj
