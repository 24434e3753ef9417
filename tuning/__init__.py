"""Optimisation and studies on top of wmr_jax (which never imports this package).

``tune(...) -> TuneResult`` is the gain-tuning entry point (tuning/api.py). It is loaded
lazily so that ``wmr --dtype float64`` can switch precision before JAX creates arrays.
"""

__all__ = ["tune", "TuneResult"]


def __getattr__(name):
    if name in ("tune", "TuneResult"):
        from . import api

        return getattr(api, name)
    raise AttributeError(f"module 'tuning' has no attribute {name!r}")
