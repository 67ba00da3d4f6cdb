"""The command line's own error type, in a module of its own so that ``cli``, ``_args``,
``_validate``, ``_lever`` and the ``cmd_*`` modules all import it from below (no cycle through
``cli``)."""

from __future__ import annotations

__all__ = ["UserError"]


class UserError(Exception):
    """Bad input from the user: printed as one line, exit code 2."""
