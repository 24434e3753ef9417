"""Size limits of the code (issue 12): no module of wmr_jax/ or tuning/ over 400 lines, and
no function over 60 lines unless its docstring says why, with the fixed marker
"Over 60 lines" followed by the reason (e.g. "Over 60 lines: one table of the paper's
constants, read best whole.")."""

from __future__ import annotations

import ast
import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGES = ("wmr_jax", "tuning")
MAX_MODULE = 400  # lines
MAX_FUNCTION = 60  # lines, from `def` to the function's last line
MARKER = "Over 60 lines"


def _modules():
    for pkg in PACKAGES:
        for d, _, files in os.walk(os.path.join(ROOT, pkg)):
            for f in sorted(files):
                if f.endswith(".py"):
                    yield os.path.relpath(os.path.join(d, f), ROOT)


def long_functions(source: str, limit: int = MAX_FUNCTION) -> list[tuple[str, int, int]]:
    """(name, first line, length) of every function (nested ones too) over ``limit`` lines
    whose docstring lacks ``MARKER``."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            n = node.end_lineno - node.lineno + 1
            if n > limit and MARKER not in (ast.get_docstring(node) or ""):
                out.append((node.name, node.lineno, n))
    return out


def _read(path):
    with open(os.path.join(ROOT, path), encoding="utf-8") as f:
        return f.read()


MODULES = sorted(_modules())


def test_the_walk_finds_the_packages():
    assert len(MODULES) > 50 and "wmr_jax/__init__.py" in MODULES


def test_module_and_function_sizes():
    """Every module at most MAX_MODULE lines and every function at most MAX_FUNCTION
    lines (or marked with its reason): all offenders reported at once."""
    offenders = []
    for path in MODULES:
        src = _read(path)
        n = len(src.splitlines())
        if n > MAX_MODULE:
            offenders.append(f"{path}: {n} lines (at most {MAX_MODULE})")
        offenders += [
            f"{path}: {name} (line {line}, {k} lines) over {MAX_FUNCTION} lines without "
            f"'{MARKER}' in its docstring"
            for name, line, k in long_functions(src)
        ]
    assert not offenders, "\n".join(offenders)


def test_the_function_check_can_fail():
    body = "\n".join(f"    x{i} = {i}" for i in range(61))
    assert long_functions(f"def f():\n{body}\n") == [("f", 1, 62)]
    marked = f'def f():\n    """{MARKER}: a reason."""\n{body}\n'
    assert long_functions(marked) == []
    assert long_functions("def g():\n    return 1\n") == []
