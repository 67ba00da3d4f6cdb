"""The README's and the docs' examples stay true: every ``ballbeam`` command in their ```sh blocks
parses (the verb and every option exist, every choice is valid), writes only under the gitignored
``out/`` folder, each to its own name across all pages, and every log an example reads is one an
earlier example writes (the pages in reading order: the README, then the docs it links, in the order
it links them); every docs page is linked from the README.

Nothing is run here: the commands go through the real parser (main's, ``ballbeam.tools.cli._parser``).
"""

from __future__ import annotations

import contextlib
import io
import re
import shlex
from pathlib import Path, PurePosixPath

import pytest

from ballbeam.tools.cli import _join_negative_values, _parser

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
OUT = "out"


def pages() -> list[Path]:
    """The README, then every page it links (docs/*.md, models/README.md) in the order it links them,
    then any docs page it does not link (test_every_docs_page_is_linked fails on those)."""
    text = README.read_text(encoding="utf-8")
    linked = []
    for m in re.finditer(r"\]\(((?:docs/[\w.-]+|models/README)\.md)(?:#[\w-]*)?\)", text):
        p = ROOT / m.group(1)
        if p not in linked and p.exists():     # a missing page fails test_every_relative_link_resolves
            linked.append(p)
    rest = [p for p in sorted((ROOT / "docs").glob("*.md")) if p not in linked]
    return [README] + linked + rest


def page_commands(page: Path) -> list[str]:
    """Every ``ballbeam ...`` command of a page's ```sh blocks, continuation lines joined,
    comments dropped, in order."""
    text = page.read_text(encoding="utf-8")
    cmds = []
    for block in re.findall(r"^```sh\n(.*?)^```", text, flags=re.S | re.M):
        block = re.sub(r"\\\n\s*", " ", block)
        for line in block.splitlines():
            for part in line.split("&&"):
                words = shlex.split(part, comments=True)
                if words and words[0] == "ballbeam":
                    cmds.append(shlex.join(words))
    return cmds


PAGES = pages()
#: (page, command) in reading order
ALL = [(p.relative_to(ROOT).as_posix(), c) for p in PAGES for c in page_commands(p)]
COMMANDS = [c for page, c in ALL if page == "README.md"]


def _parse(cmd: str):
    argv = _join_negative_values(shlex.split(cmd)[1:])
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            return _parser().parse_args(argv)        # main's own parser, built once
        except SystemExit:
            pytest.fail(f"README command does not parse: {cmd}\n{err.getvalue().strip()}")


def _io(args) -> tuple[list[str], list[str], list[str]]:
    """(files written, folders written with --out, logs read) by a parsed command, as the command would name them."""
    verb = args.command
    writes: list[str] = []
    folders: list[str] = []
    reads: list[str] = []
    if verb == "regenerate-models":
        return writes, folders, reads          # writes the checkout's models/ by design
    out = getattr(args, "out", None)
    if out:
        d = out.rstrip("/")
        folders.append(d)
        if verb in ("simulate", "import-log") or (verb == "rig" and not args.no_log):
            writes.append(f"{d}/run.csv")      # the run log, which later examples read
        if verb == "rig" and args.rerun == "save":
            writes.append(f"{d}/run.rrd")
        if verb == "identify" and args.write_spec:
            writes.append(f"{d}/spec.toml")    # the spec overlay, which later examples read
    if getattr(args, "save", None):
        writes.append(args.save)
    if verb == "render":
        reads += list(args.log or [])
    if verb == "overlay":
        reads += [args.log] + ([args.other] if args.other else [])
        if not (args.save or args.serve or args.spawn):
            writes.append(str(PurePosixPath(args.log).with_suffix(".rrd")))
    if verb == "identify":
        reads.append(args.log)
    if verb == "calibrate":
        reads += [v for v in (getattr(args, "log", None), getattr(args, "sweep", None), getattr(args, "points", None)) if v]
    for key in ("spec", "controller"):
        v = getattr(args, key, None)
        if isinstance(v, str) and v.startswith(OUT + "/"):
            reads.append(v)
    controllers = getattr(args, "controllers", None)
    if controllers:
        reads += [c for c in controllers.split(",") if c.startswith(OUT + "/")]
    return writes, folders, reads


def test_the_readme_has_commands_for_every_verb():
    from ballbeam.tools.cli import COMMANDS as VERBS
    seen = {shlex.split(c)[1] for c in COMMANDS}
    assert set(VERBS) <= seen, f"verbs with no README example: {sorted(set(VERBS) - seen)}"
    calibrate = {shlex.split(c)[2] for _, c in ALL if shlex.split(c)[1] == "calibrate"}
    assert {"pendulum", "position-sensor", "encoder", "deadzone"} <= calibrate


def test_every_docs_page_is_linked_from_the_readme():
    text = README.read_text(encoding="utf-8")
    for p in sorted((ROOT / "docs").glob("*.md")):
        assert f"](docs/{p.name}" in text, f"docs/{p.name} is not linked from the README"


def test_every_relative_link_resolves():
    for page in PAGES:
        text = page.read_text(encoding="utf-8")
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text):
            if re.match(r"[a-z]+:", target):
                continue      # a web address
            assert (page.parent / target).exists(), f"{page.relative_to(ROOT)}: broken link {target}"


def test_the_readme_is_a_front_page():
    assert len(README.read_text(encoding="utf-8").splitlines()) <= 300


@pytest.mark.parametrize("page,cmd", ALL)
def test_example_command_parses(page, cmd):
    args = _parse(cmd)
    assert getattr(args, "_run", None), f"{page}: no verb: {cmd}"


def test_outputs_are_under_out_distinct_and_inputs_are_written_first():
    """Every output under out/, each its own name across all pages (a second --out of the same folder would
    be refused as not empty, run in order), and every log, spec or design an example reads written earlier."""
    written: dict[str, str] = {}
    for page, cmd in ALL:
        args = _parse(cmd)
        writes, folders, reads = _io(args)
        for r in reads:
            if r.startswith("models/") or r.startswith("examples/") or r.startswith(OUT + "/yasiru/"):
                continue       # the repository's own data; another lab's log, cloned by git
            assert r in written, f"{page}: {cmd}: reads {r}, which no earlier example writes"
        for d in folders:
            assert PurePosixPath(d).parts[0] == OUT, f"{page}: {cmd}: writes {d}/ outside {OUT}/"
            clash = [w for w in written if w == d or w.startswith(d + "/")]
            assert not clash, f"{page}: {cmd}: --out {d} holds {clash[0]}, written by `{written[clash[0]]}`"
            written[d] = f"{page}: {cmd}"
        for w in writes:
            assert PurePosixPath(w).parts[0] == OUT, f"{page}: {cmd}: writes {w} outside {OUT}/"
            assert w not in written or w.startswith(tuple(f + "/" for f in folders)), \
                f"{page}: {cmd}: writes {w}, as `{written.get(w)}` does before it"
            written[w] = f"{page}: {cmd}"
    assert len(written) > 20


def _page_lines(page: Path) -> list[list[str]]:
    """Every command of a page's ```sh blocks as words, continuation lines joined, comments dropped."""
    text = page.read_text(encoding="utf-8")
    out = []
    for block in re.findall(r"^```sh\n(.*?)^```", text, flags=re.S | re.M):
        for line in re.sub(r"\\\n\s*", " ", block).splitlines():
            out += [w for w in (shlex.split(part, comments=True) for part in line.split("&&")) if w]
    return out


def _extras_needed(args) -> set[str]:
    """The extras a parsed command needs: OSQP for an MPC controller, Ray for the ray engine."""
    need = set()
    names = [getattr(args, "controller", None)] + (getattr(args, "controllers", None) or "").split(",")
    if "mpc" in names:
        need.add("mpc")
    if getattr(args, "engine", None) == "ray":
        need.add("ray")
    return need


def test_a_command_that_needs_an_extra_comes_after_its_install():
    """Read in order from the README's main install (``pip install .``, no extras), every example that needs
    an extra comes after a ``pip install '.[extra]'`` line for it (the test extra, which installs them all
    for the suite, does not count: a user of the main job has not run it)."""
    installed: set[str] = set()
    for page in PAGES:
        for words in _page_lines(page):
            if words[:2] == ["pip", "install"]:
                for w in words[2:]:
                    m = re.fullmatch(r"\.\[([\w,-]+)\]", w)
                    if m:
                        installed |= set(m.group(1).split(",")) - {"test"}
            elif words[0] == "ballbeam":
                missing = _extras_needed(_parse(shlex.join(words))) - installed
                rel = page.relative_to(ROOT).as_posix()
                assert not missing, f"{rel}: {shlex.join(words)} needs the extra {sorted(missing)}, installed by no earlier example"


def test_out_is_gitignored():
    lines = (ROOT / ".gitignore").read_text(encoding="utf-8").split()
    assert "out/" in lines or "/out/" in lines
