"""Optimisation and studies on top of wmr_jax (which never imports this package).

Layers, each importing only from those above it in this list:

    wmr_jax             the simulator, scenario distributions, Problem, summaries
    tuning.store        run directories: atomic files, identity, locks, checkpoints
    tuning.studies      studies that need only the simulator (Monte Carlo, TDC check,
                        stress report)
    tuning.tuners       objective, parameterisation, tuners, the harness
    tuning.autotune     ``tune(...) -> TuneResult`` and its outputs (tuning.report)
    tuning.reproduce    the paper's study, optionally with tuned gains
    tuning.cli          the ``wmr`` command

Names are loaded lazily so that ``wmr --dtype float64`` can switch precision before JAX
creates arrays.
"""

_LAZY = {
    "tune": "autotune",
    "TuneResult": "report",
    "Scenarios": "autotune",
    "Search": "autotune",
    "RunOptions": "autotune",
    "load_run": "report",
    "Stress": "studies.stress",
    "Adam": "tuners",
    "LBFGS": "tuners",
    "CMA": "tuners",
    "RandomSearch": "tuners",
    "Grid": "tuners",
    "Objective": "tuners",
    "Stopping": "tuners",
    "Bounds": "tuners",
}

__all__ = sorted(_LAZY)


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module 'tuning' has no attribute {name!r}")
