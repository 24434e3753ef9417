"""The CLI's help (issue 27 item 6): every option of every subcommand has help text that
states its default, one name per concept across subcommands, and --help runs."""

from __future__ import annotations

import argparse

import pytest

from tuning import cli


def _subparsers():
    parser = cli.build_parser()
    act = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return parser, act.choices


def _options(p):
    return [
        a
        for a in p._actions
        if a.option_strings and not isinstance(a, (argparse._HelpAction, argparse._VersionAction))
    ]


def test_every_option_has_help_that_states_its_default():
    parser, subs = _subparsers()
    missing, no_default = [], []
    for name, p in subs.items():
        fmt = p._get_formatter()
        for a in _options(p):
            if a.help == argparse.SUPPRESS:  # a hidden alias of a documented option
                continue
            flag = max(a.option_strings, key=len)
            if not (a.help or "").strip():
                missing.append(f"{name} {flag}")
                continue
            shown = fmt._get_help_string(a)
            stated = a.default is not None and a.default is not False  # 0 is stated
            if stated and "default" not in shown:
                no_default.append(f"{name} {flag}")
    assert not missing, f"options without help text: {missing}"
    assert not no_default, f"options whose help does not state the default: {no_default}"


def test_hidden_aliases_point_at_a_documented_option():
    """--quiet (tune's old name of --no-progress) and --distribution (check-tdc's old name
    of --dist) are accepted, hidden, and set the documented option."""
    _, subs = _subparsers()
    for name, p in subs.items():
        shown = {a.dest for a in _options(p) if a.help != argparse.SUPPRESS}
        for a in _options(p):
            if a.help == argparse.SUPPRESS:
                assert a.dest in shown, f"{name} {a.option_strings}: hides {a.dest}"


def test_one_name_per_concept():
    _, subs = _subparsers()
    visible = {
        name: {o for a in _options(p) if a.help != argparse.SUPPRESS for o in a.option_strings}
        for name, p in subs.items()
    }
    for name, opts in visible.items():
        for old in ("--quiet", "--distribution"):
            assert old not in opts, f"wmr {name} shows {old}"
    assert "--no-progress" in visible["tune"] and "--no-progress" in visible["montecarlo"]
    assert "--dist" in visible["check-tdc"] and "--dist" in visible["montecarlo"]
    sim = subs["simulate"]
    force = next(a for a in _options(sim) if "--force" in a.option_strings)
    assert "--out" not in force.help  # simulate has no --out
    assert not any("--out" in a.option_strings for a in _options(sim))


@pytest.mark.parametrize("sub", sorted(cli.COMMANDS))
def test_help_prints_every_option_with_defaults(sub, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main([sub, "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "--quiet" not in out and "--distribution" not in out
    if sub in ("simulate", "tune", "montecarlo", "stress", "check-tdc"):
        flat = " ".join(out.split())  # help lines wrap
        assert "else circle)" in flat or "(default: circle)" in flat, out
        assert "--smooth NOISE_M" in out, out


def test_no_prefix_abbreviations_and_did_you_mean(capsys):
    """``--check`` is not read as ``--checkpoint-every`` (abbreviations are off), and a
    mistyped flag is refused naming the closest flags (exit 2, one line)."""
    with pytest.raises(SystemExit) as e:
        cli.main(["tune", "--checkpoint", "5"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert "unrecognized arguments: --checkpoint 5" in err and "\n" not in err
    assert "did you mean --checkpoint-every" in err
    with pytest.raises(SystemExit):
        cli.main(["simulate", "--gain", "x"])
    assert "did you mean --gains" in capsys.readouterr().err
