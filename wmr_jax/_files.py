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


class _DuplicateKey(ValueError):
    pass


def _unique(pairs):
    d = {}
    for k, v in pairs:
        if k in d:
            raise _DuplicateKey(f"the key {k!r} appears twice")
        d[k] = v
    return d


def _loads(text):
    return json.loads(text, object_pairs_hook=_unique)


def read_json(path, what: str = "file"):
    """Parse a JSON file; every failure (a key given twice included: JSON would keep
    the last silently) is a ValueError naming ``what`` and the file."""
    return _parse(path, what, "JSON", _loads, (json.JSONDecodeError, _DuplicateKey))


def read_toml(path, what: str = "file") -> dict:
    """Parse a TOML file; every failure is a ValueError naming ``what`` and the file."""
    return _parse(path, what, "TOML", tomllib.loads, tomllib.TOMLDecodeError)
