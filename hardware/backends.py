"""Where :func:`open_board` finds a board backend by its name, without a side-effect import.

In this order:

1. :func:`register_backend` (a test's fake, a program's own board);
2. :data:`BUILTIN_BACKENDS`: backends of ballbeam's own that live above the hardware layer, named
   as ``"module:factory"`` strings and imported only when such a board is opened. The virtual
   board is the twin's (:mod:`ballbeam.twin.virtual`), and hardware never imports twin: the
   string is a plug-in's address, not an import (``tests/test_hardware_backends.py`` checks that
   each one resolves, lives in a layer above hardware, and that hardware imports none of them);
3. the ``ballbeam.boards`` entry-point group of installed packages (a third party's board);
4. otherwise a Quanser HIL card type (``q4``, ``q2_usb``, ``q8_usb``, ``qpid_e``, ... any card
   type string ``HIL.open`` takes): :func:`ballbeam.hardware.quanser.open_quanser_board`.

A factory is ``factory(spec, dt_s, **options) -> Board``: each backend takes its own options
(the virtual board its plant, seed, start and push; a Quanser card its id and clock) and
refuses any other in one line.
"""

from __future__ import annotations

import importlib
import re
from typing import Any, Callable

from .board import Board, BoardError
from .quanser import QUANSER_CARD_TYPES, open_quanser_board

__all__ = ["open_board", "register_backend", "BUILTIN_BACKENDS", "BOARD_KINDS", "ENTRY_POINT_GROUP",
           "resolve_backend"]

#: ballbeam's own backends above the hardware layer: kind -> ``"module:factory"`` (imported when opened)
BUILTIN_BACKENDS = {"virtual": "ballbeam.twin.virtual:open_virtual_board"}
#: the entry-point group an installed package names its board factories in
ENTRY_POINT_GROUP = "ballbeam.boards"
#: values of ``ballbeam rig --board``
BOARD_KINDS = tuple(BUILTIN_BACKENDS) + QUANSER_CARD_TYPES

_REGISTERED: dict[str, Callable[..., Board]] = {}


def register_backend(kind: str, factory: Callable[..., Board]) -> None:
    """Make ``open_board(kind, ...)`` call ``factory(spec, dt_s, **options)``."""
    _REGISTERED[str(kind)] = factory


def _load(address: str) -> Callable[..., Board]:
    module, _, attr = address.partition(":")
    try:
        return getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as exc:
        raise BoardError(f"board backend {address} cannot be loaded ({type(exc).__name__}: {exc})") from None


def resolve_backend(kind: str) -> Callable[..., Board] | None:
    """The factory of a backend kind that is not a Quanser card type; None when there is none."""
    if kind in _REGISTERED:
        return _REGISTERED[kind]
    if kind in BUILTIN_BACKENDS:
        return _load(BUILTIN_BACKENDS[kind])
    try:
        from importlib.metadata import entry_points
        eps = entry_points(group=ENTRY_POINT_GROUP)
    except Exception:  # noqa: BLE001 - a broken installation's metadata is not this board's failure
        return None
    for ep in eps:
        if ep.name == kind:
            try:
                return ep.load()
            except Exception as exc:  # noqa: BLE001
                raise BoardError(f"board backend {kind!r} ({ep.value}) cannot be loaded: {exc}") from None
    return None


def open_board(kind: str, spec, *, dt_s: float | None = None, **options: Any) -> Board:
    """A board of ``kind`` for the rig of ``spec`` (not yet opened: use ``with``, or let the loop open it).

    Parameters
    ----------
    kind : str
        ``"virtual"`` (the twin), a registered or installed backend, or a Quanser HIL card type
        (``"q4"``, ``"q2_usb"``, ``"q8_usb"``, ``"qpid_e"``, ...).
    spec : RigSpec
    dt_s : float, optional
        Control period (s); default ``1 / spec.sampling.control_rate_Hz``.
    **options
        The backend's own options: for the virtual board
        :class:`~ballbeam.twin.virtual.VirtualOptions` (``plant``, ``seed``, ``x0_m``, ``chain``,
        ``push``, ...), for a Quanser card :func:`~ballbeam.hardware.quanser.open_quanser_board`'s
        (``card_id``, ``use_hardware_clock``, ...).

    Raises
    ------
    BoardError
        For an unknown kind, or an option the backend does not take.
    """
    dt = float(dt_s) if dt_s is not None else 1.0 / spec.sampling.control_rate_Hz
    if not isinstance(kind, str) or not re.fullmatch(r"[a-z][a-z0-9_]*", kind):
        raise BoardError(f"unknown board {kind!r}: {', '.join(BUILTIN_BACKENDS)} or a Quanser card type "
                         f"({', '.join(QUANSER_CARD_TYPES)})")
    factory = resolve_backend(kind)
    try:
        if factory is None:
            return open_quanser_board(spec, dt, card_type=kind, **options)
        return factory(spec, dt, **options)
    except TypeError as exc:     # an option this backend does not take
        raise BoardError(f"{kind} board: {exc}") from None
