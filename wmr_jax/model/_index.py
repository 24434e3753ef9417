"""Scenario indices: the sampler's uint32 index arrays and their range (re-exported by
``wmr_jax.model.distributions``)."""

from __future__ import annotations

import jax.numpy as jnp


def index_array(index):
    """Scenario indices as the sampler's uint32 array (``check_index_range`` refuses
    studies beyond 2^32 scenarios, which 32-bit fold_in keys could not tell apart)."""
    return jnp.asarray(index, jnp.uint32)


MAX_INDEX = 2**32 - 1


def check_index_range(start: int, n: int) -> None:
    """Refuse index ranges the sampler cannot address distinctly (fold_in takes 32 bits)."""
    if start < 0 or start + n - 1 > MAX_INDEX:
        raise ValueError(
            f"scenario indices {start}..{start + n - 1} exceed the sampler's "
            f"range 0..{MAX_INDEX} (fold_in keys are 32-bit)"
        )
