"""Controller construction by name, for the command line and the twins alike.

:func:`build_controller` turns a name into a runtime controller: a registered structure
(``"pid"``, the cascade of Sec. 4.3, registers here), a thesis preset (``"4.6"``, ...) or a
design JSON written by ``ballbeam design --save``. A new controller structure registers a
builder once, at import of its module::

    from ballbeam.control.construct import register_structure

    def build_mpc(spec, dt_s, options, deadzone):
        ctrl = MPC(...)
        return ctrl, {"name": "mpc", "structure": "mpc", "deadzone_comp": deadzone is not None}

    register_structure("mpc", build_mpc)

or, so that the name works before its module is imported (and an optional dependency such as
a QP solver is imported only when the structure is asked for), by a ``"module:function"``
string, resolved on first use::

    register_structure("mpc", "ballbeam.control.mpc:build_mpc")

A builder takes the spec, the control period (s), the :class:`ControllerOptions` and the
dead-zone compensator (or None) and returns ``(controller, description dict)``; the
description goes into the run log's metadata, so that :func:`build_controller` can rebuild
the controller from it (``twin.shadow.controller_from_meta``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

__all__ = ["ControllerOptions", "register_structure", "register_prefix", "register_design_file", "structures",
           "build_controller", "DEADZONE_MODES", "DEFAULT_CONTROLLER", "default_controller", "lever_controllers"]

#: Values of ``ControllerOptions.deadzone_comp``.
DEADZONE_MODES = ("auto", "on", "off")


@dataclass(frozen=True)
class ControllerOptions:
    """How a controller is built, beside its name.

    voltage_limit_V : the motor voltage the controller saturates at (V).
    anti_windup : stop integrating while saturated (the thesis integrated through).
    deadzone_comp : "on", "off" or "auto" (on where the plant has the motor's friction).
    plant_has_friction : whether the plant it drives has the motor's Coulomb friction.
    reference : the run's reference (a ``twin.scenario.Reference``), for a controller with
        feedforward from its derivatives (the lever-arm LQR); None: none.
    """

    voltage_limit_V: float
    anti_windup: bool = True
    deadzone_comp: str = "off"
    plant_has_friction: bool = True
    reference: Any = None

    def wants_deadzone(self) -> bool:
        return self.deadzone_comp == "on" or (self.deadzone_comp == "auto" and self.plant_has_friction)


Builder = Callable[[Any, float, ControllerOptions, Any], "tuple[Any, dict]"]
_STRUCTURES: dict[str, "Builder | str"] = {}
_FILE_LOADERS: dict[str, "Callable | str"] = {}
_PREFIXES: dict[str, "Callable | str"] = {}


def register_structure(name: str, builder: "Builder | str") -> None:
    """Make ``build_controller(name, ...)`` call ``builder(spec, dt_s, options, deadzone)``;
    ``builder`` may be a ``"module:function"`` string, imported on first use."""
    if not isinstance(name, str) or not name:
        raise ValueError("a controller structure needs a non-empty name")
    if isinstance(builder, str) and builder.count(":") != 1:
        raise ValueError(f"builder {builder!r}: a callable or 'module:function'")
    _STRUCTURES[name] = builder


def _resolve(name: str) -> "Builder | None":
    b = _STRUCTURES.get(name)
    if isinstance(b, str):
        import importlib

        mod, _, fn = b.partition(":")
        b = getattr(importlib.import_module(mod), fn)
        _STRUCTURES[name] = b
    return b


def register_prefix(prefix: str, builder: "Callable | str") -> None:
    """Make ``build_controller("prefix:ARG", ...)`` call ``builder(ARG, spec, dt_s, options, deadzone)``
    (a structure with a parameter in its name, e.g. ``constant:1.5``); ``builder`` may be a
    ``"module:function"`` string, imported on first use."""
    if not isinstance(prefix, str) or not prefix or ":" in prefix:
        raise ValueError(f"a controller prefix needs a non-empty name without ':', got {prefix!r}")
    if isinstance(builder, str) and builder.count(":") != 1:
        raise ValueError(f"builder {builder!r}: a callable or 'module:function'")
    _PREFIXES[prefix] = builder


def _resolve_prefix(name: str):
    """(builder, argument) for a ``prefix:ARG`` name of a registered prefix, else (None, None)."""
    prefix, sep, arg = name.partition(":")
    b = _PREFIXES.get(prefix) if sep else None
    if isinstance(b, str):
        import importlib

        mod, _, fn = b.partition(":")
        b = getattr(importlib.import_module(mod), fn)
        _PREFIXES[prefix] = b
    return (b, arg) if b is not None else (None, None)


def register_design_file(structure: str, loader: "Callable | str") -> None:
    """Make a design file whose JSON ``structure`` is ``structure`` load through
    ``loader(path, spec, dt_s, options, deadzone) -> (controller, description)`` (a callable or
    ``"module:function"``); files of other structures are the linear designs of
    :mod:`~ballbeam.control.presets`."""
    if isinstance(loader, str) and loader.count(":") != 1:
        raise ValueError(f"loader {loader!r}: a callable or 'module:function'")
    _FILE_LOADERS[structure] = loader


def _design_file_loader(path: str):
    """The registered loader for the design file at ``path``, or None (a linear design, or unreadable:
    the linear loader then says what is wrong)."""
    from ballbeam.models.files import read_json

    try:
        data = read_json(path, "design")     # a regular file, at most 1 MiB, nested at most 32 deep
    except (OSError, ValueError):
        return None
    structure = data.get("structure") if isinstance(data, dict) else None
    loader = _FILE_LOADERS.get(structure) if isinstance(structure, str) else None
    if isinstance(loader, str):
        import importlib

        mod, _, fn = loader.partition(":")
        loader = getattr(importlib.import_module(mod), fn)
        _FILE_LOADERS[structure] = loader
    return loader


def structures() -> tuple[str, ...]:
    """The names registered so far."""
    return tuple(_STRUCTURES)


def build_controller(name: str, spec, dt_s: float, options: ControllerOptions) -> tuple[Any, dict]:
    """(controller, description dict) for a structure name, a preset or a design file.

    Raises
    ------
    ballbeam.control.presets.DesignError
        For a name that is none of these, or a design that cannot be built.
    """
    from .deadzone import DeadZoneCompensator
    from .presets import PRESETS, DesignError, design, load_design_spec
    from .runtime import make_controller

    layout = getattr(spec, "layout", "direct")
    lever = layout == "lever_arm"
    if lever:
        _require_lever_controller(name, spec)
    comp = DeadZoneCompensator(polarity=spec.motor_friction.polarity) if options.wants_deadzone() else None
    builder = _resolve(name)
    if builder is not None:
        return builder(spec, dt_s, options, comp)
    pbuilder, arg = _resolve_prefix(name)
    if pbuilder is not None:
        return pbuilder(arg, spec, dt_s, options, comp)
    if name in PRESETS:
        d = design(spec, PRESETS[name], name=name)
    elif Path(name).suffix == ".json" or Path(name).exists():
        loader = _design_file_loader(name)
        if loader is not None:
            return loader(name, spec, dt_s, options, comp)
        d = design(spec, load_design_spec(name), name=Path(name).stem)
    else:
        known = ", ".join(list(PRESETS) + list(_STRUCTURES) + [f"{p}:ARG" for p in _PREFIXES])
        raise DesignError(f"unknown controller {name!r}: not a preset or structure ({known}) nor a file")
    aw = options.anti_windup
    ctrl = make_controller(d, dt_s, options.voltage_limit_V, anti_windup=aw, deadzone=comp)
    return ctrl, {**d.to_json(), "deadzone_comp": comp is not None, "anti_windup": aw}


def _build_pid(spec, dt_s: float, options: ControllerOptions, deadzone):
    from .runtime import Cascade, design_cascade

    gains = design_cascade(spec)
    ctrl = Cascade(gains, dt_s, options.voltage_limit_V, anti_windup=options.anti_windup, deadzone=deadzone)
    return ctrl, {"name": "pid", "structure": "cascade", "gains": gains.__dict__, "deadzone_comp": deadzone is not None}


register_structure("pid", _build_pid)

#: the controller a command runs when none is named, per layout: the thesis' best design (Sec. 4.6)
#: on its direct-drive beam, the lever-arm rig's own LQR (control/lever_arm.py) on a BB01
DEFAULT_CONTROLLER = {"direct": "4.6", "lever_arm": "lqr"}
#: what a lever-arm spec takes: its LQRs by name, an open-loop prefix, a lever-arm design file
LEVER_STRUCTURES = ("lqr", "lqr-ee222")
LEVER_PREFIXES = ("constant",)
LEVER_DESIGN_FILE = "lever_lqr"


def default_controller(spec) -> str:
    """The name of the controller run on ``spec``'s rig when none is given (:data:`DEFAULT_CONTROLLER`)."""
    return DEFAULT_CONTROLLER[getattr(spec, "layout", "direct")]


def lever_controllers() -> str:
    """The controllers a lever-arm spec takes, as a refusal names them."""
    return ", ".join([*LEVER_STRUCTURES, *(f"{p}:V" for p in LEVER_PREFIXES),
                      "a design JSON of 'ballbeam design --spec bb01 --save'"])


def _require_lever_controller(name: str, spec) -> None:
    """DesignError (one line) for a controller that knows only the thesis' direct-drive beam."""
    from .presets import DesignError

    if name in LEVER_STRUCTURES or name.partition(":")[0] in LEVER_PREFIXES and ":" in name:
        return
    if Path(name).suffix == ".json" or Path(name).exists():
        from ballbeam.models.files import read_json
        try:
            data = read_json(name, "design")
        except (OSError, ValueError):
            data = None
        if isinstance(data, dict) and data.get("structure") == LEVER_DESIGN_FILE:
            return
        what = f"design file {name!r} is not a lever-arm design"
    else:
        what = f"controller {name!r} is for the thesis' direct-drive beam"
    raise DesignError(f"{what}; a lever-arm spec ({spec.source}) takes {lever_controllers()}")


# the lever-arm layout's LQRs (control/lever_arm.py; ``lqr`` its default) and their design files
register_structure("lqr", "ballbeam.control.lever_arm:build_lqr")
register_structure("lqr-ee222", "ballbeam.control.lever_arm:build_lqr_ee222")
register_design_file(LEVER_DESIGN_FILE, "ballbeam.control.lever_design:build_from_file")

# the constrained and nonlinear structures (control/mpc.py, feedback_linearisation.py, sliding_mode.py):
# by name, so that OSQP is imported only when the MPC is asked for
for _name in ("mpc", "feedback-linearisation", "sliding-mode"):
    register_structure(_name, f"ballbeam.control.nonlinear_design:build_{_name.replace('-', '_')}")
for _structure in ("mpc", "feedback_linearisation", "sliding_mode"):
    register_design_file(_structure, "ballbeam.control.nonlinear_design:build_from_file")
# open-loop: constant:V, a held motor voltage (control/open_loop.py)
register_prefix("constant", "ballbeam.control.open_loop:build_constant")
