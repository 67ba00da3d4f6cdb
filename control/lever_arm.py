"""Linear models and the default LQR of a lever-arm rig (``layout = "lever_arm"``, Quanser's BB01).

State ``[x, x_dot, theta, theta_dot]``: the ball along the beam from its centre (m) and the
servo's load angle (rad, what the encoder measures); input the motor voltage (V) about the
voltage ``u0`` that holds the level beam against gravity. The beam angle is ``alpha = n theta``
with ``n = r_arm / L`` (the lever's kinematics, L sin alpha = r sin theta, to first order).
The frames are Quanser's (``models.build_lever``): the pivot at the beam's +x end, the arm
lifting its -x end, positive theta raising it, so the beam's weight turns the servo the negative
way (to rest at ``THETA_MIN``, config_bb.m:41) and ``u0`` > 0.

:func:`physical_model` is the small-angle Lagrangian of the model that ``build_lever`` generates:

- ball (per unit mass): ``f x'' + c1 n theta'' = g n theta``, with the rolling factor
  f = 1 + 2/5 (Rb/a1)^2 and c1 = z_b + 2/5 Rb^2 / a1 (ball centre z_b above the pivot axis);
- servo: ``J theta'' + n m_b c1 x'' = Am u - Bv theta' + n m_b g x + n^2 m_b g z_b theta``, with
  J = Jeq + arm and link + n^2 (J_beam + m_b (L/2)^2 + m_b z_b^2 + J_b); Am, Bv, Jeq from the SRV02's
  electrics (Quanser's setup/d_model_param.m formulas), the armature inductance neglected.

:func:`ee222_model` is the EE222 project's simplified model (ball_and_beam_dynamics.m:11-23):
x'' = 5 g r_arm / (7 L) theta, a first-order servo of gain 10 and time constant 0.1 s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ballbeam.models.build_lever import LeverGeometry, servo_constants
from ballbeam.models.spec import RigSpec

__all__ = ["LeverModel", "physical_model", "ee222_model", "hold_voltage_V", "LeverLQR", "design_lqr",
           "LeverController", "reference_derivatives", "LEVER_DESIGNS", "build_lever", "build_lqr", "build_lqr_ee222",
           "EE222_Q_TRACKING", "EE222_R_INPUT"]

#: the EE222 score's weights (get_controller_score.m:19-20), the default LQR's x and u weights
EE222_Q_TRACKING = 1800.0
EE222_R_INPUT = 5.0


@dataclass(frozen=True)
class LeverModel:
    A: np.ndarray
    B: np.ndarray
    name: str


def _require(spec: RigSpec) -> None:
    if spec.layout != "lever_arm" or spec.lever_arm is None:
        raise ValueError(f"{spec.source}: not a lever-arm spec (layout = {spec.layout!r})")


def _terms(spec: RigSpec) -> dict[str, float]:
    _require(spec)
    geo = LeverGeometry(spec)
    sc = servo_constants(spec)
    b, ball, la = spec.beam, spec.ball, spec.lever_arm
    g = spec.environment.gravity_m_s2
    L, r = geo.length, geo.arm
    n = r / L
    mb, rb, a1 = ball.mass_kg, ball.radius_m, ball.contact_depth_m
    zb = geo.ball_z
    c1 = zb + 0.4 * rb * rb / a1
    j_lever = la.arm_mass_kg * r * r / 3 + la.link_mass_kg * r * r      # arm about its shaft; link translating r theta'
    j = sc["Jeq"] + j_lever + n * n * (b.inertia_kg_m2 + mb * (L / 2) ** 2 + mb * zb * zb + spec.ball_inertia_kg_m2)
    return dict(g=g, n=n, mb=mb, c1=c1, zb=zb, f=spec.rolling_factor, J=j, Am=sc["Am"], Bv=sc["Bv"], L=L, r=r)


def physical_model(spec: RigSpec) -> LeverModel:
    """Continuous A (4x4), B (4x1) of the lever-arm rig about the level beam (see the module's text)."""
    t = _terms(spec)
    g, n, mb, c1, zb, f, J = t["g"], t["n"], t["mb"], t["c1"], t["zb"], t["f"], t["J"]
    M = np.array([[f, c1 * n], [n * mb * c1, J]])
    # right-hand sides, per state [x, x_dot, theta, theta_dot] and per volt
    Fx = np.array([[0.0, 0.0, g * n, 0.0], [n * mb * g, 0.0, n * n * mb * g * zb, -t["Bv"]]])
    Fu = np.array([[0.0], [t["Am"]]])
    Minv = np.linalg.inv(M)
    acc, acc_u = Minv @ Fx, Minv @ Fu
    A = np.zeros((4, 4))
    A[0, 1] = A[2, 3] = 1.0
    A[1], A[3] = acc[0], acc[1]
    B = np.zeros((4, 1))
    B[1, 0], B[3, 0] = acc_u[0, 0], acc_u[1, 0]
    return LeverModel(A=A, B=B, name="physical")


def ee222_model(spec: RigSpec | None = None) -> LeverModel:
    """The EE222 project's linearised model: a = 5 g r/(7 L), servo K = 10, tau = 0.1 s
    (ball_and_beam_dynamics.m:7-11, :21-23); r and L from ``spec`` when given (else the file's)."""
    g, r, L = 9.81, 0.0254, 0.4255
    if spec is not None:
        _require(spec)
        g, r, L = spec.environment.gravity_m_s2, spec.lever_arm.arm_radius_m, spec.beam.length_m
    a = 5 * g * r / (7 * L)
    K, tau = 10.0, 0.1
    A = np.array([[0, 1, 0, 0], [0, 0, a, 0], [0, 0, 0, 1], [0, 0, 0, -1 / tau]], float)
    B = np.array([[0], [0], [0], [K / tau]], float)
    return LeverModel(A=A, B=B, name="ee222")


def hold_voltage_V(spec: RigSpec) -> float:
    """The voltage that holds the level beam with the ball at its centre (gravity through the link), in the
    model's sign (positive volts raise theta): positive, the weight pulling the servo the negative way."""
    t = _terms(spec)
    b, la = spec.beam, spec.lever_arm
    # the weight's potential energy per radian of theta at level (virtual work): a turn d theta raises the
    # arm's tip and the beam's -x end by r d theta, so the beam turns by n d theta about its +x pivot, lifting
    # its COM and the ball at its centre (both L/2 from the pivot) by (L/2) n d theta, the arm's COM by
    # (r/2) d theta and the link by r d theta; gravity's torque on the servo is minus that, held by Am u0
    dV_dtheta = t["g"] * (t["n"] * (b.mass_kg * t["L"] / 2 + t["mb"] * t["L"] / 2)
                          + la.arm_mass_kg * t["r"] / 2 + la.link_mass_kg * t["r"])
    return dV_dtheta / t["Am"]


@dataclass(frozen=True)
class LeverLQR:
    """A discrete LQR with integral action and a steady-state Kalman filter, for the sample time ``dt_s``."""

    K: np.ndarray          # 1 x 5 on [x, x_dot, theta, theta_dot, integral of x error]
    L: np.ndarray          # 4 x 2 Kalman gain (measurements x, theta)
    Ad: np.ndarray
    Bd: np.ndarray
    dt_s: float
    u0_V: float
    a_ball: float          # x'' per rad of theta (the model's A[1, 2])
    servo: tuple[float, float, float]   # the servo row: theta'' = s_x x + s_w theta' + s_u u (+ s_t theta)
    servo_theta: float
    voltage_limit_V: float


def design_lqr(spec: RigSpec, dt_s: float | None = None, *, q_x: float = EE222_Q_TRACKING, r_u: float = EE222_R_INPUT,
               q_i: float = 2000.0, voltage_limit_V: float | None = None, model: str = "physical") -> LeverLQR:
    """The default LQR: the EE222 score's own weights (1800 on x^2, 5 on u^2) plus an integral of x error.

    ``model``: ``physical`` (:func:`physical_model`, the default) or ``ee222`` (the course's simplified
    model, :func:`ee222_model`, as a student would design on it; the hold voltage is then left to the integral).
    """
    import control as ct

    dt = 1.0 / spec.sampling.control_rate_Hz if dt_s is None else float(dt_s)
    if model not in ("physical", "ee222"):
        raise ValueError(f"unknown lever-arm design model {model!r} (physical, ee222)")
    lm = physical_model(spec) if model == "physical" else ee222_model(spec)
    A, B = lm.A, lm.B
    Aa = np.zeros((5, 5))
    Aa[:4, :4] = A
    Aa[4, 0] = 1.0
    Ba = np.vstack([B, [[0.0]]])
    sys = ct.c2d(ct.ss(Aa, Ba, np.eye(5), np.zeros((5, 1))), dt)
    Q = np.diag([q_x, 0.0, 0.0, 0.0, q_i])
    K, _, _ = ct.dlqr(sys.A, sys.B, Q, np.array([[r_u]]))
    d4 = ct.c2d(ct.ss(A, B, np.array([[1, 0, 0, 0], [0, 0, 1, 0]], float), np.zeros((2, 1))), dt)
    # Kalman filter: process noise on the input (0.1 V) and the ball (0.01 m/s^2); measurement noise
    # the sensor's quantisation and the encoder's (~0.2 mm, 1.5 mrad)
    G = np.hstack([d4.B, np.array([[0.0], [dt], [0.0], [0.0]])])
    Lk, _, _ = ct.dlqe(d4.A, G, d4.C, np.diag([0.1 ** 2, 0.01 ** 2]), np.diag([(2e-4) ** 2, (1.5e-3) ** 2]))
    vlim = spec.motor_voltage_limit_V if voltage_limit_V is None else float(voltage_limit_V)
    return LeverLQR(K=np.asarray(K, float), L=np.asarray(Lk, float), Ad=np.asarray(d4.A), Bd=np.asarray(d4.B),
                    dt_s=dt, u0_V=hold_voltage_V(spec) if model == "physical" else 0.0, a_ball=float(A[1, 2]),
                    servo=(float(A[3, 0]), float(A[3, 3]), float(B[3, 0])), servo_theta=float(A[3, 2]),
                    voltage_limit_V=vlim)


def reference_derivatives(ref, t: float) -> tuple[float, float, float, float]:
    """First to fourth time derivatives at ``t`` of a sine reference (``kind``, ``amplitude``,
    ``period_s``, ``start_s`` as in :class:`ballbeam.twin.scenario.Reference`); zero for the
    piecewise kinds and before the start."""
    if ref is None or ref.kind != "sine" or t < ref.start_s:
        return (0.0, 0.0, 0.0, 0.0)
    w = 2 * math.pi / ref.period_s
    ph = w * (t - ref.start_s)
    A = ref.amplitude
    return (A * w * math.cos(ph), -A * w * w * math.sin(ph), -A * w ** 3 * math.cos(ph), A * w ** 4 * math.sin(ph))


class LeverController:
    """The runtime controller: ``reset()``, ``step(x_m, theta_rad, reference_m) -> volts`` once a sample.

    Feedforward for a smooth reference: given the run's ``reference`` (a
    :class:`~ballbeam.twin.scenario.Reference`, sampled at ``k dt_s`` from the last reset, as the
    closed loop samples it), the flat-output inverse of the ball row (theta = x''/a) of its first four
    derivatives (:func:`reference_derivatives`) sets the state target and the servo row the
    feed-forward volts. Without it the controller regulates to the reference it is given each sample.
    """

    estimate_names = ("x", "x_dot", "theta", "theta_dot")

    def __init__(self, design: LeverLQR, reference=None):
        self.d = design
        self.reference = reference
        self.dt_s = design.dt_s
        self.voltage_limit_V = design.voltage_limit_V
        self._C = np.array([[1, 0, 0, 0], [0, 0, 1, 0]], float)
        self.reset()

    def reset(self) -> None:
        self.xhat = np.zeros(4)
        self.integral = 0.0
        self.u_prev = 0.0
        self.started = False
        self.k = 0

    def estimate(self) -> dict[str, float]:
        """The Kalman filter's state estimate after the last step."""
        return dict(zip(self.estimate_names, (float(v) for v in self.xhat)))

    def estimate_values(self) -> list[float]:
        return [float(v) for v in self.xhat]

    def step(self, x_m: float, theta_rad: float, reference_m: float) -> float:
        d = self.d
        y = np.array([x_m, theta_rad])
        if not self.started:
            self.xhat = np.array([x_m, 0.0, theta_rad, 0.0])
            self.started = True
        else:
            self.xhat = d.Ad @ self.xhat + d.Bd[:, 0] * self.u_prev
        self.xhat = self.xhat + d.L @ (y - self._C @ self.xhat)
        v, a, j, s = reference_derivatives(self.reference, self.k * d.dt_s)
        self.k += 1
        th = a / d.a_ball
        th_d = j / d.a_ball
        th_dd = s / d.a_ball
        sx, sw, su = d.servo
        u_ff = (th_dd - sx * reference_m - sw * th_d - d.servo_theta * th) / su
        target = np.array([reference_m, v, th, th_d])
        err = self.xhat - target
        u_lin = -float(d.K[0, :4] @ err) - float(d.K[0, 4]) * self.integral + u_ff
        u = d.u0_V + u_lin
        lim = d.voltage_limit_V
        u_sat = min(max(u, -lim), lim)
        if u_sat == u:                     # anti-windup: integrate only when not saturated
            self.integral += (x_m - reference_m) * d.dt_s
        self.u_prev = u_sat - d.u0_V
        return u_sat


#: the lever-arm designs by name (``--controller``): the model each LQR is designed on
LEVER_DESIGNS = {"lqr": "physical", "lqr-ee222": "ee222"}


def build_lever(name: str, spec: RigSpec, dt_s: float, options, design: LeverLQR | None = None
                ) -> tuple[LeverController, dict]:
    """(controller, description) of the lever-arm design ``name`` (:data:`LEVER_DESIGNS`), or of a
    ``design`` computed already (a design file's, :mod:`~ballbeam.control.lever_design`)."""
    from .presets import DesignError

    if spec.layout != "lever_arm":
        raise DesignError(f"controller {name!r} is a lever-arm design (layout = \"lever_arm\", e.g. --spec bb01); "
                          f"{spec.source} is a {spec.layout} rig")
    model = LEVER_DESIGNS[name]
    d = design if design is not None else design_lqr(spec, dt_s, model=model, voltage_limit_V=options.voltage_limit_V)
    ctrl = LeverController(d, reference=options.reference)
    return ctrl, {"name": name, "structure": "lever_lqr", "model": model, "deadzone_comp": False,
                  "feedforward": options.reference is not None and options.reference.kind == "sine"}


def build_lqr(spec, dt_s, options, deadzone):
    """``--controller lqr`` (the lever-arm default): the LQR on :func:`physical_model`."""
    return build_lever("lqr", spec, dt_s, options)


def build_lqr_ee222(spec, dt_s, options, deadzone):
    """``--controller lqr-ee222``: the LQR on EE222's simplified model (:func:`ee222_model`)."""
    return build_lever("lqr-ee222", spec, dt_s, options)
