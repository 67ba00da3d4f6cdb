"""Sliding-mode control with a boundary layer, on the physical linear model.

The sliding variable
--------------------
In deviation coordinates about the reference's equilibrium, ``e = [x - r, x', theta,
theta']`` and ``du = V - u_ss + dhat`` (``u_ss = -A[3,0] r / B[3]`` holds the ball at the
reference, ``dhat`` is the observer's input-disturbance estimate), the model is
``e' = A e + B du``. The sliding variable is ``s = S e`` with Ackermann's formula for
sliding surfaces (Ackermann and Utkin 1998)::

    S = [0 0 0 1] [B, AB, A^2 B, A^3 B]^-1 P(A),   P(s) = prod (s - p_i), i = 1..3,

which makes ``S B = 1`` and puts the motion on ``s = 0`` at the poles ``p_i``
(``sliding_poles``). ``s`` is in V s.

The law
-------
``du = -S A e - eta sat(s / phi)``: the equivalent control plus a switching term of
``eta`` volts, softened into a boundary layer of half-width ``phi``. Outside the layer
``s s' <= -(eta - |delta|) |s|`` for a matched disturbance ``|delta| < eta`` (the dead
zone's residue after compensation, friction, the model's nonlinearity), so ``s`` reaches the
layer in at most ``(|s0| - phi) / (eta - |delta|)`` seconds and stays; inside it the law is
linear, ``s' = -(eta/phi) s``, so the loop has the poles ``p_i`` and ``-eta/phi`` and the
dead zone cannot make it chatter (a plain ``sign`` would switch at the sample rate around
a dead band that the compensation only approximates).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ballbeam.models.spec import RigSpec

from .design import MAX_POLE_RAD_S, POLE_WHY
from .linear import PHYSICAL, matrices
from .nonlinear_design import ObservedLaw, RateObserver, motor_limit_V

__all__ = ["SMCDesign", "SlidingMode", "sliding_surface"]


def sliding_surface(A, B, poles) -> np.ndarray:
    """``S`` (1 x n) by Ackermann's formula for sliding surfaces: ``S B = 1``, motion on ``s = 0`` at ``poles``."""
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float).reshape(-1, 1)
    n = A.shape[0]
    p = np.asarray(poles, dtype=complex)
    if p.size != n - 1:
        raise ValueError(f"a sliding surface of an order-{n} plant needs {n - 1} poles, got {p.size}")
    ctrb = np.hstack([np.linalg.matrix_power(A, k) @ B for k in range(n)])
    e = np.zeros(n)
    e[-1] = 1.0
    c = np.real(np.poly(p))
    PA = sum(ci * np.linalg.matrix_power(A, n - 1 - i) for i, ci in enumerate(c))
    return (np.linalg.solve(ctrb.T, e) @ PA).reshape(1, -1)


#: the switching gain is volts at the motor: --voltage-limit's own bound (100 V; the rig's motor takes
#: 24 V), beyond which the switching term only saturates the output
MAX_ETA_V = 100.0
ETA_WHY = "volts at the motor: the rig's motor takes 24 V, and --voltage-limit at most 100 V"


@dataclass(frozen=True)
class SMCDesign:
    """A sliding-mode design (``ballbeam design --structure sliding_mode``).

    Attributes
    ----------
    sliding_poles : 3 floats (or conjugate pairs)
        Poles of the motion on ``s = 0`` (rad/s).
    eta_V : float
        Switching gain (V): the largest matched disturbance it rejects.
    layer_rate_rad_s : float
        ``eta / phi``: the rate at which ``s`` decays inside the boundary layer.
    """

    sliding_poles: tuple = (-1.5, -2.0, -2.5)
    eta_V: float = 3.0
    layer_rate_rad_s: float = 20.0

    structure = "sliding_mode"

    def __post_init__(self):
        p = np.asarray(self.sliding_poles, dtype=complex)
        if p.size != 3 or np.any(~np.isfinite(p)) or np.any(p.real >= 0):
            raise ValueError(f"sliding_poles: 3 poles with negative real parts, got {self.sliding_poles!r}")
        if np.any(np.abs(p) > MAX_POLE_RAD_S):
            raise ValueError(f"sliding_poles: |p| at most {MAX_POLE_RAD_S:g} rad/s, got {self.sliding_poles!r} "
                             f"({POLE_WHY})")
        if not np.allclose(np.sort_complex(p), np.sort_complex(p.conj())):
            raise ValueError("sliding_poles: complex poles must come in conjugate pairs")
        if not (self.eta_V > 0 and math.isfinite(self.eta_V) and self.eta_V <= MAX_ETA_V):
            raise ValueError(f"eta_V must lie in (0, {MAX_ETA_V:g}] V, got {self.eta_V!r} ({ETA_WHY})")
        if not (self.layer_rate_rad_s > 0 and math.isfinite(self.layer_rate_rad_s)
                and self.layer_rate_rad_s <= MAX_POLE_RAD_S):
            raise ValueError(f"layer_rate_rad_s must lie in (0, {MAX_POLE_RAD_S:g}] rad/s, got "
                             f"{self.layer_rate_rad_s!r} ({POLE_WHY})")

    @property
    def phi(self) -> float:
        """Boundary-layer half-width ``eta / layer_rate`` (V s)."""
        return self.eta_V / self.layer_rate_rad_s

    def build(self, spec: RigSpec, dt_s: float, voltage_limit_V: float, *,
              deadzone: Callable[[float], float] | None = None, anti_windup: bool = True) -> "SlidingMode":
        return SlidingMode(self, spec, dt_s, voltage_limit_V, deadzone=deadzone)


class SlidingMode(ObservedLaw):
    """The runtime sliding-mode controller (``reset``, ``step(x, theta, r) -> V``, ``estimate``)."""

    extra_estimate = "s"

    def __init__(self, d: SMCDesign, spec: RigSpec, dt_s: float, voltage_limit_V: float, *,
                 deadzone: Callable[[float], float] | None = None):
        if not (dt_s > 0 and math.isfinite(dt_s)):
            raise ValueError(f"dt_s must be positive, got {dt_s!r}")
        self.design = d
        self.dt_s = float(dt_s)
        self.voltage_limit_V = motor_limit_V(spec, voltage_limit_V)
        self.deadzone = deadzone
        A, B, _, _ = matrices(spec, PHYSICAL)
        self.A, self.B = A, B
        S = sliding_surface(A, B, d.sliding_poles)
        self.S = [float(v) for v in S.ravel()]
        self.SA = [float(v) for v in (S @ A).ravel()]
        self.a30, self.b3 = float(A[3, 0]), float(B[3, 0])
        self.eta = float(d.eta_V)
        self.phi = float(d.phi)
        self.observer = RateObserver(spec, dt_s)
        self.reset()

    def reset(self) -> None:
        self.observer.reset()
        self.s = 0.0
        self.u_lin = 0.0

    def law(self, x: float, xd: float, th: float, thd: float, r: float, d: float = 0.0) -> float:
        """The unlimited voltage for a full state; sets ``self.s``."""
        e0 = x - r
        S, SA = self.S, self.SA
        s = S[0] * e0 + S[1] * xd + S[2] * th + S[3] * thd
        self.s = s
        q = s / self.phi
        sat = 1.0 if q > 1.0 else (-1.0 if q < -1.0 else q)
        du = -(SA[0] * e0 + SA[1] * xd + SA[2] * th + SA[3] * thd) - self.eta * sat
        return -self.a30 * r / self.b3 - d + du

    def describe(self) -> dict:
        return {"S": self.S, "eta_V": self.eta, "phi_V_s": self.phi, "u_limit_V": self.voltage_limit_V}
