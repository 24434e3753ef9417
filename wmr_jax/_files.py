"""Reading user files: every failure is a ValueError naming what was read and the file.

Standard library only, so that any module (the robot-file reader included) can use it
without importing the rest of the package."""

from __future__ import annotations

import json
import tomllib


def _read_text(path, what: str) -> str:
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as e:
        raise ValueError(f"cannot read {what} {str(path)!r}: {e.strerror}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ValueError(f"{what} {str(path)!r} is not UTF-8 text (byte {e.start})") from None


def read_json(path, what: str = "file"):
    """Parse a JSON file; every failure is a ValueError naming ``what`` and the file."""
    text = _read_text(path, what)
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"{what} {str(path)!r} is not valid JSON ({e})") from None
    except RecursionError:
        raise ValueError(f"{what} {str(path)!r} is not valid JSON (nested too deeply)") from None


def read_toml(path, what: str = "file") -> dict:
    """Parse a TOML file; every failure is a ValueError naming ``what`` and the file."""
    text = _read_text(path, what)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{what} {str(path)!r} is not valid TOML ({e})") from None
    except RecursionError:
        raise ValueError(f"{what} {str(path)!r} is not valid TOML (nested too deeply)") from None
