"""Every option of every ``ballbeam`` subcommand has help, and the help shows its default."""

from __future__ import annotations

import argparse
import re

import pytest

from ballbeam.tools._args import HelpFormatter, all_parsers, shows_default
from ballbeam.tools.cli import COMMANDS, build_parser, main

_SKIP = (argparse._HelpAction, argparse._VersionAction, argparse._SubParsersAction)


def _parsers():
    return list(all_parsers(build_parser(), "ballbeam"))


def _options():
    for name, p in _parsers():
        for a in p._actions:
            if not isinstance(a, _SKIP):
                yield name, p, a


def test_every_option_has_help():
    missing = [f"{name} {a.option_strings or a.dest}" for name, _, a in _options() if not (a.help or "").strip()]
    assert not missing, "options without help: " + "; ".join(missing)


def test_every_default_is_shown():
    missing = []
    n = 0
    for name, p, a in _options():
        if not shows_default(a):
            continue
        n += 1
        text = p._get_formatter()._expand_help(a)
        if "default" not in text.lower():
            missing.append(f"{name} {a.option_strings}")
    assert n > 50          # the walk reached the subcommands' options, nested ones included
    assert not missing, "options whose help shows no default: " + "; ".join(missing)


def test_every_parser_uses_the_formatter():
    assert all(p.formatter_class is HelpFormatter for _, p in _parsers())


def test_formatter_appends_only_where_the_help_has_no_default():
    p = argparse.ArgumentParser(formatter_class=HelpFormatter)
    p.add_argument("--a", type=float, default=0.5, help="a number")
    p.add_argument("--b", type=float, default=3.0, help="b, s (default 3 s)")
    p.add_argument("--c", default=None, help="c")
    p.add_argument("--flag", action="store_true", help="a flag")
    text = " ".join(p.format_help().split())
    assert "a number (default 0.5)" in text
    assert "(default 3 s)" in text and "(default 3.0)" not in text
    assert "c (default" not in text and "a flag (default" not in text


@pytest.mark.parametrize("option, default", [("--reference", "0.2"), ("--duration", "20.0"), ("--seed", "0"),
                                             ("--plant", "twin"), ("--period", "10.0"), ("--step-time", "0.0"),
                                             ("--x0", "0.0")])
def test_simulate_help_shows_defaults(capsys, option, default):
    with pytest.raises(SystemExit) as e:
        main(["simulate", "--help"])
    assert e.value.code == 0
    text = " ".join(capsys.readouterr().out.split()).split(" options: ", 1)[1]   # past the usage lines
    # the option's own entry, up to the next option
    m = re.search(r"(?<= )" + re.escape(option) + r" [A-Z_{][^ ]*(.*?)(?= --[a-z]|$)", text)
    assert m, option
    assert re.search(r"default:? " + re.escape(default) + r"\b", m.group(1)), (option, m.group(1))


@pytest.mark.parametrize("argv, option", [(["compare"], "--duration"), (["montecarlo"], "--nsim"),
                                          (["montecarlo"], "--spread"), (["montecarlo"], "--json")])
def test_named_options_have_help(argv, option):
    p = dict(_parsers())["ballbeam " + " ".join(argv)]
    a = next(a for a in p._actions if option in a.option_strings)
    assert a.help and len(a.help) > 8
    if shows_default(a):
        assert "default" in p._get_formatter()._expand_help(a)


def test_top_level_help_lists_every_verb_with_a_line(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    p = build_parser()
    sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    assert set(sub.choices) == set(COMMANDS)
    helps = {c.dest: c.help for c in sub._choices_actions}
    for verb in COMMANDS:
        assert verb in out and helps.get(verb), verb


def _modules_after(code: str) -> set[str]:
    import subprocess
    import sys
    import tempfile
    probe = code + "\nimport sys\nprint(' '.join(sorted(sys.modules)))"
    with tempfile.TemporaryDirectory() as cwd:           # the checkout's control/ would shadow python-control
        r = subprocess.run([sys.executable, "-c", probe], cwd=cwd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return set(r.stdout.strip().splitlines()[-1].split())


HEAVY = ("control", "scipy.signal", "scipy.stats", "matplotlib", "mujoco")


def test_help_and_a_design_mistake_import_nothing_heavy():
    """Start-up (benchmarks/bench_startup.py prints the seconds): ``ballbeam --help`` and a ``design`` that
    stops at its first check import none of python-control, scipy.signal, scipy.stats, matplotlib or MuJoCo;
    neither does printing a command's error line (the CLI's error types come from sys.modules)."""
    help_mods = _modules_after("from ballbeam.tools.cli import build_parser\nbuild_parser().format_help()")
    design_mods = _modules_after("import contextlib, io\nfrom ballbeam.tools.cli import main\n"
                                 "with contextlib.redirect_stderr(io.StringIO()):\n    assert main(['design']) == 2")
    for mods in (help_mods, design_mods):
        assert not [m for m in HEAVY if m in mods]
