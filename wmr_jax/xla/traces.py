"""Traces kept across runs: a jitted function whose traced and lowered program is saved
(``jax.export``) next to the persistent compilation cache, so that a second run of the
same job skips Python tracing and lowering as well as
XLA (docs/performance_log.md#compile-time-and-the-caches).

Off unless ``enable(DIR)`` was called (``wmr_jax.xla.enable_compile_cache`` does it, with
``DIR/traces``), and in a run of several processes (each must run the same program: a
stored program in one and a fresh trace in another could differ).
``reusable(fun, static_argnums=..., static_argnames=...)`` is then a drop-in for
``jax.jit(fun, ...)``: the first call with a given signature exports the program and
stores it; later calls, in this process or another, run the stored program (loaded by
``jax.export.deserialize``, compiled or loaded from the compilation cache).

A stored program is only reused for the same signature: the function's name, the tree
structure of its arguments (with the static fields of their pytrees, e.g. ``Spec``), the
shape, dtype and sharding of every leaf, the static arguments, the JAX and jaxlib
versions, the x64 flag, ``XLA_FLAGS``, the devices, and a hash of the source of
``wmr_jax`` and of the package that defines the function. Anything that fails on the
stored path (an unreadable file, an argument export does not support) falls back to the
plain ``jax.jit`` call, so a stored program can cost time, not a wrong result. Every
entry's tree file carries its key and the SHA-256 of its program: an entry swapped,
moved or half written is a miss (traced again, the entry replaced); its files are read
by ``wmr_jax._files.read_checked`` (no symlink, no FIFO, a size bound).

Nothing read from the store runs code: the program is ``jax.export``'s flatbuffer, and the
output tree is JSON data (``tree_to_data``) whose node types must be classes already
imported (a pytree type is looked up, never imported, and nothing is unpickled). Without
the ``flatbuffers`` package the store cannot serialise a program: ``enable`` then warns
once and leaves it off.
Loop policy is part of the key (``Spec.unroll``, ``Spec.nest_min``); a configuration
object in a tree (a controller) is stored as its ``trace_data()`` and rebuilt as
``type(**data)``.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import os
import sys
import tempfile
import threading
import warnings

import jax
import numpy as np

from wmr_jax._files import read_checked

_DIR: str | None = None
_MISS = threading.Lock()  # guards _MISSING
_MISSING: dict = {}  # signature -> the lock of its trace (one thread traces it, others wait)
_SOURCES: dict[str, str] = {}


_WARNED: list = []


def enable(path: str | None) -> None:
    """Store and reuse traces in ``path`` (None: off); off, with a warning (once), when
    the ``flatbuffers`` package that ``jax.export`` serialises with is missing."""
    global _DIR
    if path is not None:
        try:
            import flatbuffers  # noqa: F401
        except ImportError:
            if not _WARNED:
                _WARNED.append(path)
                warnings.warn(
                    f"stored traces in {path!r} are off: the flatbuffers package is not "
                    "installed (pip install flatbuffers)",
                    RuntimeWarning,
                    stacklevel=2,
                )
            path = None
    if path is not None:
        os.makedirs(path, exist_ok=True)
    _DIR = path


def _source_hash(module: str) -> str:
    """Hash of every .py file of the top-level package of ``module`` and of wmr_jax."""
    top = module.split(".")[0]
    if top not in _SOURCES:
        h = hashlib.sha256()
        for pkg in sorted({top, "wmr_jax"}):
            root = os.path.dirname(os.path.abspath(sys.modules[pkg].__file__))
            for d, dirs, files in sorted(os.walk(root)):
                dirs.sort()
                for f in sorted(files):
                    if f.endswith(".py"):
                        p = os.path.join(d, f)
                        h.update(os.path.relpath(p, root).encode())
                        with open(p, "rb") as fh:
                            h.update(fh.read())
        _SOURCES[top] = h.hexdigest()
    return _SOURCES[top]


def _leaf_spec(x):
    sharding = getattr(x, "sharding", None)
    return (tuple(np.shape(x)), str(jax.numpy.result_type(x)), repr(sharding))


def reusable(fun, *, static_argnums=(), static_argnames=()):
    """``jax.jit(fun, static_argnums, static_argnames)`` whose traces are kept across runs
    while ``enable`` is on (see the module doc)."""
    static_argnums = tuple(static_argnums)
    static_argnames = tuple(static_argnames)
    jitted = jax.jit(fun, static_argnums=static_argnums, static_argnames=static_argnames)
    calls: dict = {}  # signature -> (jitted exported call, output treedef)

    @functools.wraps(fun)
    def call(*args, **kwargs):
        if _DIR is None or jax.process_count() > 1:  # processes must run one program
            return jitted(*args, **kwargs)
        try:
            return _stored_call(fun, calls, static_argnums, static_argnames, args, kwargs)
        except Exception:  # noqa: BLE001 - the plain path re-raises what is the caller's
            return jitted(*args, **kwargs)

    return call


def _split(static_argnums, static_argnames, args, kwargs):
    static = tuple((i, args[i]) for i in static_argnums) + tuple(
        sorted((k, v) for k, v in kwargs.items() if k in static_argnames)
    )
    dyn_args = tuple(a for i, a in enumerate(args) if i not in static_argnums)
    dyn_kwargs = {k: v for k, v in kwargs.items() if k not in static_argnames}
    return static, dyn_args, dyn_kwargs


def _stored_call(fun, calls, static_argnums, static_argnames, args, kwargs):
    static, dyn_args, dyn_kwargs = _split(static_argnums, static_argnames, args, kwargs)
    leaves, treedef = jax.tree_util.tree_flatten((dyn_args, dyn_kwargs))
    specs = tuple(_leaf_spec(x) for x in leaves)
    sig = (treedef, specs, repr(static))
    hit = calls.get(sig)
    if hit is None:
        with _MISS:
            lock = _MISSING.setdefault((id(calls), sig), threading.Lock())
        with lock:  # a second thread with the same signature waits, then finds it
            hit = calls.get(sig)
            if hit is None:
                hit = calls[sig] = _load_or_export(fun, static, treedef, leaves, sig)
    run, out_tree = hit
    return jax.tree_util.tree_unflatten(out_tree, run(*leaves))


def _key(fun, sig) -> str:
    treedef, specs, static = sig
    parts = (
        fun.__module__,
        fun.__qualname__,
        repr(treedef),
        repr(specs),
        static,
        jax.__version__,
        jax.lib.__version__ if hasattr(jax.lib, "__version__") else "",
        str(bool(jax.config.jax_enable_x64)),
        os.environ.get("XLA_FLAGS", ""),
        repr([(d.platform, d.id) for d in jax.devices()]),
        _source_hash(fun.__module__),
    )
    return hashlib.sha256("\x00".join(parts).encode()).hexdigest()[:32]


MAX_PROGRAM_BYTES = 1 << 30  # a stored program's .bin (read with this bound)
MAX_TREE_BYTES = 16 << 20  # its .tree.json


def _read_entry(path: str, key: str):
    """(program, output tree) of the entry ``path`` (.bin and .tree.json): both read by
    ``read_checked`` (never through a link, never waiting on a FIFO, bounded); the tree
    file must carry ``key`` and the SHA-256 of the .bin it goes with, else ValueError
    (an entry moved, swapped or half written is a miss, never another program)."""
    rec = json.loads(read_checked(path + ".tree.json", "stored tree", MAX_TREE_BYTES))
    if not isinstance(rec, dict) or rec.get("key") != key:
        raise ValueError(f"stored trace {path!r} is not the entry of its key")
    blob = read_checked(path + ".bin", "stored program", MAX_PROGRAM_BYTES)
    if rec.get("sha256") != hashlib.sha256(blob).hexdigest():
        raise ValueError(f"stored program {path!r} does not match its checksum")
    out_tree = data_to_tree(rec["tree"])
    return jax.export.deserialize(bytearray(blob)), out_tree


def _load_or_export(fun, static, treedef, leaves, sig):
    key = _key(fun, sig)
    path = os.path.join(_DIR, key)
    try:
        exp, out_tree = _read_entry(path, key)
    except (OSError, ValueError, TypeError, KeyError, RuntimeError, RecursionError):
        exp, out_tree = _export(fun, static, treedef, leaves)  # a miss: replace the entry
        try:
            data = tree_to_data(out_tree)
            stored = data_to_tree(data) == out_tree
        except (ValueError, TypeError, RuntimeError):
            stored = False  # not plain data: this process uses it, no other will
        if stored:
            blob = bytes(exp.serialize())
            rec = {"key": key, "sha256": hashlib.sha256(blob).hexdigest(), "tree": data}
            _write(path + ".bin", blob)
            _write(path + ".tree.json", json.dumps(rec).encode())
    return jax.jit(exp.call), out_tree


# ---------------------------------------------------------- output trees as plain data
def _type_name(t) -> str:
    return f"{t.__module__}:{t.__qualname__}"


def _type_of(name: str):
    """A class already imported (never imports: a stored name cannot load code)."""
    if name == "builtins:NoneType":
        return type(None)
    mod, _, qual = name.partition(":")
    obj = sys.modules[mod] if mod in sys.modules else None
    for part in qual.split("."):
        obj = getattr(obj, part, None)
    if not isinstance(obj, type):
        raise ValueError(f"stored tree names an unknown type {name!r}")
    return obj


def _aux_to_data(a):
    if a is None or isinstance(a, (bool, int, float, str)):
        return a
    if isinstance(a, tuple) and hasattr(a, "_fields"):  # a NamedTuple value (e.g. Spec)
        return {"nt": _type_name(type(a)), "v": [_aux_to_data(x) for x in a]}
    if isinstance(a, (tuple, list)):
        return {type(a).__name__: [_aux_to_data(x) for x in a]}
    if callable(getattr(a, "trace_data", None)):  # configuration (e.g. a controller)
        return {"cfg": _type_name(type(a)), "v": a.trace_data()}
    raise TypeError(f"cannot store {type(a).__name__} in an output tree")


def _data_to_aux(d):
    if not isinstance(d, dict):
        return d
    if "nt" in d:
        cls = _type_of(d["nt"])
        if not (issubclass(cls, tuple) and hasattr(cls, "_fields")):
            raise ValueError(f"stored tree names {d['nt']!r}, not a NamedTuple")
        return cls(*map(_data_to_aux, d["v"]))
    if "cfg" in d:  # cls(**trace_data()) rebuilds an equal configuration object
        cls = _type_of(d["cfg"])
        if not callable(getattr(cls, "trace_data", None)) or not isinstance(d["v"], dict):
            raise ValueError(f"stored tree names {d['cfg']!r}, not a configuration type")
        return cls(**d["v"])
    ((kind, v),) = d.items()
    return {"tuple": tuple, "list": list}[kind](map(_data_to_aux, v))


def tree_to_data(t):
    """A PyTreeDef as JSON data: "*" for a leaf, else [type, aux data, children]."""
    nd = t.node_data()
    if nd is None:
        return "*"
    typ, aux = nd
    return [_type_name(typ), _aux_to_data(aux), [tree_to_data(c) for c in t.children()]]


def data_to_tree(d):
    """The PyTreeDef of ``tree_to_data``'s data (ValueError/TypeError if it is not one; a
    node type must be a registered pytree or a NamedTuple, else JAX's RuntimeError). A
    leafless node whose aux data is a value of its type is a static node
    (``jax.tree_util.register_static``, e.g. ``Spec``): rebuilt from that value."""
    if d == "*":
        return jax.tree_util.tree_structure(0)
    typ, aux, children = d
    kids = [data_to_tree(c) for c in children]
    nd = (_type_of(typ), _data_to_aux(aux))
    if issubclass(nd[0], tuple) and hasattr(nd[0], "_fields"):  # a NamedTuple type
        return _namedtuple_node(typ, nd, kids)
    return jax.tree_util.PyTreeDef.from_node_data_and_children(
        jax.tree_util.default_registry, nd, kids
    )


def _namedtuple_node(typ, nd, kids):
    """A NamedTuple node: static (``register_static``: no children, the aux data a value
    of the type, rebuilt from it) or plain (no aux data, one child per field); anything
    else is a tree stored by another version of the type (ValueError)."""
    cls, aux = nd
    if _is_static(cls):
        if not kids and isinstance(aux, cls):
            t = jax.tree_util.tree_structure(aux)
            if t.node_data() == nd:
                return t
    elif aux is None and len(kids) == len(cls._fields):
        return jax.tree_util.PyTreeDef.from_node_data_and_children(
            jax.tree_util.default_registry, nd, kids
        )
    raise ValueError(f"stored tree does not fit {typ!r} (another version of the type)")


def _is_static(cls) -> bool:
    """Whether the NamedTuple type ``cls`` is registered with ``register_static``."""
    probe = tuple.__new__(cls, (None,) * len(cls._fields))  # no __new__: no checks run
    return isinstance(jax.tree_util.tree_structure(probe).node_data()[1], cls)


def _export(fun, static, treedef, leaves):
    out_tree = []

    def flat(*ls):
        dyn_args, dyn_kwargs = jax.tree_util.tree_unflatten(treedef, ls)
        args, it = [], iter(dyn_args)
        pos = dict(s for s in static if isinstance(s[0], int))
        for i in range(len(dyn_args) + len(pos)):
            args.append(pos[i] if i in pos else next(it))
        kw = dict(dyn_kwargs, **{k: v for k, v in static if isinstance(k, str)})
        outs, tree = jax.tree_util.tree_flatten(fun(*args, **kw))
        out_tree.append(tree)
        return outs

    exp = jax.export.export(jax.jit(flat))(*leaves)
    return exp, out_tree[0]


def _write(path: str, data: bytes) -> None:
    """Write to a new temporary file (``O_EXCL``: never through a planted name), then
    rename it over ``path``."""
    d, base = os.path.split(path)
    fd, tmp = tempfile.mkstemp(dir=d, prefix=base + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
