"""The result of an identification."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .blocks import _parse_entry
from .data import STATES, fit_percent

__all__ = ["IdentificationResult", "json_ready"]


def json_ready(v):
    """``v`` with numpy scalars and arrays as Python numbers and lists, NaN and infinities as None (so that
    ``json.dumps`` writes strict JSON), dict keys as strings; nested dicts, lists and tuples alike."""
    if isinstance(v, dict):
        return {str(k): json_ready(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [json_ready(x) for x in v]
    if isinstance(v, np.ndarray):
        return json_ready(v.tolist())
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, np.integer):
        return int(v)
    return v


# --------------------------------------------------------------------------------------
# result
# --------------------------------------------------------------------------------------
@dataclass
class IdentificationResult:
    """What :func:`identify` found.

    Attributes
    ----------
    method : "grey", "structured" or "black"
    A, B : ndarray
        Continuous-time plant, states [x, x_dot, theta, theta_dot], input u (V); B is (4, 1).
    C, D : ndarray
        Outputs x and theta.
    parameters : dict
        Grey box: physical parameters (names in :data:`GREY_PARAMETERS`); otherwise the free
        entries by name (``"A[3,0]"``).
    stderr : dict
        Standard error of each parameter and of each free or derived matrix entry.
    fit_percent : dict
        ``{"x": ..., "theta": ...}`` (%), by the simulation named in ``fit_kind``.
    fit_kind : str
    dt_s : float
    n_samples : int
    elapsed_s : float
    details : dict
        Method-specific extras (subspace estimate, disturbance models, iterations...).
    warnings : list of str
        Why the result should not be trusted, one sentence each (:mod:`~.checks`); empty when none applies.
    """

    method: str
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    parameters: dict[str, float]
    stderr: dict[str, float]
    fit_percent: dict[str, float]
    fit_kind: str
    dt_s: float
    n_samples: int
    elapsed_s: float = 0.0
    details: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    def entry(self, name: str) -> float:
        """A matrix entry by name, e.g. ``"A[3,0]"`` or ``"B[3]"``."""
        i, j = _parse_entry(name)
        return float(self.B[i, 0] if j is None else self.A[i, j])

    def to_json(self) -> dict:
        """One JSON-ready object: A, B (nested lists), parameters, stderr, fit_percent, ..."""
        return json_ready({
            "method": self.method, "states": list(STATES), "inputs": ["u"], "outputs": ["x", "theta"],
            "A": self.A, "B": self.B, "C": self.C, "D": self.D,
            "parameters": self.parameters, "stderr": self.stderr, "fit_percent": self.fit_percent,
            "fit_kind": self.fit_kind, "dt_s": self.dt_s, "n_samples": self.n_samples,
            "rate_Hz": 1.0 / self.dt_s if self.dt_s else None, "duration_s": (self.n_samples - 1) * self.dt_s,
            "elapsed_s": self.elapsed_s, "details": self.details, "warnings": list(self.warnings),
        })
