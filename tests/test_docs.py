"""The API reference (mkdocs.yml, docs/api/): every public class and function that its
pages render has a docstring, and every page is in the site's navigation.

mkdocstrings leaves an object without a docstring out of the page, so a missing docstring
is a silent hole in the reference, not a build warning; this test makes it an error. The
build itself (``python -m mkdocs build --strict``) runs in .ci/run.
"""

from __future__ import annotations

import importlib
import inspect
import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
API = ROOT / "docs" / "api"
# the modules the reference must cover (issue 35)
REQUIRED = {
    "wmr_jax",
    "wmr_jax.controllers",
    "wmr_jax.model.quantity",
    "wmr_jax.model.distributions",
    "wmr_jax.model.robot",
    "wmr_jax.io",
    "tuning",
    "tuning.tuners",
    "tuning.autotune.tune",
    "tuning.autotune.Search",
    "tuning.autotune.RunOptions",
    "tuning.tuners.scenarios.Scenarios",
    "tuning.tuners.base.Stopping",
}


def _targets() -> list[str]:
    """The dotted paths of the ``::: path`` directives of docs/api/*.md."""
    out = []
    for page in sorted(API.glob("*.md")):
        out += re.findall(r"^::: *([\w.]+)", page.read_text(), flags=re.M)
    return out


def _resolve(path: str):
    """The module or object named by a dotted path (the longest importable prefix)."""
    parts = path.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ModuleNotFoundError:
            continue
        for name in parts[i:]:
            obj = getattr(obj, name)
        return obj
    raise ModuleNotFoundError(path)


def _documentable(obj) -> bool:
    return inspect.isclass(obj) or inspect.isfunction(obj) or hasattr(obj, "__wrapped__")


def _members(module) -> dict:
    """What the page of ``module`` renders: ``__all__``, else its public classes and
    functions defined in it or in its own submodules (mkdocstrings' rule)."""
    names = getattr(module, "__all__", None)
    if names is not None:
        return {n: getattr(module, n) for n in names}
    prefix = module.__name__
    return {
        n: o
        for n, o in vars(module).items()
        if not n.startswith("_")
        and _documentable(o)
        and (o.__module__ == prefix or o.__module__.startswith(prefix + "."))
    }


def _has_doc(obj) -> bool:
    """An own docstring (a NamedTuple's generated 'Name(fields)' one does not count)."""
    doc = obj.__dict__.get("__doc__") if inspect.isclass(obj) else obj.__doc__
    if not doc or not doc.strip():
        return False
    return not (inspect.isclass(obj) and doc.startswith(obj.__name__ + "("))


def _undocumented(name: str, obj) -> list[str]:
    """``name`` and its public methods and properties that have no docstring (an
    override may inherit its contract from the base class's)."""
    if not _documentable(obj):
        return []
    out = [] if _has_doc(obj) else [name]
    if inspect.isclass(obj):
        for k, v in vars(obj).items():
            f = getattr(v, "__func__", v.fget if isinstance(v, property) else v)
            if k.startswith("_") or not inspect.isfunction(f):
                continue
            if not (inspect.getdoc(getattr(obj, k)) or "").strip():
                out.append(f"{name}.{k}")
    return out


def test_the_pages_cover_the_api():
    assert REQUIRED <= set(_targets()), sorted(REQUIRED - set(_targets()))


@pytest.mark.parametrize("target", _targets())
def test_every_rendered_object_has_a_docstring(target):
    obj = _resolve(target)
    if inspect.ismodule(obj):
        assert (obj.__doc__ or "").strip(), f"module {target} has no docstring"
        members = _members(obj)
        assert members, f"{target}: the page would render nothing"
    else:
        members = {target: obj}
    missing = [m for n, o in members.items() for m in _undocumented(f"{target}.{n}", o)]
    if not inspect.ismodule(obj):
        missing = [m.removeprefix(f"{target}.") for m in missing]
    assert not missing, f"no docstring (so not in the API reference): {', '.join(missing)}"


def test_every_page_is_in_the_navigation():
    yaml = pytest.importorskip("yaml")
    nav = yaml.safe_load((ROOT / "mkdocs.yml").read_text())["nav"]

    def pages(node):
        if isinstance(node, str):
            return [node]
        items = node.values() if isinstance(node, dict) else node
        return [p for item in items for p in pages(item)]

    listed = set(pages(nav))
    docs = ROOT / "docs"
    on_disk = {p.relative_to(docs).as_posix() for p in docs.rglob("*.md")}
    assert on_disk - listed == set(), f"pages missing from mkdocs.yml nav: {on_disk - listed}"
    assert listed - on_disk == set(), f"nav entries with no page: {listed - on_disk}"
