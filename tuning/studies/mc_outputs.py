"""What a Monte-Carlo study reports: the summary (``wmr_jax.simulation.summary``: diverged scenarios
excluded and counted, intervals of the mean and p95, Wilson intervals of the divergence
rate and of each failure status' fraction, CVaR), the worst scenarios, sensitivities, and
the files (npz, CSV, PNGs: errors, error vs payload, worst paths, status fractions)."""

from __future__ import annotations

import functools
import io
import os

import jax
import jax.numpy as jnp
import numpy as np

import wmr_jax
from wmr_jax.model import distributions as _dists
from wmr_jax.simulation.metrics import KEYS, PATH_KEYS
from wmr_jax.simulation.summary import summarize as _summarize
from wmr_jax.xla import one_shot_jit

from ..store.files import atomic_write_bytes, save_figure, save_npz, write_json

# the CSV's metric columns: the path errors first, then the rest in wmr_jax.simulation.metrics order
METRIC_KEYS = PATH_KEYS + tuple(k for k in KEYS if k not in PATH_KEYS)
STAT_KEYS = ("avg_path_err_mm", "max_path_err_mm", "torque_tv")
SENS_PARAMS = ("payload_mass_kg", "payload_px_m", "payload_py_m", "wheel_radius_m")


def summarize(res: dict) -> dict:
    """The one project summary over the study's scenarios (see ``wmr_jax.simulation.summary``)."""
    return _summarize(res, res["status"], STAT_KEYS)


def worst_indices(res: dict, k: int) -> np.ndarray:
    """Positions of the k worst scenarios: diverged first, then by max path error."""
    key = np.where(res["status"] != wmr_jax.OK, np.inf, res["max_path_err_mm"].astype(np.float64))
    order = np.lexsort((np.arange(key.size), -key))
    return order[:k]


def redraw(prob, res: dict, pos) -> "wmr_jax.Batch":
    """The scenarios at positions ``pos`` of the study's results, drawn again from their
    indices (the draw is a pure function of the index; ``distributions.sample`` draws in
    blocks of one compiled size, so the sensitivity's and the worst paths' draws share
    one program)."""
    idx = np.asarray(res["index"])[np.asarray(pos, dtype=np.int64)]
    if idx.size == 0:
        raise ValueError("redraw: no scenarios to draw (empty position list)")
    return prob.sample(_dists.index_array(idx))[0]


def sensitivity(prob, res: dict, m: int) -> dict:
    """d(mean avg path error [mm]) / d(parameter) over the first m scenarios that did not
    diverge, by forward-mode differentiation w.r.t. a common shift of every scenario's
    carried payload mass [kg], its placement px, py [m] and the true wheel radius [m]."""
    pos = np.nonzero(res["status"] == wmr_jax.OK)[0][:m]
    if pos.size == 0:
        return {"n": 0, **{k: None for k in SENS_PARAMS}}
    batch = redraw(prob, res, pos)
    # a program run once: compiled for compile time (to round-off the default's result)
    g = _programs()[0](prob.problem, prob.gains, batch, jnp.zeros(4, prob.ref.t.dtype))
    out = {"n": int(pos.size), "units": "mm per unit of the parameter"}
    out.update({k: float(v) for k, v in zip(SENS_PARAMS, np.asarray(g), strict=False)})
    return out


def _mean_err(problem, gains, batch, delta):
    """Mean avg path error [mm] over the scenarios of ``batch`` that finish, with the
    shifts ``delta`` (mass, px, py, r) of ``distributions.shift``."""
    b = _dists.shift(batch, mass=delta[0], px=delta[1], py=delta[2], r=delta[3])
    r = wmr_jax.simulate_batch(problem, gains, b)
    ok = jax.lax.stop_gradient(r.status == wmr_jax.OK)
    e = jnp.where(ok, r.metrics["avg_path_err_mm"], 0.0)
    return jnp.sum(e) / jnp.maximum(jnp.sum(ok), 1)


def _saved_runs(problem, gains, batch):
    return wmr_jax.simulate_batch(problem.with_spec(save=True), gains, batch)


@functools.cache
def _programs():
    """(sensitivity, saved runs): programs of (problem, gains, batch, ...), run once per
    study, so compiled for compile time; gains are arguments, so the default's and the
    tuned study share them."""
    return one_shot_jit(jax.jacfwd(_mean_err, argnums=3)), one_shot_jit(_saved_runs)


def write_outputs(out_dir: str, res: dict, summary: dict, prob, *, plots=True, n_worst=4) -> None:
    save_npz(os.path.join(out_dir, "scenarios.npz"), res)
    write_csv(os.path.join(out_dir, "scenarios.csv"), res)
    write_json(os.path.join(out_dir, "summary.json"), summary)
    if plots:
        write_plots(out_dir, res, prob, n_worst)


def write_csv(path: str, res: dict) -> None:
    cols = (
        ["index", "status", "t_fail"]
        + list(METRIC_KEYS)
        + sorted(k for k in res if k.startswith("param_"))
    )
    buf = io.StringIO()
    buf.write(",".join(cols) + "\n")
    np.savetxt(
        buf,
        np.column_stack([res[c].astype(np.float64) for c in cols]),
        delimiter=",",
        fmt=["%d", "%d"] + ["%.9g"] * (len(cols) - 2),
    )
    atomic_write_bytes(path, buf.getvalue().encode())


def _fig(**kw):
    from matplotlib.figure import Figure

    return Figure(layout="tight", **kw)


def _plot_errors(path, res, ok):
    fig = _fig(figsize=(10, 4))
    ax = fig.subplots(1, 2)
    for k, lab in (("avg_path_err_mm", "avg path error"), ("max_path_err_mm", "max path error")):
        v = np.sort(res[k][ok])
        if v.size:
            ax[0].hist(v, bins=min(60, max(5, v.size // 5)), alpha=0.6, label=lab)
            ax[1].plot(v, np.arange(1, v.size + 1) / v.size, label=lab)
    ax[0].set(xlabel="error [mm]", ylabel="scenarios [count]")
    ax[1].set(xlabel="error [mm]", ylabel="fraction of scenarios, CDF [-]")
    ax[0].legend(), ax[1].legend()
    fig.suptitle(f"{res['status'].size} scenarios, {int(np.sum(~ok))} diverged (excluded)")
    save_figure(fig, path, dpi=110)


def _plot_vs_payload(path, res, ok):
    sub = np.nonzero(ok)[0]
    if sub.size > 20000:
        sub = sub[np.linspace(0, sub.size - 1, 20000).astype(int)]
    fig = _fig(figsize=(13, 4))
    ax = fig.subplots(1, 3, sharey=True)
    for a, k, lab in zip(
        ax,
        ("param_payload_mass", "param_payload_px", "param_payload_py"),
        (
            "payload mass [kg]",
            "payload x offset (ahead of axle) [m]",
            "payload y offset (left) [m]",
        ),
        strict=False,
    ):
        a.scatter(res[k][sub], res["avg_path_err_mm"][sub], s=4, alpha=0.5)
        a.set_xlabel(lab)
    ax[0].set_ylabel("avg path error [mm]")
    save_figure(fig, path, dpi=110)


def _plot_worst(path, res, prob, worst):
    r = _programs()[1](prob.problem, prob.gains, redraw(prob, res, worst))
    fig = _fig(figsize=(6, 6))
    ax = fig.add_subplot()
    ax.plot(
        np.asarray(prob.ref.q[:, 0]), np.asarray(prob.ref.q[:, 1]), "k--", lw=1.5, label="reference"
    )
    for j, w in enumerate(worst):
        q = np.asarray(r.q[j])
        tag = wmr_jax.STATUS_NAMES[int(res["status"][w])]
        ax.plot(
            q[:, 0],
            q[:, 1],
            lw=1,
            label=f"#{int(res['index'][w])}: max {float(res['max_path_err_mm'][w]):.0f} mm ({tag})",
        )
    ax.set(xlabel="x [m]", ylabel="y [m]", aspect="equal", title="worst scenarios")
    ax.legend(fontsize=7)
    save_figure(fig, path, dpi=110)


FRACTION_LABELS = {
    "tipped": "tipped",
    "traction": "lost traction",
    "diverged": "diverged",
    "unsimulated": "unsimulated",
    "failed": "any failure",
}


def fraction_lines(fr: dict, indent: str = "") -> list:
    """A status's fraction table (``summary.status_fractions``): per failure group the
    count, the fraction and its 95 % Wilson interval."""
    lines = [f"{indent}{'status':16s}{'count':>7s}{'fraction':>10s}  95 % Wilson interval"]
    for k, lab in FRACTION_LABELS.items():
        f = fr[k]
        ci = "n/a" if f["ci95"] is None else f"{f['ci95'][0]:.4f}-{f['ci95'][1]:.4f}"
        frac = "n/a" if f["fraction"] is None else f"{f['fraction']:.4f}"
        lines.append(f"{indent}{lab:16s}{f['count']:7d}{frac:>10s}  {ci}")
    return lines


def plot_fractions(ax, fractions: dict) -> None:
    """Bars of each set's failure fractions (``{set: status_fractions}``) with their 95 %
    Wilson intervals as error bars, on ``ax``."""
    keys = list(FRACTION_LABELS)
    x = np.arange(len(keys))
    width = 0.8 / max(len(fractions), 1)
    for j, (name, fr) in enumerate(fractions.items()):
        f = 100 * np.array([fr[k]["fraction"] or 0.0 for k in keys])
        ci = 100 * np.array([fr[k]["ci95"] or (0.0, 0.0) for k in keys]).reshape(-1, 2)
        err = np.maximum(np.stack([f - ci[:, 0], ci[:, 1] - f]), 0.0)
        pos = x + (j - 0.5 * (len(fractions) - 1)) * width
        ax.bar(pos, f, width, yerr=err, capsize=3, label=name)
        for p_, v, k in zip(pos, f, keys, strict=True):
            ax.annotate(str(fr[k]["count"]), (p_, v), ha="center", va="bottom", fontsize=7)
    ax.set_xticks(x, [FRACTION_LABELS[k] for k in keys])
    ax.set(ylabel="scenarios [%]", xlabel="failure status [-] (bars: 95 % Wilson; labels: counts)")
    ax.legend(fontsize=8)


def _plot_status(path, res) -> None:
    from wmr_jax.simulation.summary import status_fractions

    fig = _fig(figsize=(7, 4))
    ax = fig.add_subplot()
    plot_fractions(ax, {"these gains": status_fractions(res["status"])})
    ax.set_title(f"failure statuses of {res['status'].size} scenarios (the study's gains)")
    save_figure(fig, path, dpi=110)


def write_plots(out_dir: str, res: dict, prob, n_worst: int) -> None:
    ok = res["status"] == wmr_jax.OK
    _plot_errors(os.path.join(out_dir, "errors.png"), res, ok)
    _plot_status(os.path.join(out_dir, "status.png"), res)
    _plot_vs_payload(os.path.join(out_dir, "error_vs_payload.png"), res, ok)
    worst = worst_indices(res, n_worst)
    if worst.size:
        _plot_worst(os.path.join(out_dir, "worst_paths.png"), res, prob, worst)


def paired_ratio(base: dict, res: dict, key: str = "avg_path_err_mm") -> dict:
    """mean(base) / mean(res) of ``key`` over the scenarios both finished, with its paired
    bootstrap interval (``wmr_jax.simulation.summary.improvement``, as the tune report's):
    {"key", "n_both", "n", "baseline_mean", "mean", "ratio", "ci95"}. ``base``, ``res``:
    per-scenario arrays (with "status") of two studies of the same scenarios."""
    from wmr_jax.simulation.summary import improvement

    imp = improvement((base, base["status"]), (res, res["status"]), key)
    return {
        "key": key,
        "n_both": imp["n_both"],
        "n": imp["n"],
        "baseline_mean": imp["before_mean"],
        "mean": imp["after_mean"],
        "ratio": imp["factor"],
        "ci95": imp.get("factor_ci95"),
    }
