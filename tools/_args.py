"""Argument helpers shared by the subcommands (no heavy imports at module level)."""

from __future__ import annotations

import argparse


class HelpFormatter(argparse.HelpFormatter):
    """Every option's help shows its default: ``(default X)`` is appended where the help text does
    not state one itself. Flags (off by default) and options whose default is None or empty
    (nothing given: the help says what happens then) get nothing appended."""

    def _get_help_string(self, action):
        h = action.help or ""
        if not shows_default(action) or "default" in h.lower():
            return h
        return f"{h} (default %(default)s)"


def shows_default(action: argparse.Action) -> bool:
    """True where an option has a default worth showing: not a flag, not None, not empty."""
    if isinstance(action, (argparse._HelpAction, argparse._VersionAction, argparse._SubParsersAction,
                           argparse._StoreConstAction, argparse._CountAction)):
        return False   # store_true/store_false are _StoreConstAction subclasses
    d = action.default
    if d is None or d is argparse.SUPPRESS or d is False:
        return False
    if isinstance(d, (list, tuple, dict, str)) and len(d) == 0:
        return False
    return bool(action.option_strings) or action.nargs in (argparse.OPTIONAL, argparse.ZERO_OR_MORE)


def all_parsers(parser: argparse.ArgumentParser, name: str | None = None):
    """(name, parser) for ``parser`` and every subcommand's parser below it, depth first."""
    name = name or parser.prog
    yield name, parser
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            for sub_name, sp in a.choices.items():
                yield from all_parsers(sp, f"{name} {sub_name}")


#: the built-in rigs, as ``--spec`` help lists them
SPEC_HELP = ("rig spec: a built-in rig, thesis (the thesis' direct-drive rig) or bb01 (Quanser's BB01 on an SRV02, "
             "lever-arm layout), or a TOML file, a full spec or an overlay ([overlay] base = ... and the fields it "
             "changes, as 'ballbeam identify --write-spec' writes)")


def add_spec_arg(p: argparse.ArgumentParser, *, default_text: str = "thesis", extra: str = "") -> None:
    """``--spec NAME_OR_FILE``: the built-in rigs (thesis, bb01) and an overlay file, the same help everywhere."""
    p.add_argument("--spec", metavar="NAME_OR_FILE", default=None,
                   help=f"{SPEC_HELP}{'; ' + extra if extra else ''} (default {default_text})")


#: what ``--physics-dt`` defaults to, in words (the spec's field, per built-in rig)
PHYSICS_DT_DEFAULT = "the spec's sampling.physics_dt_s: 0.25 ms thesis, 1 ms bb01"


def add_physics_dt_arg(p, what: str = "the twin and the nonlinear plant", extra: str = "") -> None:
    """``--physics-dt S``, the same help everywhere."""
    p.add_argument("--physics-dt", type=float, default=None, metavar="S",
                   help=f"physics step of {what} (s), a divisor of the control period{'; ' + extra if extra else ''} "
                        f"(default {PHYSICS_DT_DEFAULT}; docs/physics.md)")


def add_workers_arg(p, *, ray: bool = True) -> None:
    """``--workers N``: the one option for parallel work (batch threads here; Ray CPUs with --engine ray)."""
    where = "batch threads here, or Ray CPUs with --engine ray" if ray else "batch threads here"
    p.add_argument("--workers", type=int, default=0, metavar="N", help=f"parallel workers: {where} (default 0: all cores here)")


def add_out_arg(p, files: str, *, required: bool = False) -> None:
    """``--out DIR``: the folder a verb writes its run, study or several files into."""
    tail = "" if required else " (default: nothing written)"
    p.add_argument("--out", metavar="DIR", required=required, default=None,
                   help=f"folder to write {files} into: a new or empty one (--overwrite: a non-empty one){tail}")


def add_progress_arg(p) -> None:
    """``--no-progress``: silence the progress a long verb reports on stderr (tools/_progress.py)."""
    from ._progress import LINE_EVERY_S
    p.add_argument("--no-progress", action="store_true",
                   help=f"no progress on stderr (a bar on a terminal, else a line every {LINE_EVERY_S:g} s)")


def add_save_arg(p, what: str, *, metavar: str = "FILE", default_text: str = "not written") -> None:
    """``--save FILE``: the one file a verb writes, where one file is the product."""
    p.add_argument("--save", metavar=metavar, default=None, help=f"write {what} to this file (default {default_text})")


def default_out_path(verb: str, suffix: str = "", root: str = "out") -> str:
    """A new path under ``out/`` for a verb that must write and was given no output option:
    ``out/<verb>-<UTC time><suffix>``, with a counter if that exists already."""
    import datetime
    from pathlib import Path

    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y%m%d-%H%M%S")
    for i in range(1000):
        p = Path(root) / f"{verb}-{stamp}{'' if i == 0 else f'-{i}'}{suffix}"
        if not p.exists():
            return str(p)
    from ._errors import UserError
    raise UserError(f"cannot find a free {root}/{verb}-{stamp}-N{suffix} name: give the output option")


def parse_numbers(text: str | None, what: str, *, complex_ok: bool = False):
    """'1,2,3' -> (1.0, 2.0, 3.0); None -> None. Complex entries like -1+2j when allowed."""
    from ._errors import UserError

    if text is None:
        return None
    out = []
    for part in text.replace(" ", "").split(","):
        if not part:
            raise UserError(f"{what}: empty entry in {text!r}")
        try:
            v = complex(part) if (complex_ok and "j" in part) else float(part)
        except ValueError:
            raise UserError(f"{what}: {part!r} is not a number") from None
        if isinstance(v, complex) and v.imag == 0:
            v = v.real
        out.append(v)
    return tuple(out)


def add_controller_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--controller", default=None, metavar="PRESET_OR_FILE",
                   help="a thesis preset (4.4.1 4.4.2 4.5.1 4.5.2 4.6 5.3.1 5.4.1 5.5.1), 'pid', 'mpc', "
                        "'feedback-linearisation', 'sliding-mode', 'constant:V', or a design JSON written by "
                        "'ballbeam design --save'; a lever-arm spec (bb01) takes lqr, lqr-ee222, constant:V or its "
                        "own design JSON (default: the rig's own, 4.6 on the thesis' rig, lqr on a lever-arm spec)")
    p.add_argument("--no-anti-windup", action="store_true", help="integrate through saturation, as the thesis did")
    p.add_argument("--deadzone-comp", choices=["auto", "on", "off"], default="auto",
                   help="compensate the motor's dead zone with the Table 6.2 lookup, as the thesis' experiments "
                        "did (Sec. 6.3); auto: on where the plant has the motor's friction")


def resolve_controller(args, spec) -> str:
    """``args.controller``, set to the rig's default (:func:`~ballbeam.control.construct.default_controller`)
    where none was given; call once the spec is loaded."""
    if getattr(args, "controller", None) is None:
        from ballbeam.control.construct import default_controller
        args.controller = default_controller(spec)
    return args.controller


def controller_from_args(args, spec, dt_s: float, voltage_limit_V: float, *, plant_has_friction: bool = True,
                         reference=None):
    """(controller, description dict) for --controller and friends
    (:func:`ballbeam.control.construct.build_controller`); ``reference``: the run's, for a
    controller with feedforward (the lever-arm LQR)."""
    from ballbeam.control.construct import ControllerOptions, build_controller

    resolve_controller(args, spec)
    opts = ControllerOptions(voltage_limit_V=voltage_limit_V, anti_windup=not getattr(args, "no_anti_windup", False),
                             deadzone_comp=getattr(args, "deadzone_comp", "off"), plant_has_friction=plant_has_friction,
                             reference=reference)
    return build_controller(args.controller, spec, dt_s, opts)
