"""Size limits of the code (issue 12): no module of wmr_jax/ or tuning/ over 400 lines, and
no function over 60 lines unless its docstring says why, with the fixed marker
"Over 60 lines" followed by the reason (e.g. "Over 60 lines: one table of the paper's
constants, read best whole."). And one pytree mechanism (issue 24): every pytree of wmr_jax/
and tuning/ is a typing.NamedTuple, and static values live in NamedTuples registered with
``jax.tree_util.register_static``; no other registration (register_dataclass,
register_pytree_node, ...), so no dataclass is a pytree."""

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


# ------------------------------------------------------------- one pytree mechanism
FORBIDDEN_REGISTRATIONS = (
    "register_dataclass",
    "register_pytree_node",
    "register_pytree_node_class",
    "register_pytree_with_keys",
    "register_pytree_with_keys_class",
)


def _name(node) -> str:
    return node.id if isinstance(node, ast.Name) else getattr(node, "attr", "")


def pytree_violations(source: str) -> list[tuple[int, str]]:
    """(line, what) for each pytree registration other than ``register_static`` of a
    NamedTuple class of the module (``class C(NamedTuple)``, or a subclass of one)."""
    tree = ast.parse(source)
    classes = {n.name: n for n in ast.walk(tree) if isinstance(n, ast.ClassDef)}

    def is_namedtuple(name, seen=()):
        c = classes.get(name)
        if c is None or name in seen:
            return False
        return any(
            _name(b) == "NamedTuple" or is_namedtuple(_name(b), seen + (name,)) for b in c.bases
        )

    out = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.Name, ast.Attribute)) and _name(node) in FORBIDDEN_REGISTRATIONS:
            out.append((node.lineno, _name(node)))
        if isinstance(node, ast.alias) and node.name in FORBIDDEN_REGISTRATIONS:  # an import
            out.append((node.lineno, node.name))
        targets = []
        if isinstance(node, ast.Call) and _name(node.func) == "register_static":
            targets = [_name(a) for a in node.args]
        if isinstance(node, ast.ClassDef):
            if any(_name(d) == "register_static" for d in node.decorator_list):
                targets = [node.name]
        for t in targets:
            if not is_namedtuple(t):
                out.append((node.lineno, f"register_static of {t or '?'}, not a NamedTuple"))
    return sorted(set(out))


def test_pytrees_are_namedtuples():
    """No registration but ``register_static`` of a NamedTuple in wmr_jax/ or tuning/: all
    pytrees are NamedTuples, static values go through register_static NamedTuples, and a
    dataclass (a configuration record) is never a pytree."""
    offenders = [
        f"{path}:{line}: {what}"
        for path in MODULES
        for line, what in pytree_violations(_read(path))
    ]
    assert not offenders, "\n".join(offenders)


def test_the_pytree_check_can_fail():
    assert pytree_violations("import jax\njax.tree_util.register_dataclass(C, [], [])\n") == [
        (2, "register_dataclass")
    ]
    assert pytree_violations("from jax.tree_util import register_pytree_node as r\n") == [
        (1, "register_pytree_node")
    ]
    assert pytree_violations("from jax import tree_util\ntree_util.register_pytree_node(C)\n")
    dc = "import dataclasses\n@dataclasses.dataclass\nclass C:\n    x: int = 0\n"
    assert pytree_violations(dc + "jax.tree_util.register_static(C)\n") == [
        (5, "register_static of C, not a NamedTuple")
    ]
    nt = "class A(NamedTuple):\n    x: int = 0\nclass B(A):\n    pass\n"
    assert pytree_violations(nt + "jax.tree_util.register_static(B)\n") == []
