"""Small shared helpers: dtype handling, eager validation, safe numerics."""
from __future__ import annotations

import math
import warnings

import jax
import jax.numpy as jnp
import numpy as np


def float_dtype():
    """The working float dtype: float64 when x64 is enabled, float32 otherwise."""
    return jnp.float64 if jax.config.jax_enable_x64 else jnp.float32


def is_concrete(x) -> bool:
    """True when ``x`` holds concrete values (not a tracer), so it can be validated eagerly."""
    return not isinstance(x, jax.core.Tracer)


def as_float(x, name: str):
    """Convert a user input to the working float dtype.

    A float64 input while x64 is disabled would be silently downcast by ``jnp.asarray``;
    we warn instead of doing it silently.
    """
    if isinstance(x, jax.core.Tracer):
        return x
    dt = getattr(x, "dtype", None)
    if dt is not None and np.dtype(dt) == np.float64 and not jax.config.jax_enable_x64:
        warnings.warn(
            f"{name}: float64 input converted to float32 because JAX x64 is disabled "
            "(set JAX_ENABLE_X64=1 to keep float64)",
            UserWarning,
            stacklevel=3,
        )
    if dt is not None and not np.issubdtype(np.dtype(dt), np.number):
        raise ValueError(f"{name}: expected numbers, got dtype {dt}")
    try:
        return jnp.asarray(x, dtype=float_dtype())
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected numbers, got {x!r}") from None


def check_finite_positive(name: str, value, *, allow_zero: bool = False) -> None:
    """Raise ValueError naming ``name`` if a concrete value is NaN/inf or not positive."""
    if not is_concrete(value):
        return
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {_fmt(arr)}")
    bad = arr < 0 if allow_zero else arr <= 0
    if np.any(bad):
        word = "non-negative" if allow_zero else "positive"
        raise ValueError(f"{name} must be {word}, got {_fmt(arr)}")


def check_finite(name: str, value) -> None:
    if not is_concrete(value):
        return
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {_fmt(arr)}")


def _fmt(arr) -> str:
    arr = np.asarray(arr)
    if arr.ndim == 0:
        return repr(float(arr))
    return np.array2string(arr, precision=4, threshold=8)


def safe_norm2(x, y):
    """sqrt(x^2 + y^2) with a finite gradient at the origin (double-where trick)."""
    sq = x * x + y * y
    pos = sq > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


def check_positive_int(name: str, value, *, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def check_time_step(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return v
