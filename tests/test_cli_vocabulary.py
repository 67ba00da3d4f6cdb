"""One vocabulary of options across the verbs, held for every parser (a later option cannot break it).

- Inputs are positional (``identify LOG``, ``overlay LOG [OTHER]``) or ``--log FILE`` where an input
  run log is optional (``render --log``); ``--log`` is never an output.
- A verb that writes a run, a study or several files takes ``--out DIR`` (a folder: a file there is
  refused); where one file is the product, ``--save FILE`` (a folder there is refused). There is no
  ``-o``/``--output``, ``--plot``, ``--rerun-file`` or any other output option; every verb with an
  output has ``--overwrite``.
- Parallel work is ``--workers N`` (no ``--threads``).
- Every default is shown as a value in ``--help``: never "None", a Python name or a ``%%``; every
  ``--spec`` names the built-in rigs and says an overlay file is accepted.

The behavioural checks run each verb's own validation (they stop at the output check, before any work).
"""

from __future__ import annotations

import argparse
import re

import pytest

from ballbeam.tools._args import all_parsers
from ballbeam.tools.cli import build_parser, main

_SKIP = (argparse._HelpAction, argparse._VersionAction, argparse._SubParsersAction)
#: option strings that belong to the old vocabulary
RETIRED = {"-o", "--output", "--plot", "--threads", "--rerun-file", "--log-file"}


def _parsers():
    return [(name, p) for name, p in all_parsers(build_parser(), "ballbeam")
            if not any(isinstance(a, argparse._SubParsersAction) for a in p._actions)]   # the verbs' own


PARSERS = _parsers()
IDS = [name.removeprefix("ballbeam ") for name, _ in PARSERS]


def _actions(p):
    return [a for a in p._actions if not isinstance(a, _SKIP)]


def _option(p, opt):
    return next((a for a in _actions(p) if opt in a.option_strings), None)


def _is_flag(a) -> bool:
    return isinstance(a, (argparse._StoreConstAction, argparse._CountAction))


def _help(p, a) -> str:
    return " ".join(p._get_formatter()._expand_help(a).split())


def test_the_walk_reaches_every_verb():
    names = {n for n, _ in PARSERS}
    assert {"ballbeam simulate", "ballbeam rig run", "ballbeam rig check", "ballbeam calibrate deadzone",
            "ballbeam identify", "ballbeam render", "ballbeam montecarlo"} <= names
    assert len(PARSERS) >= 18


@pytest.mark.parametrize("name,p", PARSERS, ids=IDS)
def test_no_retired_or_short_options(name, p):
    opts = {o for a in _actions(p) for o in a.option_strings}
    assert not opts & RETIRED, f"{name}: {sorted(opts & RETIRED)}"
    assert all(o.startswith("--") for o in opts), f"{name}: a short option in {sorted(opts)}"


def _having(opt: str):
    """(name, parser) of every verb that has ``opt``, and their ids: a test of the option runs only there."""
    got = [(n, p) for n, p in PARSERS if _option(p, opt) is not None]
    return dict(argvalues=got, ids=[n.removeprefix("ballbeam ") for n, _ in got])


def test_the_option_walks_find_their_verbs():
    """The walks below are not empty: --log (render's optional input log) and --spec (most verbs) exist."""
    assert [n for n, _ in _having("--log")["argvalues"]] == ["ballbeam render"]
    assert len(_having("--spec")["argvalues"]) >= 10


@pytest.mark.parametrize("name,p", **_having("--log"))
def test_log_is_only_an_input(name, p):
    a = _option(p, "--log")
    h = _help(p, a).lower()
    assert a.metavar and a.metavar.lower().endswith(".csv"), (name, a.metavar)
    assert h.startswith("an input") and "write" not in h, (name, h)


@pytest.mark.parametrize("name,p", PARSERS, ids=IDS)
def test_out_is_a_folder_and_save_a_file(name, p):
    out, save = _option(p, "--out"), _option(p, "--save")
    if out is not None:
        assert out.metavar == "DIR", (name, out.metavar)
        assert "folder" in _help(p, out), name
    if save is not None:
        assert save.metavar and save.metavar.startswith("FILE"), (name, save.metavar)
    if (out or save) and not name.endswith("regenerate-models"):     # regenerate-models replaces by design
        assert _option(p, "--overwrite") is not None, f"{name}: an output and no --overwrite"


@pytest.mark.parametrize("name,p", PARSERS, ids=IDS)
def test_parallel_work_is_workers(name, p):
    for a in _actions(p):
        if a.type is int and re.search(r"\b(threads|CPUs|cores)\b", a.help or ""):
            assert a.option_strings == ["--workers"], (name, a.option_strings)
    w = _option(p, "--workers")
    if w is not None:
        assert w.default == 0 and "all cores" in _help(p, w), name


def test_montecarlo_and_robustness_share_workers():
    d = dict(PARSERS)
    mc, rb = (_option(d[f"ballbeam {v}"], "--workers") for v in ("montecarlo", "robustness"))
    assert mc is not None and rb is not None and mc.help == rb.help
    assert "Ray" in mc.help and "threads" in mc.help


#: what a help text must never show: a None default, argparse's unexpanded %%, a Python constant or module path
NOT_SHOWN = [(r"\bNone\b", "None"), (r"%%", "%%"), (r"\bDEFAULT_[A-Z_]+", "a Python constant"),
             (r"\b(?:ballbeam\.)?(?:models|control|twin|tools|hardware)\.[a-z_]+\.[A-Za-z_]+", "a Python name")]


@pytest.mark.parametrize("name,p", PARSERS, ids=IDS)
def test_every_default_is_a_value(name, p):
    texts = [("description", " ".join((p.description or "").split()))]
    for a in _actions(p):
        h = _help(p, a)
        texts.append((a.option_strings[0] if a.option_strings else a.dest, h))
        optional = not a.required and (a.option_strings or a.nargs in ("?", "*"))
        if optional and not _is_flag(a):
            assert "default" in h.lower(), f"{name} {a.option_strings or a.dest}: no default shown: {h}"
    for where, t in texts:
        for pat, what in NOT_SHOWN:
            m = re.search(pat, t)
            assert not m, f"{name} {where}: shows {what} ({m.group(0)!r}): {t}"


@pytest.mark.parametrize("name,p", **_having("--spec"))
def test_spec_lists_the_built_in_rigs(name, p):
    a = _option(p, "--spec")
    h = _help(p, a)
    assert "thesis" in h and "bb01" in h and "overlay" in h, (name, h)


# --- behaviour: the verb's own checks treat --out as a folder and --save as a file ---------------------
def _argv(name: str, p, extra: list[str]) -> list[str]:
    """The verb's words, a placeholder for each required positional and required option, then ``extra``."""
    argv = name.split()[1:]
    for a in _actions(p):
        if a.option_strings or a.nargs in ("?", "*"):
            if a.required and a.option_strings[0] not in extra:
                argv += [a.option_strings[0], "1"]
            continue
        argv.append("in.csv")
    return argv + extra


OUT_VERBS = [(n, p) for n, p in PARSERS if _option(p, "--out") is not None]
SAVE_VERBS = [(n, p) for n, p in PARSERS if _option(p, "--save") is not None]


def test_every_writing_verb_is_covered():
    out = {n.removeprefix("ballbeam ") for n, _ in OUT_VERBS}
    save = {n.removeprefix("ballbeam ") for n, _ in SAVE_VERBS}
    assert {"simulate", "compare", "montecarlo", "robustness", "identify", "import-log", "rig run",
            "regenerate-models"} <= out
    assert {"design", "render", "overlay", "validate-linearisation", "motor-curve", "calibrate deadzone"} <= save


def _run(argv, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "in.csv").write_text("t,u,x,theta\n0,0,0,0\n0.001,0,0,0\n")
    (tmp_path / "afile").write_text("keep\n")
    (tmp_path / "adir.png").mkdir()
    before = sorted(p.name for p in tmp_path.rglob("*"))
    try:
        rc = main(argv)
    except SystemExit as e:
        rc = e.code
    err = capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.rglob("*")) == before, "something was written"
    assert (tmp_path / "afile").read_text() == "keep\n"
    return rc, err


@pytest.mark.parametrize("name,p", OUT_VERBS, ids=[n.removeprefix("ballbeam ") for n, _ in OUT_VERBS])
def test_out_given_a_file_is_refused_as_not_a_folder(name, p, tmp_path, monkeypatch, capsys):
    rc, err = _run(_argv(name, p, ["--out", "afile"]), tmp_path, monkeypatch, capsys)
    assert rc == 2 and "not a folder" in err and len(err.strip().splitlines()) == 1, err


@pytest.mark.parametrize("name,p", SAVE_VERBS, ids=[n.removeprefix("ballbeam ") for n, _ in SAVE_VERBS])
def test_save_given_a_folder_is_refused_as_not_a_file(name, p, tmp_path, monkeypatch, capsys):
    rc, err = _run(_argv(name, p, ["--save", "adir.png"]), tmp_path, monkeypatch, capsys)
    assert rc == 2 and "is a folder, not a file" in err and len(err.strip().splitlines()) == 1, err


def test_identify_write_spec_is_a_flag_that_writes_into_out():
    a = _option(dict(PARSERS)["ballbeam identify"], "--write-spec")
    assert _is_flag(a) and "DIR/spec.toml" in a.help


def test_a_bare_rig_run_and_render_write_under_out(tmp_path, monkeypatch):
    """Without an output option, the verbs that must write pick a new path under out/, never the current folder."""
    from ballbeam.tools import cmd_rig
    from ballbeam.tools._args import default_out_path

    monkeypatch.chdir(tmp_path)
    args = build_parser().parse_args(["rig", "run", "--board", "virtual"])
    folder = cmd_rig.run_folder(args)
    assert re.fullmatch(r"out/rig-run-\d{8}-\d{6}", folder), folder
    p = default_out_path("render", ".mp4")
    assert re.fullmatch(r"out/render-\d{8}-\d{6}\.mp4", p), p
    (tmp_path / p).parent.mkdir()
    (tmp_path / p).write_text("")
    assert default_out_path("render", ".mp4") != p          # a taken name gets a counter
    assert cmd_rig.run_folder(build_parser().parse_args(["rig", "run", "--no-log"])) is None
