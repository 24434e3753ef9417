"""Optional dependencies: a module of an extra, or a one-line error naming the extra."""

from __future__ import annotations

import importlib

EXTRAS = {"yourdfpy": "urdf", "xacro": "urdf", "trimesh": "urdf", "rosbags": "ros", "ruamel": "ros"}


class MissingExtra(ValueError):
    """An optional package is not installed (a ValueError: the CLI prints one line, exit 2)."""


def need(module: str, what: str):
    """``importlib.import_module(module)`` for ``what`` (e.g. 'reading a URDF').

    Raises MissingExtra naming the extra that installs it (``pip install "wmr-jax[urdf]"``)."""
    top = module.split(".")[0]
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as e:
        if e.name is None or e.name.split(".")[0] != top:
            raise
        extra = EXTRAS.get(top, top)
        raise MissingExtra(
            f"{what} needs the package {top!r}, which is not installed: "
            f'pip install "wmr-jax[{extra}]"'
        ) from None
