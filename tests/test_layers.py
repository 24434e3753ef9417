"""The architecture as a test: imports go one way through the layers, with no cycles.

    wmr_jax._util/_files/xla  <  wmr_jax.model  <  wmr_jax.paths, wmr_jax.controllers
      <  wmr_jax.simulation  <  wmr_jax.io  <  wmr_jax (its __init__)
      <  tuning.store  <  tuning.studies  <  tuning.tuners  <  tuning.autotune/report
      <  tuning.reproduce  <  tuning.cli

A module may import from its own layer or any layer to its left, never to its right
(function-level imports included), and the module import graph has no cycle."""

import ast
import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LAYERS = [
    ("wmr_jax._util", "wmr_jax._files", "wmr_jax.xla"),
    ("wmr_jax.model",),
    ("wmr_jax.paths", "wmr_jax.controllers"),
    ("wmr_jax.simulation",),
    ("wmr_jax.io",),
    ("=wmr_jax",),  # the package's __init__: the public names
    ("tuning.store",),
    ("tuning.studies",),
    ("tuning.tuners",),
    ("tuning.autotune", "tuning.report", "tuning.scheduled"),
    ("tuning.reproduce",),
    ("tuning.cli", "tuning.__main__"),
]


def _modules():
    out = {}
    for pkg in ("wmr_jax", "tuning"):
        for d, _, files in os.walk(os.path.join(ROOT, pkg)):
            for f in files:
                if f.endswith(".py"):
                    rel = os.path.relpath(os.path.join(d, f), ROOT)[:-3].replace(os.sep, ".")
                    out[rel.removesuffix(".__init__")] = os.path.join(d, f)
    return out


def _from_module(base, node):
    """The absolute module of ``from ... import`` ``node`` in a module whose package is
    ``base`` (relative imports resolved)."""
    if not node.level:
        return node.module or ""
    parts = base.split(".")
    root = ".".join(parts[: len(parts) - node.level + 1])
    return f"{root}.{node.module}" if node.module else root


def _imports(name, path, is_pkg):
    tree = ast.parse(open(path, encoding="utf-8").read())
    base = name if is_pkg else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            mod = _from_module(base, node)
            subs = {f"{mod}.{a.name}" for a in node.names}  # 'from pkg import module'
            found |= subs
            if not all(m in MODS for m in subs):  # names of the module itself
                found.add(mod)
    return {m for m in found if m and m.split(".")[0] in ("wmr_jax", "tuning")}


def _layer(mod):
    for i, prefixes in enumerate(LAYERS):
        for p in prefixes:
            if mod == p.lstrip("=") or (not p.startswith("=") and mod.startswith(p + ".")):
                return i
    return None  # tuning/__init__ (lazy names only)


MODS = _modules()
GRAPH = {
    m: {i for i in _imports(m, p, p.endswith("__init__.py")) if i in MODS} for m, p in MODS.items()
}


def test_every_module_has_a_layer():
    assert [m for m in MODS if _layer(m) is None] == ["tuning"]


def test_no_upward_import():
    """Every module imports from its own layer or below: all offenders at once."""
    bad = []
    for mod in sorted(MODS):
        me = _layer(mod)
        if me is None:
            continue
        up = sorted(i for i in GRAPH[mod] if _layer(i) is not None and _layer(i) > me)
        if up:
            bad.append(f"{mod} (layer {me}) imports from higher layers: {up}")
        if mod.startswith("wmr_jax") and any(i.startswith("tuning") for i in GRAPH[mod]):
            bad.append(f"{mod} imports tuning")
        # inside wmr_jax only the package __init__ (the public names) is above its layers
        if mod.startswith("wmr_jax.") and "wmr_jax" in GRAPH[mod]:
            bad.append(f"{mod} imports the package's __init__")
    assert not bad, "\n".join(bad)


def test_no_import_cycle():
    state, stack = {}, []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for n in sorted(GRAPH[m]):
            if n == m or (n in MODS and MODS[n].endswith("__init__.py") and m.startswith(n + ".")):
                continue  # a module importing its own package's __init__ is not a cycle
            if state.get(n) == 1:
                raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(n) :] + [n]))
            if n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(MODS):
        if m not in state:
            visit(m)


def test_the_check_can_fail(tmp_path):
    """The walker sees a function-level upward import (guard against a vacuous test)."""
    p = tmp_path / "m.py"
    p.write_text("def f():\n    from tuning.cli import main\n")
    assert "tuning.cli" in _imports("tuning.studies.m", str(p), False)


def test_every_import_of_the_packages_resolves():
    """Each ``from X import`` of wmr_jax or tuning (function-level included) names a module
    that exists: a module moved without its relative imports fails here, not at run time."""
    missing = []
    for mod, path in sorted(MODS.items()):
        tree = ast.parse(open(path, encoding="utf-8").read())
        base = mod if path.endswith("__init__.py") else mod.rpartition(".")[0]
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                target = _from_module(base, node)
                if target.split(".")[0] in ("wmr_jax", "tuning") and target not in MODS:
                    missing.append(f"{mod}: from {target} import ...")
    assert not missing, "\n".join(missing)
