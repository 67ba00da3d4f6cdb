"""TEST DATA ONLY: a small simulation of the nonlinear rig equations for identification tests.

Not project API (the twin in ``ballbeam.twin`` is). The plant is the physical model

    x''     = (g sin(theta) + x theta'^2) / rf        (the rolling ball, centre on the hinge axis)
    theta'' = (K/R V - (K Ke/R + b) theta' + M g x cos(theta)) / J_bm      (coupling sign +)

integrated by RK4 with the voltage held over each control sample (1 kHz by default). The
signal chain is the rig-facts assumption: 1 mm std white noise on x, the encoder's 2 pi/400000
quantisation on theta, 0.1 V std white noise added to the plant input. The controller is
``u = -K x + e`` on the true states (the thesis' Simulink loop of Sec. 5.3.1), a project
runtime controller (``controller=``, e.g. the filtered-difference StateFeedback or an
observer), or none (open loop, ``u = e``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Plant:
    g: float
    rf: float
    M: float
    J: float
    K_over_R: float
    Ke: float
    b: float

    @classmethod
    def from_spec(cls, spec) -> "Plant":
        m = spec.motor
        return cls(spec.environment.gravity_m_s2, spec.rolling_factor, spec.ball.mass_kg,
                   spec.inertia_total_kg_m2, m.torque_constant_N_m_per_A / m.resistance_ohm,
                   m.back_emf_V_s_per_rad, m.damping_N_m_s_per_rad)

    @property
    def entries(self) -> dict[str, float]:
        """The linear model's entries A[1,2], A[3,0], A[3,3], B[3] (closed form)."""
        return {"A12": self.g / self.rf, "A30": self.M * self.g / self.J,
                "A33": -(self.K_over_R * self.Ke + self.b) / self.J, "B3": self.K_over_R / self.J}


def simulate(plant: Plant, e: np.ndarray, dt: float = 1e-3, *, K=None, controller=None,
             x0=(0.0, 0.0, 0.0, 0.0), pos_std=1e-3, counts_per_rev=400000, input_std=0.1,
             u_logged: str = "plant", reference=0.0, seed=0, substeps: int = 1) -> dict:
    """Run one experiment; returns columns t, u, x, theta, e (and x_true, theta_true)."""
    rng = np.random.default_rng(seed)
    n = len(e)
    e = np.asarray(e, dtype=float)
    nx = rng.standard_normal(n) * pos_std
    nu = rng.standard_normal(n) * input_std
    q = 2 * math.pi / counts_per_rev if counts_per_rev else 0.0
    g, rf, M, J, kr, Ke, b = plant.g, plant.rf, plant.M, plant.J, plant.K_over_R, plant.Ke, plant.b


    def f(s, v):
        x, xd, th, thd = s
        return (xd, (g * math.sin(th) + x * thd * thd) / rf, thd, (kr * v - (kr * Ke + b) * thd + M * g * x * math.cos(th)) / J)

    s = list(map(float, x0))
    out = {k: np.empty(n) for k in ("t", "u", "x", "theta", "e", "x_true", "theta_true", "command")}
    k = None if K is None else [float(v) for v in np.ravel(K)]
    h = dt / substeps
    if controller is not None:
        controller.reset()
    for i in range(n):
        xm = s[0] + nx[i]
        thm = round(s[2] / q) * q if q else s[2]
        if controller is not None:
            cmd = controller.step(xm, thm, reference) + e[i]
        elif k is not None:
            cmd = -(k[0] * (s[0] - reference) + k[1] * s[1] + k[2] * s[2] + k[3] * s[3]) + e[i]
        else:
            cmd = e[i]
        v = cmd + nu[i]
        out["t"][i] = i * dt
        out["x"][i] = xm
        out["theta"][i] = thm
        out["x_true"][i] = s[0]
        out["theta_true"][i] = s[2]
        out["e"][i] = e[i]
        out["command"][i] = cmd
        out["u"][i] = v if u_logged == "plant" else cmd
        for _ in range(substeps):
            k1 = f(s, v)
            s2 = [s[j] + 0.5 * h * k1[j] for j in range(4)]
            k2 = f(s2, v)
            s3 = [s[j] + 0.5 * h * k2[j] for j in range(4)]
            k3 = f(s3, v)
            s4 = [s[j] + h * k3[j] for j in range(4)]
            k4 = f(s4, v)
            s = [s[j] + h / 6.0 * (k1[j] + 2 * k2[j] + 2 * k3[j] + k4[j]) for j in range(4)]
        if abs(s[0]) > 10 or abs(s[2]) > 10:
            raise RuntimeError("test simulation diverged")

    return out


def simulate_plant(plant, e: np.ndarray, dt: float, K, *, reference=0.0, pos_std=1e-3, counts_per_rev=400000,
                   seed=0, x0=(0.0, 0.0, 0.0, 0.0)) -> dict:
    """A project plant object (``reset``, ``step(V)``, ``full_state()``: e.g. twin.plants.NonlinearPlant) under
    state feedback on its true state, ``u = -K (s - [r, 0, 0, 0]) + e`` held over each sample, the noise on the
    outputs only: 1 mm std white on x, the encoder's quantisation on theta; ``u`` logged as the plant got it."""
    rng = np.random.default_rng(seed)
    n = len(e)
    e = np.asarray(e, dtype=float)
    nx = rng.standard_normal(n) * pos_std
    q = 2 * math.pi / counts_per_rev if counts_per_rev else 0.0
    k = [float(v) for v in np.ravel(K)]
    plant.reset(*[float(v) for v in (x0[0], x0[2], x0[1], x0[3])])
    out = {c: np.empty(n) for c in ("t", "u", "x", "theta", "e", "x_true", "theta_true")}
    for i in range(n):
        s = plant.full_state()
        v = -(k[0] * (s[0] - reference) + k[1] * s[1] + k[2] * s[2] + k[3] * s[3]) + e[i]
        out["t"][i] = i * dt
        out["x"][i] = s[0] + nx[i]
        out["theta"][i] = round(s[2] / q) * q if q else s[2]
        out["x_true"][i], out["theta_true"][i] = s[0], s[2]
        out["e"][i] = e[i]
        out["u"][i] = v
        plant.step(v)
        if abs(s[0]) > 10 or abs(s[2]) > 10:
            raise RuntimeError("test simulation diverged")
    return out


def simulate_ball(k: float, duration_s: float, *, alpha0=0.0, c=0.0, dt_log=0.1, h=0.005, pos_std=1e-3,
                  x_quantum=1.5e-4, angle_quantum=math.radians(0.01), servo_tau_s=0.05, seed=0) -> dict:
    """A ball on a beam whose angle follows a servo (first-order lag ``servo_tau_s``) commanded by a PD loop on the
    measured position at 1/h, with a square-wave reference of random levels every 4 s: the ball's true dynamics
    ``x'' = k sin(alpha - alpha0) - c x'`` integrated exactly over each step with alpha held (the step ``h`` is short
    against the ball's time scales), logged every ``dt_log`` with white position noise, quantised like a lab's
    logger (``x_quantum``, ``angle_quantum``). Returns t, x, alpha (logged) and x_true, alpha_true."""
    rng = np.random.default_rng(seed)
    n = int(round(duration_s / h))
    every = int(round(dt_log / h))
    ref_levels = rng.uniform(-0.08, 0.08, size=int(duration_s // 4) + 2)
    x, v, a = 0.0, 0.0, 0.0
    xm_prev = 0.0
    vf = 0.0
    kp, kd = 1.0, 0.9              # rad/m, rad s/m: a stable, lightly damped loop for k ~ 4
    decay = math.exp(-c * h) if c > 0 else 1.0
    rows = []
    for i in range(n):
        t = i * h
        xm = x + rng.standard_normal() * pos_std
        vf = 0.8 * vf + 0.2 * (xm - xm_prev) / h
        xm_prev = xm
        r = ref_levels[int(t // 4)]
        cmd = max(-0.25, min(0.25, -kp * (xm - r) - kd * vf))
        a += (cmd - a) * (1.0 - math.exp(-h / servo_tau_s))
        if i % every == 0:
            rows.append((t, round(xm / x_quantum) * x_quantum, round(a / angle_quantum) * angle_quantum, x, a))
        acc = k * math.sin(a - alpha0)
        if c > 0:   # exact over the step: v' = acc - c v with acc held
            vinf = acc / c
            x += vinf * h + (v - vinf) * (1.0 - decay) / c
            v = vinf + (v - vinf) * decay
        else:
            x += v * h + 0.5 * acc * h * h
            v += acc * h
    arr = np.array(rows)
    return {"t": arr[:, 0], "x": arr[:, 1], "alpha": arr[:, 2], "x_true": arr[:, 3], "alpha_true": arr[:, 4]}
