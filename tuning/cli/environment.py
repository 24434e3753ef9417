"""The environment checked before JAX starts, each failure one line naming the variable:
``JAX_ENABLE_X64`` (before JAX is imported: JAX raises on a bad value at import),
``WMR_COMPILE_CACHE``, ``WMR_COMPILE_CACHE_MAX_MB``, ``WMR_JAX_NO_XLA_FLAGS``,
``JAX_PLATFORMS`` (a platform JAX does not know, or one without its plugin, would fail
deep inside JAX with a long traceback) and ``XLA_FLAGS`` (a flag XLA does not know, or a
bad value of one, aborts the process: XLA's own log line and flag list, no Python error
at all; probed once in a subprocess). ``backend_error`` turns what is left, JAX's
failure to start its backend, into the same one line."""

from __future__ import annotations

import os
import pkgutil
import re
import shlex
import subprocess
import sys

# platform -> the installed module a JAX backend for it needs (a regular expression)
PLUGINS = {
    "cuda": r"jax_cuda\d+_plugin|jax_cuda_plugin",
    "gpu": r"jax_cuda\d+_plugin|jax_rocm\d+_plugin|jax_cuda_plugin",
    "rocm": r"jax_rocm\d+_plugin",
    "tpu": r"libtpu",
}
# XLA flags this project sets or documents: accepted without starting a probe
# (a value XLA accepts, checked here; any other value is probed)
KNOWN_XLA_FLAGS = {
    "xla_force_host_platform_device_count": lambda v: bool(v and re.fullmatch(r"[1-9]\d{0,5}", v)),
    "xla_cpu_use_fusion_emitters": lambda v: v in (None, "true", "false"),
    "xla_cpu_enable_xprof_traceme": lambda v: v in (None, "true", "false"),
}
_PROBED: dict = {}


class EnvError(ValueError):
    pass


def _modules() -> list[str]:
    names = [m.name for m in pkgutil.iter_modules()]
    try:
        import jax_plugins

        names += [m.name for m in pkgutil.iter_modules(jax_plugins.__path__)]
    except ImportError:
        pass
    return names


TRUTH = ("y", "yes", "t", "true", "on", "1", "n", "no", "f", "false", "off", "0")  # JAX's


def _known_platforms() -> set:
    """The platform names this JAX can start (its registered backends, and the aliases
    of ``PLUGINS``)."""
    names = {"cpu", *PLUGINS}
    try:
        from jax._src import xla_bridge

        names |= set(xla_bridge._backend_factories)
    except (ImportError, AttributeError):  # another JAX layout: JAX judges the name itself
        return set()
    return names


def check_platforms(value: str) -> None:
    """Refuse a JAX_PLATFORMS entry JAX does not know, or whose backend plugin is not
    installed."""
    mods, known = None, _known_platforms()
    for name in (p.strip().lower() for p in value.split(",")):
        if not name:
            continue
        if known and name not in known:
            raise EnvError(
                f"JAX_PLATFORMS={value!r}: {name!r} is not a platform JAX knows "
                f"({', '.join(sorted(known))}); unset it to run on the CPU"
            )
        if name not in PLUGINS:
            continue  # cpu, or a platform JAX has a backend for
        mods = _modules() if mods is None else mods
        if not any(re.fullmatch(PLUGINS[name], m) for m in mods):
            raise EnvError(
                f"JAX_PLATFORMS={value!r}: no {name} backend is installed on this "
                "machine; unset JAX_PLATFORMS (or set it to cpu) to run on the CPU"
            )


def _jax_started() -> bool:
    jax = sys.modules.get("jax")
    bridge = getattr(getattr(jax, "_src", None), "xla_bridge", None)
    return bool(getattr(bridge, "_backends", None))


def check_xla_flags(value: str) -> None:
    """Refuse XLA_FLAGS that XLA would abort on: a token that is not --name[=value], or
    (probed once in a subprocess, when a flag is not one this project uses) a flag XLA
    does not know. Nothing to check once JAX has started: XLA read its flags then."""
    try:
        tokens = shlex.split(value)
    except ValueError as e:
        raise EnvError(f"XLA_FLAGS={value!r} cannot be split into flags ({e})") from None
    unchecked = False
    for tok in tokens:
        m = re.fullmatch(r"--?([A-Za-z0-9_]+)(?:=(.*))?", tok)
        if not m:
            raise EnvError(f"XLA_FLAGS: {tok!r} is not a flag (--name=value)")
        ok = KNOWN_XLA_FLAGS.get(m.group(1))
        unchecked |= ok is None or not ok(m.group(2))
    if not unchecked or _jax_started():
        return
    if value not in _PROBED:
        env = dict(os.environ, XLA_FLAGS=value, JAX_PLATFORMS="cpu")
        code = "import jax; jax.devices()"
        r = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300
        )
        _PROBED[value] = None if r.returncode == 0 else _xla_complaint(r.stderr)
    if _PROBED[value] is not None:
        raise EnvError(f"XLA_FLAGS={value!r}: XLA refuses it ({_PROBED[value]})")


def _xla_complaint(stderr: str) -> str:
    """XLA's first log line about a flag (``E1222 11:27:25 ... ] Couldn't interpret value
    abc for flag ...``, ``Unknown flag in XLA_FLAGS: ...``), without its prefix; else the
    last log line, else the end of the output."""
    logs = re.findall(r"^[EFW]\d{4} [^\]\n]*\] (.*)$", stderr, flags=re.M)
    about = [m for m in logs if "flag" in m.lower() and "Flags::Parse" not in m]
    if about or logs:
        return (about or logs)[0].strip()
    return " ".join(stderr.split())[-200:]


def check_before_jax(environ=os.environ) -> None:
    """What must be checked before JAX is imported: JAX_ENABLE_X64 (JAX's truth values)."""
    v = environ.get("JAX_ENABLE_X64")
    if v is not None and v.strip().lower() not in TRUTH:
        raise EnvError(
            f"JAX_ENABLE_X64={v!r} must be 1 or 0 (true/false, yes/no, on/off); unset it "
            "for float32"
        )


def check_wmr(environ=os.environ) -> None:
    """WMR_JAX_NO_XLA_FLAGS (a truth value), WMR_COMPILE_CACHE (off, or a folder path that
    is not a file) and WMR_COMPILE_CACHE_MAX_MB (``compile_cache_setting``)."""
    from wmr_jax.xla import compile_cache_setting

    v = environ.get("WMR_JAX_NO_XLA_FLAGS")
    if v is not None and v.strip().lower() not in ("", *TRUTH):
        raise EnvError(f"WMR_JAX_NO_XLA_FLAGS={v!r} must be 1 or 0 (or unset)")
    path, _ = compile_cache_setting(environ)
    if path is not None and os.path.exists(path) and not os.path.isdir(path):
        raise EnvError(f"WMR_COMPILE_CACHE={path!r} is not a folder (give a folder, or off)")


def check() -> None:
    check_before_jax()
    check_wmr()
    check_platforms(os.environ.get("JAX_PLATFORMS", ""))
    check_xla_flags(os.environ.get("XLA_FLAGS", ""))


def backend_error(e: BaseException) -> str | None:
    """One line naming the variables for JAX's failure to start its backend (a
    RuntimeError 'Unable to initialize backend ...'), else None (not a backend error)."""
    text = str(e).strip()
    if not isinstance(e, RuntimeError) or "Unable to initialize backend" not in text:
        return None
    names = [f"{k}={os.environ[k]!r}" for k in ("JAX_PLATFORMS", "XLA_FLAGS") if os.environ.get(k)]
    first = text.splitlines()[0] if text else type(e).__name__
    return f"{' and '.join(names) or 'the environment'}: JAX cannot start its backend ({first})"
