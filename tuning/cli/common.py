"""Argument helpers shared by the subcommands."""
from __future__ import annotations

import argparse

PATHS = ("circle", "lawnmower", "figure8")
CONTROLLERS = ("smc", "smctd", "tdc")
PAYLOADS = ("none", "paper", "experiment")


def positive_float(name):
    def conv(s):
        try:
            v = float(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {s!r}") from None
        if not v > 0 or v == float("inf"):
            raise argparse.ArgumentTypeError(f"{name} must be positive, got {s}")

        return v
    return conv


def nonneg_float(name):
    def conv(s):
        try:
            v = float(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {s!r}") from None
        if not v >= 0 or v == float("inf"):
            raise argparse.ArgumentTypeError(f"{name} must be a non-negative number, got {s}")
        return v
    return conv


def positive_int(name, minimum=1, maximum=None):
    def conv(s):
        try:
            v = int(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {s!r}") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"{name} must be >= {minimum}, got {v}")
        if maximum is not None and v > maximum:
            raise argparse.ArgumentTypeError(f"{name} must be <= {maximum}, got {v}")
        return v
    return conv


SEED_MAX = 2**32 - 1   # jax.random.PRNGKey keeps 32 bits of the seed without x64


def load_gains_arg(spec: str):
    """'default' or a gains.json path -> Gains."""
    import wmr_jax

    if spec in (None, "default"):
        return wmr_jax.gains()
    return wmr_jax.io.load_gains(spec)
