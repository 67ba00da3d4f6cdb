"""Whole physics steps of a control period: the computation delay in physics substeps.

Pure arithmetic, so that the MuJoCo plants import it without the linear model's python-control
(a second or two at the start of a process such as the live streamer's worker).
"""

from __future__ import annotations

__all__ = ["delay_substeps"]


def delay_substeps(delay_s: float, dt_s: float, substeps: int) -> int:
    """The computation delay as a whole number of physics substeps (ValueError otherwise)."""
    if not 0.0 <= delay_s < dt_s:
        raise ValueError(f"the computation delay must lie in [0, {dt_s}) s, got {delay_s}")
    h = dt_s / substeps
    n = round(delay_s / h)
    if abs(n * h - delay_s) > 1e-9:
        raise ValueError(f"the computation delay {delay_s} s is not a multiple of the physics step {h} s")
    return int(n)
