"""Reading user files: every failure is a ValueError naming what was read and the file.

Standard library only, so that any module (the robot-file reader included) can use it
without importing the rest of the package."""

from __future__ import annotations

import json
import tomllib


def read_text(path, what: str, encoding: str = "utf-8") -> str:
    """A text file's contents; a missing/unreadable file or bad UTF-8 is a ValueError
    naming ``what`` and the file (``encoding='utf-8-sig'`` also drops a byte-order mark)."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as e:
        raise ValueError(f"cannot read {what} {str(path)!r}: {e.strerror}") from None
    try:
        return data.decode(encoding)
    except UnicodeDecodeError as e:
        raise ValueError(f"{what} {str(path)!r} is not UTF-8 text (byte {e.start})") from None


def _parse(path, what: str, fmt: str, loads, error):
    """``loads`` of a text file; ``error`` (the parser's exception) and too deep nesting
    become a ValueError saying the file is not valid ``fmt``."""
    text = read_text(path, what)
    try:
        return loads(text)
    except error as e:
        raise ValueError(f"{what} {str(path)!r} is not valid {fmt} ({e})") from None
    except RecursionError:
        raise ValueError(f"{what} {str(path)!r} is not valid {fmt} (nested too deeply)") from None


def read_json(path, what: str = "file"):
    """Parse a JSON file; every failure is a ValueError naming ``what`` and the file."""
    return _parse(path, what, "JSON", json.loads, json.JSONDecodeError)


def read_toml(path, what: str = "file") -> dict:
    """Parse a TOML file; every failure is a ValueError naming ``what`` and the file."""
    return _parse(path, what, "TOML", tomllib.loads, tomllib.TOMLDecodeError)
