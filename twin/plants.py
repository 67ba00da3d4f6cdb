"""The plants a scenario can run on: the linear model, the nonlinear equations, the MuJoCo twin.

Every plant advances one control period per :meth:`step` with the motor voltage held
(zero-order hold) and an optional push on the ball along the beam (N), and exposes the
true ball position and beam angle through ``observe()``; ``step`` also returns them.
The MuJoCo plant is in :mod:`ballbeam.twin.mujoco_plant`.

:class:`LinearPlant`
    The physically signed 4-state model (Ch. 3, with the sign of rig-facts), exactly
    discretised at the control period. No friction, no inductance, no end stops beyond a
    flag.
:class:`NonlinearPlant`
    The thesis' nonlinear equations (3.5, 3.11, 3.13) with the physical coupling sign:
    ``rf x'' = g sin(theta) + F/M``, ``J_bm theta'' = K I + M g x cos(theta) - b theta' - tau_f``,
    ``L I' = V - R I - Ke theta'``; the motor's friction (Table 6.2 fit, models.friction) and the
    ball's rolling resistance ``c_rr M g`` (``ball.rolling_resistance_coefficient``) when
    ``friction`` is on, end stops at the travel limits. Integrated semi-implicitly at
    ``substeps`` per control period, the current exactly (see :class:`MotorElectrics`).
"""

from __future__ import annotations

import math

import numpy as np

from ballbeam.control.design import discretize
from ballbeam.control.linear import PHYSICAL, ModelVariant, matrices
from ballbeam.models.friction import FrictionLaw
from ballbeam.models.mjcf import physics_dt_s_for
from ballbeam.models.spec import RigSpec

from .substeps import delay_substeps

__all__ = ["LinearPlant", "NonlinearPlant", "IvpPlant", "MotorElectrics", "damping_and_friction", "delay_substeps",
           "physics_substeps"]


def damping_and_friction(spec: RigSpec, friction: bool) -> tuple[float, float, float]:
    """(viscous N m s/rad, Coulomb level for theta' > 0, for theta' < 0, N m) at the output shaft.

    With friction off: the damping the linear model uses (Sec. 6.2.2) and no Coulomb term.
    With friction on: the fit of Table 6.2 (``spec.motor_friction``, :mod:`ballbeam.models.friction`).
    """
    law = FrictionLaw.from_spec(spec, friction)
    return law.viscous_N_m_s_per_rad, law.coulomb_positive_N_m, law.coulomb_negative_N_m


def physics_substeps(dt_s: float, physics_dt_s: float) -> int:
    """Physics steps per control period (ValueError unless ``physics_dt_s`` divides ``dt_s``)."""
    h = float(physics_dt_s)
    if not h > 0:
        raise ValueError(f"the physics step must be positive, got {h}")
    n = dt_s / h
    if abs(n - round(n)) > 1e-9 or round(n) < 1:
        raise ValueError(f"the physics step {h} s does not divide the control period {dt_s} s")
    return int(round(n))


class MotorElectrics:
    """The armature circuit ``L dI/dt + R I = V - Ke w``, integrated exactly over a step.

    With ``V`` and ``w`` held over a step of ``h`` seconds the current relaxes to
    ``I_ss = (V - Ke w) / R`` with the time constant ``tau = L / R``:
    ``I(h) = I_ss + (I0 - I_ss) exp(-h / tau)``. :meth:`step` returns the mean current over
    the step (what the torque ``K I`` delivers on average), so the update is stable at any
    step, also steps longer than the 0.34 ms time constant. ``inductance=False`` gives the
    quasi-static ``I = I_ss`` of the 4-state model.
    """

    def __init__(self, spec: RigSpec, h_s: float, inductance: bool = True):
        m = spec.motor
        self.R = m.resistance_ohm
        self.Ke = m.back_emf_V_s_per_rad
        self.K = m.torque_constant_N_m_per_A
        self.h = float(h_s)
        self.inductance = bool(inductance) and m.inductance_H > 0
        tau = m.inductance_H / m.resistance_ohm
        self.decay = math.exp(-self.h / tau) if self.inductance else 0.0
        # mean of exp(-t/tau) over [0, h], divided by h
        self.mean_factor = (tau / self.h) * (1.0 - self.decay) if self.inductance else 0.0
        self.current_A = 0.0

    def reset(self, current_A: float = 0.0) -> None:
        self.current_A = float(current_A)

    def step(self, voltage_V: float, speed_rad_s: float) -> float:
        """Advance one step; return the mean current (A) over it."""
        i_ss = (voltage_V - self.Ke * speed_rad_s) / self.R
        d = self.current_A - i_ss
        mean = i_ss + d * self.mean_factor
        self.current_A = i_ss + d * self.decay
        return mean


class LinearPlant:
    """The physically signed linear model, exact ZOH at the control period ``dt_s``.

    Inputs: motor voltage and a push on the ball (N), which enters as ``x'' += F/(M rf)``.
    """

    name = "linear"

    def __init__(self, spec: RigSpec, dt_s: float, variant: ModelVariant = PHYSICAL, *, delay_s: float = 0.0):
        A, B, _, _ = matrices(spec, variant)
        if variant.order != "standard":
            raise ValueError("the linear plant runs in the standard state order")
        if not 0.0 <= delay_s < dt_s:
            raise ValueError(f"delay_s must lie in [0, dt_s), got {delay_s}")
        Bp = np.zeros((4, 1))
        Bp[1, 0] = 1.0 / (spec.ball.mass_kg * spec.rolling_factor)
        Bu = np.hstack([B, Bp])
        Ad, Bd = discretize(A, Bu, dt_s)
        # with a delay d the old voltage acts for d, the new for dt - d (exact):
        # x+ = Ad x + Ad2 Bd1 u_old + Bd2 u_new, Ad2/Bd2 over dt - d, Bd1 over d
        if delay_s > 0:
            Ad1, Bd1 = discretize(A, Bu, delay_s)
            Ad2, Bd2 = discretize(A, Bu, dt_s - delay_s)
            Bold, Bnew = Ad2 @ Bd1, Bd2
        else:
            Bold, Bnew = np.zeros_like(Bd), Bd
        self._Ad = Ad.tolist()
        self._Bd = Bnew.tolist()
        self._Bo = Bold.tolist()
        self.delay_s = float(delay_s)
        self.dt_s = float(dt_s)
        self.travel_m = spec.limits.ball_travel_m
        self.reset()

    def reset(self, x_m: float = 0.0, theta_rad: float = 0.0, x_dot: float = 0.0, theta_dot: float = 0.0) -> None:
        self.s = [float(x_m), float(x_dot), float(theta_rad), float(theta_dot)]
        self.left_beam = abs(x_m) >= self.travel_m
        self.current_A = 0.0
        self._u_old = 0.0

    def step(self, motor_V: float, push_N: float = 0.0) -> tuple[float, float]:
        """Advance one period; return the new (x m, theta rad) as :meth:`observe` would."""
        s, Ad, Bd, Bo, uo = self.s, self._Ad, self._Bd, self._Bo, self._u_old
        self.s = [Ad[i][0] * s[0] + Ad[i][1] * s[1] + Ad[i][2] * s[2] + Ad[i][3] * s[3]
                  + Bd[i][0] * motor_V + Bo[i][0] * uo + (Bd[i][1] + Bo[i][1]) * push_N for i in range(4)]
        self._u_old = motor_V
        if abs(self.s[0]) >= self.travel_m:
            self.left_beam = True
        return self.s[0], self.s[2]

    def observe(self) -> tuple[float, float]:
        return self.s[0], self.s[2]

    def full_state(self) -> tuple[float, float, float, float]:
        return tuple(self.s)


class NonlinearPlant:
    """The nonlinear equations of Ch. 3 with the physical sign, friction and inductance."""

    name = "nonlinear"

    def __init__(self, spec: RigSpec, dt_s: float, *, substeps: int | None = None, friction: bool = True,
                 inductance: bool = True, delay_s: float = 0.0, physics_dt_s: float | None = None):
        self.dt_s = float(dt_s)
        self.n = int(substeps) if substeps is not None else physics_substeps(self.dt_s, physics_dt_s_for(spec, physics_dt_s))
        self.h = self.dt_s / self.n
        self.physics_dt_s = self.h
        self.delay_steps = delay_substeps(delay_s, self.dt_s, self.n)
        self.g = spec.environment.gravity_m_s2
        self.rf = spec.rolling_factor
        self.M = spec.ball.mass_kg
        #: the ball's torque on the beam per metre of travel, M g (N): 0 takes the ball off the beam's dynamics
        self.ball_torque_N = self.M * self.g
        #: the ball's rolling resistance on the wires per unit mass, c_rr g (m/s^2); with the motor's friction
        self.rolling_resistance_m_s2 = (spec.ball.rolling_resistance_coefficient * self.g) if friction else 0.0
        self.J = spec.inertia_total_kg_m2
        self.b, self.c_pos, self.c_neg = damping_and_friction(spec, friction)
        self.K = spec.motor.torque_constant_N_m_per_A
        self.motor = MotorElectrics(spec, self.h, inductance)
        # quasi-static current (no inductance): the back-EMF is a damping K Ke/R, taken implicitly with b;
        # with the inductance the current is exact over a step with the speed at its start (as the twin's)
        self._bemf = 0.0 if self.motor.inductance else self.K * spec.motor.back_emf_V_s_per_rad / spec.motor.resistance_ohm
        self.travel_m = spec.limits.ball_travel_m
        self.reset()

    def reset(self, x_m: float = 0.0, theta_rad: float = 0.0, x_dot: float = 0.0, theta_dot: float = 0.0) -> None:
        self.x, self.xd, self.th, self.thd = float(x_m), float(x_dot), float(theta_rad), float(theta_dot)
        self.motor.reset(0.0)
        self.left_beam = abs(x_m) >= self.travel_m
        self._u_old = 0.0

    @property
    def current_A(self) -> float:
        return self.motor.current_A

    def step(self, motor_V: float, push_N: float = 0.0) -> tuple[float, float]:
        """Advance one period; return the new (x m, theta rad) as :meth:`observe` would."""
        h, g, rf, M, J, K = self.h, self.g, self.rf, self.M, self.J, self.K
        mg = self.ball_torque_N
        crr = self.rolling_resistance_m_s2
        cp, cn = self.c_pos, self.c_neg
        coulomb = cp > 0.0 or cn > 0.0
        bemf = self._bemf
        # viscous damping (and the back-EMF without inductance) implicit: thd+ = (thd + h tau/J) / (1 + h b/J)
        damp = 1.0 / (1.0 + h * (self.b + bemf) / J)
        x, xd, th, thd = self.x, self.xd, self.th, self.thd
        push_acc = push_N / M
        travel = self.travel_m
        motor = self.motor
        u_old, nd = self._u_old, self.delay_steps
        self._u_old = motor_V
        for k in range(self.n):
            v = u_old if k < nd else motor_V
            if bemf:
                tau = K * v / motor.R + mg * x * math.cos(th)
                motor.current_A = (v - motor.Ke * thd) / motor.R
            else:
                tau = K * motor.step(v, thd) + mg * x * math.cos(th)
            if coulomb:
                # Coulomb friction as an implicit constraint (models.friction): as much as brings the shaft to
                # rest within the step, at most c_pos against theta' > 0 and c_neg against theta' < 0
                stop = J * thd / h + tau
                f = cp if stop > cp else (-cn if stop < -cn else stop)
                tau -= f
            thd = (thd + h * tau / J) * damp
            th += h * thd
            acc = g * math.sin(th) + push_acc
            if crr > 0.0:
                # rolling resistance as an implicit constraint (the twin's tendon frictionloss): as much as
                # stops the ball within the step, at most c_rr g per unit mass (the spec's coefficient)
                stop_b = rf * xd / h + acc
                acc -= crr if stop_b > crr else (-crr if stop_b < -crr else stop_b)
            xd += h * acc / rf
            x += h * xd
            if x > travel or x < -travel:  # end stop: the ball stops dead against it
                x = travel if x > 0 else -travel
                xd = 0.0
                self.left_beam = True
        self.x, self.xd, self.th, self.thd = x, xd, th, thd
        return x, th

    def observe(self) -> tuple[float, float]:
        return self.x, self.th

    def full_state(self) -> tuple[float, float, float, float]:
        return self.x, self.xd, self.th, self.thd


class IvpPlant:
    """The nonlinear equations of :class:`NonlinearPlant` integrated by ``scipy.integrate.solve_ivp``.

    One ``solve_ivp`` call per control period, with the voltage held: the reference
    "integrated between samples" against which the twin's speed is benchmarked, and an
    independent check of :class:`NonlinearPlant`'s integrator. The state includes the
    armature current; Coulomb friction is regularised as ``tau_c tanh(w / w_eps)`` (a
    variable-step solver cannot take the stick-slip switch).
    """

    name = "nonlinear-ivp"

    def __init__(self, spec: RigSpec, dt_s: float, *, friction: bool = True, method: str = "LSODA",
                 rtol: float = 1e-6, atol: float = 1e-9, w_eps_rad_s: float = 1e-3):
        from scipy.integrate import solve_ivp

        self._solve = solve_ivp
        self.dt_s = float(dt_s)
        self.method, self.rtol, self.atol = method, rtol, atol
        m = spec.motor
        self.g, self.rf, self.M, self.J = (spec.environment.gravity_m_s2, spec.rolling_factor, spec.ball.mass_kg,
                                           spec.inertia_total_kg_m2)
        self.b, self.c_pos, self.c_neg = damping_and_friction(spec, friction)
        self.K, self.Ke, self.R, self.L = (m.torque_constant_N_m_per_A, m.back_emf_V_s_per_rad, m.resistance_ohm,
                                           m.inductance_H)
        self.w_eps = w_eps_rad_s
        self.travel_m = spec.limits.ball_travel_m
        self.reset()

    def reset(self, x_m: float = 0.0, theta_rad: float = 0.0, x_dot: float = 0.0, theta_dot: float = 0.0) -> None:
        self.y = np.array([x_m, x_dot, theta_rad, theta_dot, 0.0], dtype=float)
        self.left_beam = abs(x_m) >= self.travel_m
        self.current_A = 0.0

    def _rhs(self, t, y, V, F):
        x, xd, th, thd, i = y
        tau = (self.K * i + self.M * self.g * x * math.cos(th) - self.b * thd
               - (self.c_pos if thd > 0 else self.c_neg) * math.tanh(thd / self.w_eps))
        return [xd, (self.g * math.sin(th) + F / self.M) / self.rf, thd, tau / self.J,
                (V - self.R * i - self.Ke * thd) / self.L]

    def step(self, motor_V: float, push_N: float = 0.0) -> tuple[float, float]:
        """Advance one period; return the new (x m, theta rad) as :meth:`observe` would."""
        sol = self._solve(self._rhs, (0.0, self.dt_s), self.y, method=self.method, rtol=self.rtol, atol=self.atol,
                          args=(motor_V, push_N))
        self.y = sol.y[:, -1]
        if abs(self.y[0]) >= self.travel_m:
            self.y[0] = math.copysign(self.travel_m, self.y[0])
            self.y[1] = 0.0
            self.left_beam = True
        self.current_A = float(self.y[4])
        return float(self.y[0]), float(self.y[2])

    def observe(self) -> tuple[float, float]:
        return float(self.y[0]), float(self.y[2])

    def full_state(self) -> tuple[float, float, float, float]:
        return tuple(float(v) for v in self.y[:4])
