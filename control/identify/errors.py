"""The identification's error type, below every module of the package that raises it."""

from __future__ import annotations

__all__ = ["IdentificationError"]


class IdentificationError(ValueError):
    """Data or a request that identification cannot use; the message says why."""
