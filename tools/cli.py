"""The ``ballbeam`` command line.

Each subcommand lives in its own module ``ballbeam.tools.cmd_<name>`` with two functions:
``add_parser(subparsers)`` (argument definitions only, no heavy imports, no side effects)
and ``run(args) -> int``. :func:`main` parses all arguments before anything runs, so
``--help`` never touches a device, the network or the disk.

Bad input - a malformed spec, an impossible scenario, a broken log, a missing board - ends
with one line on stderr and exit code 2 (:class:`UserError` and the project's own error
types); nothing is written in that case.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import sys

from ._errors import UserError

__all__ = ["main", "UserError", "COMMANDS"]

#: subcommand name -> module (in ballbeam.tools)
COMMANDS: dict[str, str] = {
    "design": "cmd_design",
    "simulate": "cmd_simulate",
    "compare": "cmd_compare",
    "montecarlo": "cmd_montecarlo",
    "robustness": "cmd_robustness",
    "validate-linearisation": "cmd_validate",
    "motor-curve": "cmd_motor_curve",
    "render": "cmd_render",
    "identify": "cmd_identify",
    "import-log": "cmd_import_log",
    "calibrate": "cmd_calibrate",
    "rig": "cmd_rig",
    "overlay": "cmd_overlay",
    "regenerate-models": "cmd_regenerate",
}


def _user_error_types() -> tuple[type[BaseException], ...]:
    # An exception's class is in an imported module: look the project's error types up in sys.modules
    # only, so that printing an error imports nothing (not python-control, not scipy.signal) and cannot
    # raise an import error of its own.
    types: list[type[BaseException]] = [UserError]
    for mod, name in (("ballbeam.models.spec", "SpecError"), ("ballbeam.models.files", "InputFileError"),
                      ("ballbeam.control.presets", "DesignError"), ("ballbeam.control.runtime", "ControllerError"),
                      ("ballbeam.models.runlog", "LogError"), ("ballbeam.twin.scenario", "ScenarioError"),
                      ("ballbeam.hardware.board", "BoardError"),
                      ("ballbeam.control.identify", "IdentificationError")):
        t = getattr(sys.modules.get(mod), name, None)
        if isinstance(t, type) and issubclass(t, BaseException):
            types.append(t)
    return tuple(types)


#: where the last-resort handler asks for a bug report
BUG_REPORTS = "the project's issue tracker"


def _last_resort(command: str, argv: list[str], exc: BaseException) -> int:
    """One line for anything unexpected: what failed, on which command line, and a request for a bug
    report (``BALLBEAM_TRACEBACK=1`` prints the traceback too); exit 1."""
    import os
    import shlex

    line = shlex.join(argv)
    if len(line) > 200:
        line = line[:197] + "..."
    msg = " ".join(str(exc).split())
    if len(msg) > 300:
        msg = msg[:297] + "..."
    if os.environ.get("BALLBEAM_TRACEBACK"):
        import traceback
        traceback.print_exception(exc, file=sys.stderr)
    print(f"ballbeam {command}: internal error: {type(exc).__name__}: {msg} (input: ballbeam {line}); "
          f"this is a bug: please report it to {BUG_REPORTS} with this line (BALLBEAM_TRACEBACK=1 shows the "
          f"traceback)", file=sys.stderr)
    return 1


def build_parser() -> argparse.ArgumentParser:
    from ._args import HelpFormatter, all_parsers
    from ._validate import add_overwrite_args

    parser = argparse.ArgumentParser(
        prog="ballbeam",
        description="MuJoCo digital twin of the ball-and-beam rig: design, simulate, compare, render, "
                    "identify, run the rig, overlay. 'ballbeam COMMAND --help' shows a command's options, "
                    "each with its default.",
        epilog="The README (README.md in the repository) shows every command with an example.")
    parser.add_argument("--version", action="version", version=f"ballbeam {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, modname in COMMANDS.items():
        try:
            mod = importlib.import_module(f"ballbeam.tools.{modname}")
        except ModuleNotFoundError as exc:
            if exc.name == f"ballbeam.tools.{modname}":
                continue  # command not built yet
            raise
        p = mod.add_parser(sub, name)
        p.set_defaults(_run=lambda args, mod=mod: mod.run(args))    # looked up at the call: main's parser is kept
    add_overwrite_args(parser)            # no output is clobbered without --overwrite
    for _, p in all_parsers(parser):      # every subcommand's help shows the defaults
        p.formatter_class = HelpFormatter
    return parser


def _version() -> str:
    try:
        from importlib.metadata import version
        return version("ballbeam")
    except Exception:
        return "unknown"


def _join_negative_values(argv: list[str]) -> list[str]:
    """``--poles -2,-5`` -> ``--poles=-2,-5``: argparse would take ``-2,-5`` for an option."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        a = argv[i]
        nxt = argv[i + 1] if i + 1 < len(argv) else ""
        if a.startswith("--") and "=" not in a and len(nxt) > 1 and nxt[0] == "-" and (nxt[1].isdigit() or nxt[1] == "."):
            out.append(f"{a}={nxt}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


@functools.lru_cache(maxsize=1)
def _parser() -> argparse.ArgumentParser:
    """main's parser, built once a process (20 ms; argparse keeps no state between parses): a program
    that calls main again and again (a script, the tests) builds it once."""
    return build_parser()


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = _parser()
    args = parser.parse_args(_join_negative_values(argv))
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    try:
        return _run(args)
    except KeyboardInterrupt:
        print("ballbeam: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into e.g. head: not an error of ours
        import os
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except _user_error_types() as exc:
        print(f"ballbeam {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except OSError as exc:   # a write that fails after the checks (disk full, a folder removed): one line
        where = f" {exc.filename}" if getattr(exc, "filename", None) else ""
        print(f"ballbeam {args.command}: error:{where} {exc.strerror or exc}", file=sys.stderr)
        return 1
    except (ImportError, RuntimeError) as exc:
        if isinstance(exc, ImportError) and exc.name == "control":   # python-control shadowed or missing
            print(f"ballbeam {args.command}: error: {exc}", file=sys.stderr)
            return 2
        if "MUJOCO_GL" not in str(exc):
            if isinstance(exc, ImportError) and "pip install" in str(exc):   # an extra's one-line hint
                print(f"ballbeam {args.command}: error: {_one_line(exc)}", file=sys.stderr)
                return 2
            return _last_resort(args.command, argv, exc)
        # mujoco refuses to import with a bad MUJOCO_GL, whatever the command
        print(f"ballbeam {args.command}: error: {str(exc).splitlines()[0]}; use MUJOCO_GL=egl "
              f"(headless), osmesa, or glfw (with a display)", file=sys.stderr)
        return 2
    except MemoryError as exc:
        return _last_resort(args.command, argv, MemoryError(f"out of memory{': ' + str(exc) if str(exc) else ''} "
                                                            "(an input the checks let through asked for it)"))
    except Exception as exc:  # noqa: BLE001 - the last resort: one line, never a traceback
        return _last_resort(args.command, argv, exc)


def _run(args) -> int:
    from ._lever import require_supported
    require_supported(args)
    return int(args._run(args) or 0)


def _one_line(exc: BaseException) -> str:
    """An error's message on one line (a message with a newline would read as two errors)."""
    return " ".join(str(exc).split("\n")).strip()


if __name__ == "__main__":
    sys.exit(main())
