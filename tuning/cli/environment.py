"""JAX_PLATFORMS and XLA_FLAGS checked before JAX starts: a platform without its plugin
would fail deep inside JAX with a long traceback, and a flag XLA does not know aborts the
process (XLA's own ``F...`` log line, no Python error at all)."""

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
KNOWN_XLA_FLAGS = {
    "xla_force_host_platform_device_count",
    "xla_cpu_use_fusion_emitters",
    "xla_cpu_enable_xprof_traceme",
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


def check_platforms(value: str) -> None:
    """Refuse a JAX_PLATFORMS entry whose backend plugin is not installed."""
    mods = None
    for name in (p.strip().lower() for p in value.split(",")):
        if name not in PLUGINS:
            continue  # cpu, or a platform JAX itself will judge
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
    names = []
    for tok in tokens:
        m = re.fullmatch(r"--?([A-Za-z0-9_]+)(=.*)?", tok)
        if not m:
            raise EnvError(f"XLA_FLAGS: {tok!r} is not a flag (--name=value)")
        names.append(m.group(1))
    if not set(names) - KNOWN_XLA_FLAGS or _jax_started():
        return
    if value not in _PROBED:
        env = dict(os.environ, XLA_FLAGS=value, JAX_PLATFORMS="cpu")
        code = "import jax; jax.devices()"
        r = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300
        )
        bad = [ln for ln in r.stderr.splitlines() if "flag" in ln.lower()]
        tail = bad[-1] if bad else " ".join(r.stderr.split())[-200:]
        _PROBED[value] = None if r.returncode == 0 else tail
    if _PROBED[value] is not None:
        msg = _PROBED[value].split("]", 1)[-1].strip()
        raise EnvError(f"XLA_FLAGS={value!r}: XLA refuses it ({msg})")


def check() -> None:
    check_platforms(os.environ.get("JAX_PLATFORMS", ""))
    check_xla_flags(os.environ.get("XLA_FLAGS", ""))
