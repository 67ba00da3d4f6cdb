"""The grey box's beam row with the motor's friction (``identify --friction``).

The beam row of the grey box with the friction law of :mod:`ballbeam.models.friction` (the
twin's and the nonlinear plant's; the spec's ``motor_friction`` fields)::

    J theta'' = M g x cos(theta) - (b + (K/R) Ke) theta' + (K/R) u - tau_c,
    tau_c = +c_pos (theta' > 0), -c_neg (theta' < 0), held in [-c_neg, c_pos] at rest,

with ``b`` the viscous part (``A[3,3] = -((K/R) Ke + b)/J`` of the linear model), ``u`` the
voltage the motor got (a dead-zone compensator's output included). A Coulomb law has no
linearisation, so the row is fitted by output error on the beam rate: the rate is simulated
one sample at a time from the logged ``u`` and ``x`` (the linear part discretised exactly
over the sample, zero-order hold), the Coulomb torque as an implicit constraint over the
sample (as much as stops the shaft within it, at most ``c_pos`` or ``c_neg``: the nonlinear
plant's rule), against the encoder's rate (central differences, a zero-phase 2nd-order 50 Hz
low-pass). The rate row is stable (its pole near -100/s), so the simulation forgets its start
and an error in the Coulomb levels cannot integrate up into a drifting angle.

:class:`BeamRow` is that one-sample update; the closed-loop fit's plant
(:class:`~ballbeam.control.identify.plant.GreyPlant`) steps the same :class:`BeamRow`.
"""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np
from scipy import signal
from scipy.optimize import least_squares

from .blocks import _spec_constants
from .data import IdData, IdentificationError

__all__ = ["FRICTION_PARAMETERS", "BEAM_FRICTION_PARAMETERS", "nominal_friction", "fit_beam_friction",
           "BeamRow"]

#: the Coulomb levels (N m, model sign: c_pos opposes theta' > 0), named as the spec's fields
FRICTION_PARAMETERS = ("coulomb_positive_N_m", "coulomb_negative_N_m")
#: the beam row's parameters with the friction; damping_N_m_s_per_rad is then the viscous part
BEAM_FRICTION_PARAMETERS = ("J_bm_kg_m2", "damping_N_m_s_per_rad", "K_over_R_N_m_per_V") + FRICTION_PARAMETERS

#: the encoder rate's zero-phase low-pass (Hz, order): well above the beam's ~17 Hz rate pole
RATE_FILTER = (50.0, 2)


def nominal_friction(spec) -> dict[str, float]:
    """The starting point of the friction parameters: the spec's friction law (viscous as the damping)."""
    f = spec.motor_friction
    return {"damping_N_m_s_per_rad": f.viscous_N_m_s_per_rad, "coulomb_positive_N_m": f.coulomb_positive_N_m,
            "coulomb_negative_N_m": f.coulomb_negative_N_m}


def _beam_map(p: Mapping[str, float], k: Mapping[str, float], dt: float):
    """The beam's exact zero-order-hold map over one sample, states [theta, theta', T] (T = K I, the motor's
    torque; absent with no inductance) and inputs [u, M g x cos(theta), an external torque].

    With the armature's time constant tau_e = L/R (spec constants, like Ke): ``tau_e T' = (K/R)(u - Ke theta') - T``,
    ``J theta'' = T + M g x cos(theta) + tau - b theta'``; without it T is quasi-static, (K/R)(u - Ke theta').
    Left out, the 0.34 ms lag of the current reads as ~3 % more inertia."""
    from scipy.linalg import expm

    J, b, kr = p["J_bm_kg_m2"], p["damping_N_m_s_per_rad"], p["K_over_R_N_m_per_V"]
    te = k["tau_e"]
    if te > 0:
        A = np.array([[0, 1, 0], [0, -b / J, 1 / J], [0, -kr * k["Ke"] / te, -1 / te]])
        B = np.array([[0, 0, 0], [0, 1 / J, 1 / J], [kr / te, 0, 0]])
    else:
        A = np.array([[0, 1], [0, -(b + kr * k["Ke"]) / J]])
        B = np.array([[0, 0, 0], [kr / J, 1 / J, 1 / J]])
    n = A.shape[0]
    M = expm(np.block([[A, B], [np.zeros((3, n + 3))]]) * dt)
    return M[:n, :n], M[:n, n:]


def _constants(spec) -> dict:
    k = dict(_spec_constants(spec))
    m = spec.motor
    k["tau_e"] = m.inductance_H / m.resistance_ohm if m.inductance_H > 0 else 0.0
    return k


class BeamRow:
    """The beam row over one sample at a time: :func:`_beam_map` with the Coulomb torque as an implicit constraint
    (what stops the shaft within the sample, clipped to [-c_neg, c_pos]). The fit's simulation from the logged u and x
    (:func:`_run_beam`) and the closed-loop fit's plant (:class:`~ballbeam.control.identify.plant.GreyPlant`) both
    step it with :meth:`run`."""

    def __init__(self, p: Mapping[str, float], k: Mapping[str, float], dt: float):
        Ad, Bd = _beam_map(p, k, dt)
        # plain floats: a numpy scalar here (the fit's trial parameters are) made the whole loop numpy-scalar
        # arithmetic, 5x slower
        self.cp, self.cn = float(p["coulomb_positive_N_m"]), float(p["coulomb_negative_N_m"])
        self.mg = float(k["M"] * k["g"])
        self.kr, self.Ke = float(p["K_over_R_N_m_per_V"]), float(k["Ke"])
        self.n = Ad.shape[0]
        self.A = Ad.tolist()
        self.Bu, self.Bx, self.Bt = Bd[:, 0].tolist(), Bd[:, 1].tolist(), Bd[:, 2].tolist()

    def initial(self, th0: float, w0: float, u0: float) -> list:
        """The state [theta, theta', T] (T the motor's torque; absent without inductance), T settled at u0."""
        return [th0, w0] + ([self.kr * (u0 - self.Ke * w0)] if self.n == 3 else [])

    def run(self, s: list, u: list, xc: list, th_out: list, w_out: list, at: int = 0) -> list:
        """Advance ``s`` one sample per entry of ``u`` (V) and ``xc`` (x cos(theta), m), held over it; the angle and
        rate after sample i go to ``th_out[at + i]``, ``w_out[at + i]``. Returns the final state."""
        cp, cn, mg, A = self.cp, self.cn, self.mg, self.A
        Bu, Bx, Bt = self.Bu, self.Bx, self.Bt
        gt = Bt[1]
        if self.n == 3:       # unrolled: this loop is the fit's cost
            (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = A
            bu0, bu1, bu2 = Bu
            bx0, bx1, bx2 = Bx
            bt0, bt1, bt2 = Bt
            q, w, T = s
            for i in range(len(u)):
                ui, xi = u[i], mg * xc[i]
                f0 = a00 * q + a01 * w + a02 * T + bu0 * ui + bx0 * xi
                f1 = a10 * q + a11 * w + a12 * T + bu1 * ui + bx1 * xi
                f2 = a20 * q + a21 * w + a22 * T + bu2 * ui + bx2 * xi
                st = f1 / gt
                f = cp if st > cp else (-cn if st < -cn else st)
                q, w, T = f0 - bt0 * f, f1 - bt1 * f, f2 - bt2 * f
                th_out[at + i], w_out[at + i] = q, w
            return [q, w, T]
        (a00, a01), (a10, a11) = A
        bu0, bu1 = Bu
        bx0, bx1 = Bx
        bt0, bt1 = Bt
        q, w = s
        for i in range(len(u)):
            ui, xi = u[i], mg * xc[i]
            f0 = a00 * q + a01 * w + bu0 * ui + bx0 * xi
            f1 = a10 * q + a11 * w + bu1 * ui + bx1 * xi
            st = f1 / gt
            f = cp if st > cp else (-cn if st < -cn else st)
            q, w = f0 - bt0 * f, f1 - bt1 * f
            th_out[at + i], w_out[at + i] = q, w
        return [q, w]


def _run_beam(p: Mapping[str, float], k: Mapping[str, float], u: list, xc: list, th0: float, w0: float, dt: float):
    """(angle, rate) per sample from the logged u and x, by :class:`BeamRow`."""
    row = BeamRow(p, k, dt)
    N = len(u)
    th_out, w_out = [0.0] * N, [0.0] * N
    th_out[0], w_out[0] = th0, w0
    row.run(row.initial(th0, w0, u[0]), u[:-1], xc[:-1], th_out, w_out, at=1)
    return np.array(th_out), np.array(w_out)


def fit_beam_friction(data: IdData, spec, start: Mapping[str, float], fixed: Mapping[str, float], skip: int = 0):
    """Fit the beam row with the friction law; returns (values, free names, covariance, details).

    ``start``: every parameter of :data:`BEAM_FRICTION_PARAMETERS`; ``fixed``: those held.
    """
    k = _constants(spec)
    dt = data.dt_s
    free = [q for q in BEAM_FRICTION_PARAMETERS if q not in fixed]
    if not free:
        raise IdentificationError("grey box --friction: every beam parameter is fixed; nothing to fit")
    vals = {**dict(start), **dict(fixed)}
    rate = np.gradient(np.asarray(data.theta, float), dt)
    fc, order = RATE_FILTER
    if fc < 0.45 / dt:
        bf, af = signal.butter(order, fc, fs=1.0 / dt)
        rate = signal.filtfilt(bf, af, rate)
    u = np.asarray(data.u, float).tolist()
    xc = (np.asarray(data.x, float) * np.cos(np.asarray(data.theta, float))).tolist()
    sl = slice(max(int(skip), 1), None)
    p0 = np.array([vals[q] for q in free], float)
    scale = np.maximum(np.abs(p0), 1e-3)

    def params(z):
        v = dict(vals)
        v.update(zip(free, z * scale))
        return v

    def resid(z):
        v = params(z)
        if v["J_bm_kg_m2"] <= 0 or v["K_over_R_N_m_per_V"] <= 0 or v["damping_N_m_s_per_rad"] + v["K_over_R_N_m_per_V"] * k["Ke"] <= 0:
            return np.full(len(u) - sl.start, 1e3)
        return (_run_beam(v, k, u, xc, 0.0, float(rate[0]), dt)[1] - rate)[sl]

    lo = np.zeros(len(free))
    with np.errstate(all="ignore"):
        r = least_squares(resid, p0 / scale, bounds=(lo, np.full(len(free), np.inf)), diff_step=1e-4,
                          x_scale=1.0, max_nfev=200)
    z = r.x
    s2 = float(np.sum(r.fun ** 2) / max(len(r.fun) - len(free), 1))
    Jm = r.jac / scale[None, :]
    try:
        cov = np.linalg.inv(Jm.T @ Jm) * s2
    except np.linalg.LinAlgError:
        cov = np.full((len(free), len(free)), np.nan)
    v = params(z)
    det = {"nfev": int(r.nfev), "residual_std_rad_s": math.sqrt(s2), "success": bool(r.success),
           "model": "J theta'' = M g x cos(theta) - b theta' + K I - tau_c(theta'), (L/R) (K I)' = (K/R)(u - Ke theta') "
                    "- K I; output error on the encoder's rate (models.friction's law)",
           "rate_filter_Hz": fc}
    return {q: float(v[q]) for q in BEAM_FRICTION_PARAMETERS}, free, cov, det


def simulate_beam(p: Mapping[str, float], spec, u, x, theta, dt: float) -> np.ndarray:
    """The beam angle (rad) of the friction model driven by the logged ``u`` and ball position ``x``
    (the decoupled simulation of the beam block), from the logged angle's start at rest."""
    th = np.asarray(theta, float)
    xc = (np.asarray(x, float) * np.cos(th)).tolist()
    return _run_beam(p, _constants(spec), np.asarray(u, float).tolist(), xc, float(th[0]), 0.0, dt)[0]
