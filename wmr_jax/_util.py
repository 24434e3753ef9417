"""Small shared helpers: dtype handling, eager validation, safe numerics."""

from __future__ import annotations

import math
import reprlib
import warnings

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax


def float_dtype():
    """The working float dtype: float64 when x64 is enabled, float32 otherwise."""
    return jnp.float64 if jax.config.jax_enable_x64 else jnp.float32


def is_concrete(x) -> bool:
    """True when ``x`` holds concrete values (not a tracer), so it can be validated eagerly."""
    return not isinstance(x, jax.core.Tracer)


def _check_fits(x, name: str) -> None:
    """A finite value too large for the working dtype is refused (it would become inf
    with numpy's overflow warnings), naming the value and the dtype."""
    try:
        v = np.abs(np.asarray(x, dtype=np.float64))
    except (TypeError, ValueError, OverflowError):
        return  # the conversion below names it
    big = float(np.finfo(float_dtype()).max)
    over = np.isfinite(v) & (v > big)
    if np.any(over):
        raise ValueError(
            f"{name} = {short_repr(x)} overflows {np.dtype(float_dtype()).name} "
            f"(largest {big:.3g}; JAX_ENABLE_X64=1 or --dtype float64 for float64)"
        )


def as_float(x, name: str):
    """Convert a user input to the working float dtype.

    A float64 input while x64 is disabled would be silently downcast by ``jnp.asarray``;
    we warn instead of doing it silently.
    """
    if isinstance(x, jax.core.Tracer):
        return x
    if has_bool(x):
        raise ValueError(f"{name}: expected numbers, got a boolean in {x!r}")
    if isinstance(x, (str, bytes)):
        raise ValueError(f"{name}: expected numbers, got the string {x!r}")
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
    _check_fits(x, name)
    try:
        return jnp.asarray(x, dtype=float_dtype())
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected numbers, got {x!r}") from None


_REPR = reprlib.Repr()
_REPR.maxstring = _REPR.maxother = _REPR.maxlong = 40


def short_repr(x) -> str:
    """repr(x) cut to about 40 characters (for error messages about user input)."""
    return _REPR.repr(x)


def has_bool(x, _depth: int = 0) -> bool:
    """True if ``x`` is a boolean or a (nested) list/tuple holding one (JSON/TOML true is
    not the number 1). Stops looking below 64 levels (the shape checks refuse those)."""
    if isinstance(x, (bool, np.bool_)):
        return True
    if isinstance(x, (list, tuple)):
        if _depth > 64:
            return False
        return any(has_bool(v, _depth + 1) for v in x)
    return False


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


def is_real(v) -> bool:
    """A plain number: an int or a float (NumPy's float64 included), not a boolean."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def check_number(
    name: str, value, *, positive: bool = False, finite: bool = True, noun: str = "number"
):
    """``value`` itself if it is a plain number (``is_real``), not NaN, finite unless
    ``finite=False``, and > 0 (``positive``) or >= 0; else ValueError '<name> must be a
    positive|non-negative <noun>, got <value>' (``noun``: e.g. 'number of seconds')."""
    ok = (
        is_real(value)
        and not math.isnan(value)
        and (math.isfinite(value) or not finite)
        and (value > 0 if positive else value >= 0)
    )
    if not ok:
        kind = "positive" if positive else "non-negative"
        raise ValueError(f"{name} must be a {kind} {noun}, got {value!r}")
    return value


def by_name(value, table: dict, cls: type, what: str):
    """``value`` itself if it is a ``cls``, else the ``table`` entry of its name; anything
    else is a ValueError naming ``what`` and the choices."""
    if isinstance(value, cls):
        return value
    if isinstance(value, str) and value in table:
        return table[value]
    article = "an" if cls.__name__[0] in "AEIOU" else "a"
    names = " or ".join(repr(k) for k in table)
    raise ValueError(f"{what} must be {names} (or {article} {cls.__name__}), got {value!r}")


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


def clean_float(x, name: str = "value") -> float:
    """A scalar as a Python float: float32 values become the shortest decimal that reads
    back to the same float32 (np.float32(0.01) -> 0.01, not 0.009999999776482582)."""
    a = np.asarray(x)
    if a.shape != ():
        raise ValueError(f"{name} must be a scalar, got shape {a.shape}")
    if a.dtype == np.float32 or a.dtype == np.float16:
        return float(str(a[()]))  # NumPy prints the shortest round-tripping decimal
    return float(a)


def clean_floats(x, name: str = "value") -> list | float:
    """``clean_float`` over an array of any shape, as (nested) lists of floats."""
    a = np.asarray(x)
    if a.ndim == 0:
        return clean_float(a, name)
    return [clean_floats(v, name) for v in a]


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
    """A positive finite number (not a string, not a boolean), as a float."""
    if isinstance(value, (str, bytes, bool, np.bool_)) or (
        hasattr(value, "dtype") and not np.issubdtype(np.asarray(value).dtype, np.number)
    ):
        raise ValueError(f"{name} must be a number, got {short_repr(value)}")
    if getattr(value, "shape", ()) != ():
        raise ValueError(f"{name} must be a scalar, got shape {value.shape}")
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{name} must be a number, got {short_repr(value)}") from None
    if not math.isfinite(v) or v <= 0:
        raise ValueError(f"{name} must be a positive finite number, got {short_repr(value)}")
    return v


@jax.custom_vjp
def finite_grad(x):
    """Identity whose backward pass zeroes non-finite cotangents (any pytree).

    For batches with per-scenario status codes: a run that blows up inside one control
    step (status NONFINITE) is frozen in the forward pass, but reverse mode still meets
    0 * inf = NaN inside that step, and the shared parameters' gradient (a sum over the
    batch) turns NaN for every scenario. Apply this per scenario to the parameters being
    differentiated, inside the vmapped function and on batched copies (broadcast them to
    the batch first: on an unbatched closure the cotangent is already summed), so that
    only the failed scenario's contribution is dropped:
        vmap(lambda g, sc: closed_loop(plant, nom, finite_grad(g), sc, ...))(g_batched, scs)
    """
    return x


def _finite_grad_fwd(x):
    return x, None


def _finite_grad_bwd(_, ct):
    return (jax.tree_util.tree_map(lambda c: jnp.where(jnp.isfinite(c), c, jnp.zeros_like(c)), ct),)


finite_grad.defvjp(_finite_grad_fwd, _finite_grad_bwd)


def identity(tree):
    """``tree`` unchanged: the ``store`` of code paths that need no materialization."""
    return tree


def store_for(i):
    """The ``store`` callable of one step of a loop with index ``i`` (>= 0, traced):
    ``materialize`` with the token ``i >= 0`` on the CPU; the identity elsewhere, where
    XLA fuses differently and a conditional costs a device-host round trip."""
    if jax.default_backend() != "cpu":
        return identity
    token = i >= 0
    return lambda tree: materialize(tree, token)


def materialize(tree, token=None):
    """``tree`` unchanged, computed once into buffers where XLA would recompute it.

    XLA's CPU fusion copies cheap producers into every consumer fusion: the k_i of an RK4
    step (each read by the next stage and by the update of all seven states) and the
    time-varying plant (read by every coefficient of ``dynamics.reduced``) were computed
    several times over, about 3x the arithmetic of the
    loop (docs/performance_log.md#stores-against-recomputation).
    An optimization barrier does not survive to fusion; a conditional on an unbatched,
    traced predicate ``token`` (true: ``store_for``) does: its operands and results
    are buffers. With ``token`` None this is the identity."""
    if token is None:
        return tree
    return lax.cond(token, lambda x: x, lambda x: jax.tree_util.tree_map(jnp.zeros_like, x), tree)
