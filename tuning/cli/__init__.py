"""The ``wmr`` command. Each subcommand lives in ``tuning/cli/<name>.py`` and
provides ``add_parser(subparsers)`` and ``run(args) -> int``.

Errors in user input (ValueError, OSError) become one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

COMMANDS = {
    "simulate": "tuning.cli.simulate",
    "reproduce": "tuning.cli.reproduce",
    "tune": "tuning.cli.tune",
    "montecarlo": "tuning.cli.montecarlo",
    "check-tdc": "tuning.cli.check_tdc",
    "export": "tuning.cli.export",
    "stress": "tuning.cli.stress",
    "import": "tuning.cli.imports",
}


class UsageError(Exception):
    pass


class _Help(argparse.HelpFormatter):
    """Every option's help states its default: the text's own "(default: ...)" where it
    explains one, else "(default: X)" added for a default that is not None or False."""

    def _get_help_string(self, action):
        h = action.help or ""
        if h == argparse.SUPPRESS or "default" in h or not action.option_strings:
            return h
        if action.default is None or action.default is False or action.default == argparse.SUPPRESS:
            return h  # (identity: a default of 0 is stated)
        return h + " (default: %(default)s)"


class _Parser(argparse.ArgumentParser):
    """argparse that reports errors in one line and exits 2 (no usage dump), with the
    defaults in the help (``_Help``), no prefix abbreviations (``--check`` is never read
    as ``--checkpoint-every``) and "did you mean" for a mistyped flag."""

    def __init__(self, *a, **kw):
        kw.setdefault("formatter_class", _Help)
        kw.setdefault("allow_abbrev", False)
        super().__init__(*a, **kw)

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}{self._did_you_mean(message)}\n")

    def _did_you_mean(self, message: str) -> str:
        """'; did you mean --x?' for the first unrecognised flag close to a known one."""
        import difflib

        if not message.startswith("unrecognized arguments:"):
            return ""
        parsers = [self]
        for a in self._actions:  # the subcommand named on the command line
            if isinstance(a, argparse._SubParsersAction):
                named = [p for name, p in a.choices.items() if name in sys.argv[1:]]
                parsers += named or list(a.choices.values())
        known = [s for p in parsers for a in p._actions for s in a.option_strings if s != "--help"]
        for word in message.split(":", 1)[1].split():
            flag = word.split("=", 1)[0]
            near = difflib.get_close_matches(flag, known, n=2, cutoff=0.6)
            if flag.startswith("--") and near:
                return f"; did you mean {' or '.join(near)}?"
        return ""


def build_parser():
    from wmr_jax import __version__

    parser = _Parser(prog="wmr", description="wmr-jax: differentiable WMR simulator and gain tuner")
    parser.add_argument("--version", action="version", version=f"wmr-jax {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for _name, modname in COMMANDS.items():
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as e:
            if e.name == modname:
                continue  # command not installed in this build
            raise
        mod.add_parser(sub)
    return parser


def set_precision(dtype: str | None) -> None:
    """Select float32/float64 before any JAX array is created."""
    if dtype is None:
        return
    import jax

    if dtype not in ("float32", "float64"):
        raise ValueError(f"--dtype must be float32 or float64, got {dtype!r}")
    jax.config.update("jax_enable_x64", dtype == "float64")


def _compile_cache() -> str | None:
    """The persistent compilation cache, on by default in the user's cache directory
    (``wmr_jax.xla.compile_cache_setting``: WMR_COMPILE_CACHE=DIR elsewhere, =0 or off
    for none; docs/tuning.md, "Compilation cache")."""
    from wmr_jax.xla import compile_cache_setting, enable_compile_cache

    path, max_bytes = compile_cache_setting(os.environ)
    return None if path is None else enable_compile_cache(path, max_bytes=max_bytes)


def _parser_or_exit():
    """``build_parser()`` after the checks JAX's import needs (JAX_ENABLE_X64 and JAX's
    other truth-valued variables, which it reads at import): a bad value is one line and
    exit 2."""
    from .environment import check_before_jax

    try:
        check_before_jax()
        return build_parser()
    except ValueError as e:  # jax: "invalid truth value ... for environment 'JAX_...'"
        print(f"wmr: error: {str(e).strip().splitlines()[0]}", file=sys.stderr)
        sys.exit(2)


# commands that run long: a heartbeat on stderr when it is not a terminal (unless
# --no-progress), so a log is never silent for 10 s (tuning/store/heartbeat.py)
HEARTBEAT = ("tune", "stress", "montecarlo", "reproduce", "check-tdc")


def _heartbeat(args, own_command_line: bool):
    """The heartbeat of a long command; the silence before ``main`` counts (the process's
    age) only when this is the process's own command line, not a call of ``main(argv)``
    from a longer-running program (an API user, the tests)."""
    import contextlib

    from tuning.store.heartbeat import Heartbeat, process_age

    quiet = getattr(args, "no_progress", False)
    tty = hasattr(sys.stderr, "isatty") and sys.stderr.isatty()
    if args.command not in HEARTBEAT or quiet or tty:
        return contextlib.nullcontext()
    return Heartbeat(f"wmr {args.command}", age=process_age() if own_command_line else 0.0)


def main(argv=None) -> int:
    parser = _parser_or_exit()
    args = parser.parse_args(argv)
    args._argv = sys.argv[1:] if argv is None else list(argv)  # re-run by cli/distributed.py
    with _heartbeat(args, own_command_line=argv is None):
        return _run(args)


def _run(args) -> int:
    try:
        from .environment import check as check_environment

        check_environment()  # JAX_PLATFORMS, XLA_FLAGS: before JAX starts
        set_precision(getattr(args, "dtype", None))
        _compile_cache()
        return int(args.func(args) or 0)
    except (ValueError, OSError, UsageError) as e:
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        print(f"wmr {args.command}: error: {msg}", file=sys.stderr)
        return 2
    except RuntimeError as e:
        from .environment import backend_error

        msg = backend_error(e)
        if msg is None:
            raise
        print(f"wmr {args.command}: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"wmr {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
