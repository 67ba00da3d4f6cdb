"""One controller design stepped for many simulations at once (numpy over the batch).

:class:`BatchController` is the vectorised twin of :func:`ballbeam.control.runtime.make_controller`:
the same structures, discretisations, integral action, anti-windup and dead-zone
compensation, with measurements and outputs as arrays of shape ``(nsim,)``. It serves the
Monte-Carlo runs of :mod:`ballbeam.twin.montecarlo` over ``mujoco.batch``; a test checks it
against the scalar controllers sample by sample.

:class:`ScalarBank` is the fallback for every other controller (``pid``, ``mpc``, the lever-arm
LQR with its reference feedforward, ...): one scalar runtime controller per simulation, each built
by :func:`~ballbeam.control.construct.build_controller` as ``ballbeam simulate`` builds it, behind
the same ``step`` on arrays.
"""

from __future__ import annotations

import math

import numpy as np

from . import design as dz
from .deadzone import DeadZoneCompensator
from .presets import Design

__all__ = ["BatchController", "ScalarBank"]


class BatchController:
    """A :class:`~ballbeam.control.presets.Design` for ``nsim`` simulations.

    Parameters
    ----------
    design : Design
    nsim : int
    dt_s : float
    voltage_limit_V : float
    anti_windup : bool
    deadzone : DeadZoneCompensator, optional
    velocity_cutoff_Hz : float
        For the state-feedback structure (filtered differences).
    """

    def __init__(self, design: Design, nsim: int, dt_s: float, voltage_limit_V: float, *,
                 anti_windup: bool = True, deadzone: DeadZoneCompensator | None = None,
                 velocity_cutoff_Hz: float = 50.0):
        self.structure = design.structure
        self.nsim = int(nsim)
        self.dt_s = float(dt_s)
        self.voltage_limit_V = float(voltage_limit_V)
        self.ki = design.ki
        self.anti_windup = anti_windup
        self.deadzone = deadzone
        k = design.K.ravel()
        if self.structure == "state_feedback":
            self.K = design.K_standard.ravel()
            self.alpha = math.exp(-2.0 * math.pi * velocity_cutoff_Hz * dt_s)
        elif self.structure == "full_observer":
            self.K = k
            F, G = dz.full_observer_matrices(design.A, design.B, design.C, design.L)
            self.Fd, self.Gd = dz.discretize(F, G, dt_s)
        elif self.structure == "reduced_observer":
            self.ka, self.kb = k[:2], k[2:]
            self.L = np.asarray(design.L, dtype=float)
            F, G = dz.reduced_observer_matrices(design.A, design.B, design.L, 2)
            self.Fd, self.Gd = dz.discretize(F, G, dt_s)
        else:
            raise ValueError(f"unknown structure {self.structure!r}")
        self.reset()

    def reset(self) -> None:
        n = self.nsim
        self._y, self._inp = np.empty((n, 2)), np.empty((n, 3))     # the observers' inputs, filled in place
        self._r, self._r_of = None, None
        self.xi = np.zeros(n)
        self.started = False
        self.prev = None
        self.v = np.zeros((n, 2))
        self.xhat = np.zeros((n, 4))
        self.z = np.zeros((n, 2))

    def _finish(self, u: np.ndarray, x: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lim = self.voltage_limit_V
        if self.ki is not None:
            u = u - self.ki * self.xi
        u_sat = np.minimum(np.maximum(u, -lim), lim)          # np.clip's values, without its overhead
        sat = np.sign(u - u_sat)
        if self.ki is not None:
            err = x - r
            grow = (-self.ki * err) * sat > 0
            keep = self.anti_windup & (sat != 0) & grow
            self.xi = np.where(keep, self.xi, self.xi + self.dt_s * err)
        out = u_sat
        if self.deadzone is not None:
            out = np.minimum(np.maximum(self.deadzone.many(u_sat), -lim), lim)
        return out, u_sat

    def step(self, x_m: np.ndarray, theta_rad: np.ndarray, reference_m) -> np.ndarray:
        """Motor voltages (V) for the measurements of every simulation; raises on non-finite input."""
        x = np.asarray(x_m, dtype=float)
        th = np.asarray(theta_rad, dtype=float)
        if reference_m is not self._r_of:      # the same reference object tick after tick: broadcast once
            self._r, self._r_of = np.broadcast_to(np.asarray(reference_m, dtype=float), x.shape), reference_m
        r = self._r
        # a sum is finite only if every term is (a NaN or an inf makes it NaN or inf)
        if not (math.isfinite(np.add.reduce(x)) and math.isfinite(np.add.reduce(th))
                and math.isfinite(np.add.reduce(r))):
            from .runtime import MeasurementError
            raise MeasurementError("non-finite input to the batch controller")
        s = self.structure
        if s == "state_feedback":
            if self.prev is not None:
                a = self.alpha
                b = (1.0 - a) / self.dt_s
                self.v[:, 0] = a * self.v[:, 0] + b * (x - self.prev[0])
                self.v[:, 1] = a * self.v[:, 1] + b * (th - self.prev[1])
            self.prev = (x.copy(), th.copy())
            k = self.K
            u = -(k[0] * x + k[1] * self.v[:, 0] + k[2] * th + k[3] * self.v[:, 1])
            out, _ = self._finish(u, x, r)
            return out
        y, inp = self._y, self._inp
        y[:, 0] = x
        y[:, 1] = th
        inp[:, 0] = x
        inp[:, 1] = th
        if s == "full_observer":
            u = -(self.xhat @ self.K)
            out, u_lin = self._finish(u, x, r)
            inp[:, 2] = u_lin
            self.xhat = self.xhat @ self.Fd.T + inp @ self.Gd.T
            return out
        if not self.started:
            self.z = -(y @ self.L.T)
            self.started = True
        vb = self.z + y @ self.L.T
        u = -(y @ self.ka + vb @ self.kb)
        out, u_lin = self._finish(u, x, r)
        inp[:, 2] = u_lin
        self.z = self.z @ self.Fd.T + inp @ self.Gd.T
        return out


class ScalarBank:
    """One scalar runtime controller per simulation behind :class:`BatchController`'s ``step``.

    Each is ``build_controller(name, spec, dt_s, options)`` (``options`` a
    :class:`~ballbeam.control.construct.ControllerOptions`: for the lever-arm LQR its ``reference``
    sets the feedforward, as in ``ballbeam simulate``): the first built, the others deep copies of
    it before its first step (a design is computed once, not once per simulation), or each built
    where a controller cannot be copied (the MPC's solver)."""

    def __init__(self, name: str, spec, nsim: int, dt_s: float, options):
        import copy

        from .construct import build_controller

        first = build_controller(name, spec, dt_s, options)[0]
        try:
            rest = [copy.deepcopy(first) for _ in range(int(nsim) - 1)]
        except TypeError:          # e.g. a handle to a compiled solver
            rest = [build_controller(name, spec, dt_s, options)[0] for _ in range(int(nsim) - 1)]
        self.ctrls = [first, *rest]
        self._steps = [c.step for c in self.ctrls]
        self._out = np.empty(int(nsim))

    def step(self, x, th, ref) -> np.ndarray:
        # tolist() gives the Python floats that float() of each element gives, in one call
        self._out[:] = [f(a, b, r) for f, a, b, r in zip(self._steps, x.tolist(), th.tolist(), ref.tolist())]
        return self._out
