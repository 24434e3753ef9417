"""Shared fixtures. The suite runs in float32 (JAX's default) unless a test asks for x64
with the ``x64`` fixture (physics invariants are checked in float64)."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")

import jax
import pytest


@pytest.fixture
def x64():
    with jax.enable_x64(True):
        yield
