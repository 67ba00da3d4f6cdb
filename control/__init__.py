"""ballbeam.control

Also the guard against a shadowed python-control: the repository's ``control/`` folder (this package)
installs as ``ballbeam.control``, but Python run from the checkout's root puts the current folder first
on ``sys.path``, where ``import control`` finds this folder instead of python-control. Any other
``control`` module or package ahead of python-control on the path does the same. Either way the import
of ``ballbeam.control`` (so of every ``ballbeam`` layer above it, and the command line) stops at once
with one line naming the folder and the fix, instead of a later ``module 'control' has no attribute
'lqr'``.
"""

from __future__ import annotations

import os
from importlib.util import find_spec


class ShadowedControlError(ImportError):
    """``import control`` does not reach python-control (``name`` is ``"control"``, ``path`` where it went)."""


def _shadow_message(origin: str) -> str:
    where = os.path.dirname(origin) if os.path.basename(origin) == "__init__.py" else origin
    return (f"'import control' finds {where}, not python-control, because {os.path.dirname(where)} comes first "
            f"on sys.path; run Python from another folder, or as 'python -P' (or with PYTHONSAFEPATH=1), which "
            f"keeps the current folder off sys.path")


def _is_python_control(origin: str) -> bool:
    # python-control's own package: its statefbk.py holds lqr, place and acker (pyproject asks for >= 0.10.1)
    return os.path.basename(origin) == "__init__.py" and os.path.exists(os.path.join(os.path.dirname(origin),
                                                                                       "statefbk.py"))


def check_python_control() -> None:
    """Raise :class:`ShadowedControlError` (one line) when ``import control`` would not give python-control.

    Cheap (a path search, no import); a missing python-control is left to the import's own error.
    """
    found = find_spec("control")
    if found is None or not found.origin or found.origin in ("built-in", "frozen"):
        return
    if not _is_python_control(found.origin):
        raise ShadowedControlError(_shadow_message(found.origin), name="control", path=found.origin)


if __name__ == "control":      # this folder itself imported as 'control' (Python started in the checkout)
    raise ShadowedControlError(_shadow_message(os.path.abspath(__file__)), name="control", path=__file__)

check_python_control()
