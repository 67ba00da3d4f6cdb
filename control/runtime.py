"""Runtime controllers: the one small interface shared by the twin and the hardware loop.

Every controller has ``dt_s``, ``reset()`` and
``step(x_m, theta_rad, reference_m) -> voltage_V`` (the motor voltage, saturated at
``voltage_limit_V``), plus ``estimate()`` (a dict of its internal estimates, for logs).
``step`` raises :class:`MeasurementError` on a non-finite measurement or reference and
never returns a non-finite voltage.

Structures
----------
:class:`StateFeedback`
    Full state feedback; the velocities come from filtered backward differences.
:class:`FullObserver`
    Full-order observer (eq. 4.8), discretised by exact zero-order hold.
:class:`ReducedObserver`
    Reduced-order (Gopinath) observer of Sec. 4.2.3, discretised by exact zero-order hold.
:class:`Cascade`
    Ball-position PID around a beam-angle P loop: the baseline most labs start from.

All of them take the integral of the ball-position error when the design has one, with
optional anti-windup (conditional integration: the integral is frozen while the output is
saturated and the error would drive it further; the thesis has none), and optional
dead-zone compensation (Table 6.2 lookup) applied to the linear command before the limit.

The step functions use plain Python floats: a 1 kHz loop must not spend its period in
numpy's per-call overhead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Protocol, Sequence

import numpy as np

from ballbeam.models.spec import RigSpec

from . import design as dz
from .linear import PHYSICAL, ModelVariant, matrices
from .presets import Design

__all__ = [
    "Controller", "MeasurementError", "ControllerError", "StateFeedback", "FullObserver", "ReducedObserver",
    "Cascade", "CascadeGains", "design_cascade", "make_controller",
]


class MeasurementError(ValueError):
    """A non-finite measurement or reference reached a controller."""


class ControllerError(RuntimeError):
    """A controller that cannot go on (its solver raised): one line. ``rig run`` stops the board on it
    (stop reason ``controller_error``), ``simulate`` ends with the line and exit 2."""


class Controller(Protocol):
    """What the twin and the hardware loop need of a controller."""

    dt_s: float
    voltage_limit_V: float

    def reset(self) -> None: ...

    def step(self, x_m: float, theta_rad: float, reference_m: float) -> float: ...

    def estimate(self) -> dict[str, float]: ...


_isfinite = math.isfinite


def _check(x_m: float, theta_rad: float, reference_m: float) -> None:
    if not (_isfinite(x_m) and _isfinite(theta_rad) and _isfinite(reference_m)):
        raise MeasurementError(f"non-finite input to the controller: x={x_m!r}, theta={theta_rad!r}, "
                               f"reference={reference_m!r}")


def _rows(M: np.ndarray) -> list[list[float]]:
    return [[float(v) for v in r] for r in np.atleast_2d(M)]


class _Base:
    """Integral action, anti-windup, dead-zone compensation and the voltage limit."""

    def __init__(self, dt_s: float, voltage_limit_V: float, ki: float | None, anti_windup: bool,
                 deadzone: Callable[[float], float] | None):
        if not (dt_s > 0 and math.isfinite(dt_s)):
            raise ValueError(f"dt_s must be positive, got {dt_s!r}")
        if not (voltage_limit_V > 0 and math.isfinite(voltage_limit_V)):
            raise ValueError(f"voltage_limit_V must be positive, got {voltage_limit_V!r}")
        self.dt_s = float(dt_s)
        self.voltage_limit_V = float(voltage_limit_V)
        self.ki = None if ki is None else float(ki)
        self.anti_windup = bool(anti_windup)
        self.deadzone = deadzone
        self.xi = 0.0
        self.saturated = False
        self.last_linear_V = 0.0

    def _finish(self, u_state: float, x_m: float, reference_m: float) -> float:
        """Add integral action, limit, compensate; update the integral (forward Euler)."""
        lim = self.voltage_limit_V
        u = u_state
        ki = self.ki
        if ki is not None:
            u -= ki * self.xi
        if u > lim:
            u_sat, sat = lim, 1
        elif u < -lim:
            u_sat, sat = -lim, -1
        else:
            u_sat, sat = u, 0
        self.saturated = sat != 0
        self.last_linear_V = u_sat
        if ki is not None:
            err = x_m - reference_m
            # conditional integration: skip when the update would push deeper into saturation
            if not (self.anti_windup and sat != 0 and (-ki * err) * sat > 0):
                self.xi += self.dt_s * err
        out = u_sat
        if self.deadzone is not None and out != 0.0:
            out = self.deadzone(out)
            out = lim if out > lim else (-lim if out < -lim else out)
        return out

    def _reset_base(self) -> None:
        self.xi = 0.0
        self.saturated = False
        self.last_linear_V = 0.0

    #: names of :meth:`estimate_values`, in order
    estimate_names: tuple[str, ...] = ()

    def estimate_values(self) -> tuple[float, ...]:
        """The internal estimates as a tuple in the order of ``estimate_names`` (cheap, for logs)."""
        raise NotImplementedError

    def estimate(self) -> dict[str, float]:
        """The internal estimates by name (velocities, observer states, the integral)."""
        return dict(zip(self.estimate_names, self.estimate_values()))


class StateFeedback(_Base):
    """Full state feedback ``u = -K [x, x', theta, theta'] - ki x_I``.

    Parameters
    ----------
    K : (4,) array_like
        Gains in the standard order [x, x_dot, theta, theta_dot].
    ki : float or None
    dt_s : float
        Sample time (s).
    voltage_limit_V : float
    velocity_cutoff_Hz : float
        Corner of the first-order low-pass on the backward differences.
    anti_windup : bool
    deadzone : callable, optional
    """

    def __init__(self, K: Sequence[float], ki: float | None, dt_s: float, voltage_limit_V: float, *,
                 velocity_cutoff_Hz: float = 50.0, anti_windup: bool = True,
                 deadzone: Callable[[float], float] | None = None):
        super().__init__(dt_s, voltage_limit_V, ki, anti_windup, deadzone)
        k = [float(v) for v in np.asarray(K, dtype=float).ravel()]
        if len(k) != 4:
            raise ValueError(f"K needs 4 gains, got {len(k)}")
        self.K = k
        if not velocity_cutoff_Hz > 0:
            raise ValueError("velocity_cutoff_Hz must be positive")
        self.velocity_cutoff_Hz = float(velocity_cutoff_Hz)
        self._alpha = math.exp(-2.0 * math.pi * velocity_cutoff_Hz * dt_s)
        self.reset()

    def reset(self) -> None:
        self._reset_base()
        self._prev: tuple[float, float] | None = None
        self.vx = 0.0
        self.vth = 0.0

    def step(self, x_m: float, theta_rad: float, reference_m: float) -> float:
        _check(x_m, theta_rad, reference_m)
        prev = self._prev
        if prev is not None:
            a = self._alpha
            b = (1.0 - a) / self.dt_s
            self.vx = a * self.vx + b * (x_m - prev[0])
            self.vth = a * self.vth + b * (theta_rad - prev[1])
        self._prev = (x_m, theta_rad)
        k = self.K
        u = -(k[0] * x_m + k[1] * self.vx + k[2] * theta_rad + k[3] * self.vth)
        return self._finish(u, x_m, reference_m)

    estimate_names = ("x_dot", "theta_dot", "integral")

    def estimate_values(self) -> tuple[float, ...]:
        return self.vx, self.vth, self.xi


class _LTIObserver(_Base):
    """An observer ``z+ = Fd z + Gd [x, theta, u]`` in plain floats."""

    def _set_observer(self, F: np.ndarray, G: np.ndarray) -> None:
        n = F.shape[0]
        sysd_A, sysd_B = dz.discretize(F, G, self.dt_s)
        self.Fd = _rows(sysd_A)
        self.Gd = _rows(sysd_B)
        self._n = n

    def _advance(self, z: list[float], y0: float, y1: float, u: float) -> list[float]:
        Fd, Gd = self.Fd, self.Gd
        if self._n == 2:  # the reduced-order observer, unrolled: it runs in the 1 kHz loop
            f0, f1, g0, g1 = Fd[0], Fd[1], Gd[0], Gd[1]
            return [f0[0] * z[0] + f0[1] * z[1] + g0[0] * y0 + g0[1] * y1 + g0[2] * u,
                    f1[0] * z[0] + f1[1] * z[1] + g1[0] * y0 + g1[1] * y1 + g1[2] * u]
        out = []
        for i in range(self._n):
            fi, gi = Fd[i], Gd[i]
            s = gi[0] * y0 + gi[1] * y1 + gi[2] * u
            for j in range(self._n):
                s += fi[j] * z[j]
            out.append(s)
        return out


class FullObserver(_LTIObserver):
    """Full-order observer feedback (eq. 4.8-4.10), ``u = -K xhat - ki x_I``.

    The observer ``xhat' = (A - L C) xhat + L y + B u`` is discretised by exact zero-order
    hold at ``dt_s`` and fed the limited (linear) voltage the controller put out.

    Parameters
    ----------
    A : (4, 4), B : (4, 1), C : (2, 4)
        The model the observer runs on (standard state order).
    K : (4,), ki : float or None, L : (4, 2)
    dt_s, voltage_limit_V, anti_windup, deadzone : as :class:`StateFeedback`
    """

    def __init__(self, A, B, C, K, ki, L, dt_s: float, voltage_limit_V: float, *,
                 anti_windup: bool = True, deadzone: Callable[[float], float] | None = None):
        super().__init__(dt_s, voltage_limit_V, ki, anti_windup, deadzone)
        F, G = dz.full_observer_matrices(A, B, C, L)
        self._set_observer(F, G)
        self.K = [float(v) for v in np.asarray(K, dtype=float).ravel()]
        self.reset()

    def reset(self) -> None:
        self._reset_base()
        self.xhat = [0.0, 0.0, 0.0, 0.0]

    def step(self, x_m: float, theta_rad: float, reference_m: float) -> float:
        _check(x_m, theta_rad, reference_m)
        xh = self.xhat
        k = self.K
        u = -(k[0] * xh[0] + k[1] * xh[1] + k[2] * xh[2] + k[3] * xh[3])
        out = self._finish(u, x_m, reference_m)
        self.xhat = self._advance(xh, x_m, theta_rad, self.last_linear_V)
        return out

    estimate_names = ("xhat_x", "xhat_x_dot", "xhat_theta", "xhat_theta_dot", "integral")

    def estimate_values(self) -> tuple[float, ...]:
        xh = self.xhat
        return xh[0], xh[1], xh[2], xh[3], self.xi


class ReducedObserver(_LTIObserver):
    """Reduced-order observer feedback (Sec. 4.2.3), ``u = -(ka y + kb xhat_b) - ki x_I``.

    The measured states are ``y = [x, theta]``; the observer estimates ``[x', theta']``
    through the pseudo-state ``z = xhat_b - L y`` (eq. 4.16), discretised by exact
    zero-order hold.

    Parameters
    ----------
    A : (4, 4), B : (4, 1)
        The model in the reduced order [x, theta, x_dot, theta_dot].
    ka : (2,), kb : (2,), ki : float or None, L : (2, 2)
    dt_s, voltage_limit_V, anti_windup, deadzone : as :class:`StateFeedback`
    """

    def __init__(self, A, B, ka, kb, ki, L, dt_s: float, voltage_limit_V: float, *,
                 anti_windup: bool = True, deadzone: Callable[[float], float] | None = None):
        super().__init__(dt_s, voltage_limit_V, ki, anti_windup, deadzone)
        F, G = dz.reduced_observer_matrices(A, B, L, 2)
        self._set_observer(F, G)
        self.L = _rows(L)
        self.ka = [float(v) for v in np.asarray(ka, dtype=float).ravel()]
        self.kb = [float(v) for v in np.asarray(kb, dtype=float).ravel()]
        self.reset()

    def reset(self) -> None:
        self._reset_base()
        self.z = [0.0, 0.0]
        self._vb = (0.0, 0.0)
        self._started = False

    def step(self, x_m: float, theta_rad: float, reference_m: float) -> float:
        if not (_isfinite(x_m) and _isfinite(theta_rad) and _isfinite(reference_m)):
            _check(x_m, theta_rad, reference_m)   # raises MeasurementError
        L = self.L
        if not self._started:
            # start with zero velocity estimates: z = -L y
            self.z = [-(L[0][0] * x_m + L[0][1] * theta_rad), -(L[1][0] * x_m + L[1][1] * theta_rad)]
            self._started = True
        z = self.z
        vb0 = z[0] + L[0][0] * x_m + L[0][1] * theta_rad
        vb1 = z[1] + L[1][0] * x_m + L[1][1] * theta_rad
        ka, kb = self.ka, self.kb
        u = -(ka[0] * x_m + ka[1] * theta_rad + kb[0] * vb0 + kb[1] * vb1)
        out = self._finish(u, x_m, reference_m)
        self.z = self._advance(z, x_m, theta_rad, self.last_linear_V)
        self._vb = (vb0, vb1)
        return out

    estimate_names = ("xhat_x_dot", "xhat_theta_dot", "integral")

    def estimate_values(self) -> tuple[float, ...]:
        vb = self._vb
        return vb[0], vb[1], self.xi


@dataclass(frozen=True)
class CascadeGains:
    """Gains of the PID cascade.

    Outer loop: ``theta_ref = kp (r - x) + ki int(r - x) - kd x'``, limited to
    ``theta_ref_max_rad``. Inner loop: ``V = kp_inner (theta_ref - theta)``.
    """

    kp: float
    ki: float
    kd: float
    kp_inner: float
    theta_ref_max_rad: float


def angle_loop_gain(a: float, b: float, pole_rad_s: float) -> float:
    """The P gain (V/rad) of ``V = -kp theta`` on ``theta'' = a theta' + b V`` whose slow root is at
    ``-pole_rad_s`` (characteristic polynomial ``s^2 - a s + b kp``): ``kp = p (-a - p) / b``."""
    p = pole_rad_s
    if not 0 < p < -a:
        raise ValueError(f"inner_pole_rad_s must lie in (0, {-a:.1f})")
    return p * (-a - p) / b


def design_cascade(spec: RigSpec, *, inner_pole_rad_s: float = 10.0, outer_bandwidth_rad_s: float = 1.5,
                   outer_damping: float = 0.8, integral_time_s: float = 8.0,
                   variant: ModelVariant = PHYSICAL) -> CascadeGains:
    """Gains of the PID cascade from the linear model, loop by loop.

    The inner loop ``theta'' = a theta' + b V`` under ``V = kp_i (theta_ref - theta)`` has
    the characteristic polynomial ``s^2 - a s + b kp_i``; ``kp_i`` puts its slow root at
    ``-inner_pole_rad_s``. The outer loop treats the inner one as ideal, ``x'' = c theta``,
    and its PD part places ``s^2 + c kd s + c kp`` at ``outer_bandwidth_rad_s`` with
    ``outer_damping``; the integral acts with time constant ``integral_time_s``.
    """
    A, B, _, _ = matrices(spec, variant)
    c = A[1, 2]
    kp_i = angle_loop_gain(A[3, 3], B[3, 0], inner_pole_rad_s)
    w, z = outer_bandwidth_rad_s, outer_damping
    kp = w * w / c
    kd = 2 * z * w / c
    ki = kp / integral_time_s if integral_time_s > 0 else 0.0
    return CascadeGains(kp=kp, ki=ki, kd=kd, kp_inner=kp_i, theta_ref_max_rad=math.radians(10.0))


class Cascade(_Base):
    """Ball-position PID (derivative on the measurement) around a beam-angle P loop."""

    def __init__(self, gains: CascadeGains, dt_s: float, voltage_limit_V: float, *,
                 velocity_cutoff_Hz: float = 20.0, anti_windup: bool = True,
                 deadzone: Callable[[float], float] | None = None):
        super().__init__(dt_s, voltage_limit_V, None, anti_windup, deadzone)
        self.gains = gains
        self._alpha = math.exp(-2.0 * math.pi * velocity_cutoff_Hz * dt_s)
        self.reset()

    def reset(self) -> None:
        self._reset_base()
        self._prev_x: float | None = None
        self.vx = 0.0
        self.theta_ref = 0.0

    def step(self, x_m: float, theta_rad: float, reference_m: float) -> float:
        _check(x_m, theta_rad, reference_m)
        g = self.gains
        if self._prev_x is not None:
            a = self._alpha
            self.vx = a * self.vx + (1.0 - a) * (x_m - self._prev_x) / self.dt_s
        self._prev_x = x_m
        err = reference_m - x_m
        th_unsat = g.kp * err + g.ki * self.xi - g.kd * self.vx
        lim = g.theta_ref_max_rad
        th = lim if th_unsat > lim else (-lim if th_unsat < -lim else th_unsat)
        self.theta_ref = th
        u = g.kp_inner * (th - theta_rad)
        vlim = self.voltage_limit_V
        u_sat = vlim if u > vlim else (-vlim if u < -vlim else u)
        self.saturated = u_sat != u or th != th_unsat
        self.last_linear_V = u_sat
        if not (self.anti_windup and self.saturated):
            self.xi += self.dt_s * err
        out = u_sat
        if self.deadzone is not None and out != 0.0:
            out = self.deadzone(out)
            out = vlim if out > vlim else (-vlim if out < -vlim else out)
        return out

    estimate_names = ("x_dot", "theta_ref", "integral")

    def estimate_values(self) -> tuple[float, ...]:
        return self.vx, self.theta_ref, self.xi


def make_controller(design: Design, dt_s: float, voltage_limit_V: float, *, anti_windup: bool = True,
                    deadzone: Callable[[float], float] | None = None,
                    velocity_cutoff_Hz: float = 50.0) -> Controller:
    """The runtime controller of a :class:`~ballbeam.control.presets.Design`.

    The observer runs on the design's own model (as the thesis' did), so a design on the
    thesis' printed model also observes with it.
    """
    s = design.structure
    if s == "state_feedback":
        return StateFeedback(design.K_standard.ravel(), design.ki, dt_s, voltage_limit_V,
                             velocity_cutoff_Hz=velocity_cutoff_Hz, anti_windup=anti_windup, deadzone=deadzone)
    if s == "full_observer":
        if design.variant.order != "standard":
            raise ValueError("the full-order observer runs in the standard state order")
        return FullObserver(design.A, design.B, design.C, design.K.ravel(), design.ki, design.L, dt_s,
                            voltage_limit_V, anti_windup=anti_windup, deadzone=deadzone)
    if s == "reduced_observer":
        k = design.K.ravel()
        return ReducedObserver(design.A, design.B, k[:2], k[2:], design.ki, design.L, dt_s, voltage_limit_V,
                               anti_windup=anti_windup, deadzone=deadzone)
    raise ValueError(f"unknown structure {s!r}")
