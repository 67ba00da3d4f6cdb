"""``ballbeam validate-linearisation``: the MuJoCo model against the analytic 4-state model.

Two questions, answered from the compiled model (its numbers are read back, not retyped):

1. **Does the MuJoCo model linearise to the 4-state model?** :func:`linearise` takes the
   model with its motor friction off (the linear model has none) at the level equilibrium
   (beam level, ball at rest at x = 0 in its contacts, 0 V) and finds continuous-time A and B
   over ``[x, x_dot, theta, theta_dot]`` and the motor voltage:

   a. ``mujoco.mjd_transitionFD`` (centred differences) gives the one-step map of the full
      state (hinge, free ball, motor current: 2 nv + na = 15 tangent coordinates) at a
      reduced step h; ``(Phi - I)/h`` and ``Gamma/h`` are the continuous Jacobians up to
      O(h), and Richardson extrapolation of h and 2h removes that term. (At the model's own
      1 ms step the semi-implicit Euler map biases a matrix log by up to 5 % on the motor
      pole, which is an integrator property, not the model's.)
   b. The motor current is eliminated as a quasi-steady state (residualisation,
      dI/dt = 0): this is the 4-state model's own assumption (L = 0; eq. 3.18 without its
      fifth row). Keeping the inductance as a mode instead moves the slow motor pole from
      -105.1 to about -108 /s, a genuine 3 % difference between the 4- and 5-state models.
   c. What is left still holds the soft-contact modes (penetration, slip: -60 to -1000 /s)
      and the ball's orientation (neutral). The modes slower than ``slow_cut`` that the
      4 readouts see are the rolling-contact manifold; in the coordinates
      z = P x (P: the readout of [x, x_dot, theta, theta_dot] from MuJoCo's state,
      linearised) A = S Lambda S^-1 and B = S U B_full, with S = P V (V the right, U the
      left eigenvectors of those modes).

   The result is set entry by entry against ``matrices(spec, PHYSICAL)`` and against the
   thesis' printed sign (``THESIS_CH4``, the same back-EMF K Ke/R).

2. **How far is the straight line true?** For beam amplitudes 5..40 deg, MuJoCo's nonlinear
   response against the linear model's prediction:

   - *open loop*: the beam held at the angle A (a prescribed body, :func:`hold_beam`), the
     ball released at rest from x = 0; linear prediction x = A[1,2] A t^2 / 2; over the time
     the prediction needs to reach ``x_window_m``.
   - *closed loop*: the preset state feedback (default ``5.3.1``, u = -K x) computed each
     1 ms step from the true MuJoCo state, the beam released at rest at theta = A with the
     ball at rest at x = 0; the linear prediction is the closed loop of the physically
     signed model from the same state, over ``closed_loop_s``.

   Error metric: the normalised RMS error of the ball position, ||x_mujoco - x_linear||_2 /
   ||x_linear||_2 over the samples (1 ms) of the window. The report gives, per experiment,
   the first amplitude where it passes 5 %.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import mujoco
import numpy as np
import scipy.linalg as sla

from ballbeam.control.linear import PHYSICAL, THESIS_CH4, matrices
from ballbeam.models import model as mm
from ballbeam.models.spec import RigSpec, load_spec

__all__ = ["linearise", "Linearisation", "linearise_as_run", "AsRun", "significant_errors", "relative_errors", "amplitude_sweep", "report", "plot",
           "AMPLITUDES_DEG", "THRESHOLD"]

AMPLITUDES_DEG = (5.0, 10.0, 20.0, 30.0, 40.0)
THRESHOLD = 0.05


@dataclass(frozen=True)
class Linearisation:
    """Continuous-time A (4x4), B (4x1) of the MuJoCo model over [x, x_dot, theta, theta_dot], V."""

    A: np.ndarray
    B: np.ndarray
    poles: np.ndarray          # eigenvalues of A
    fast_poles: np.ndarray     # the contact modes left out (and the neutral ones), 1/s
    current_pole: float        # -R/L of the motor's electrical mode, 1/s (eliminated)
    step_s: float              # the reduced FD step


def _lift_and_readout(model, data, ix, sink):
    """Lift L (nx x 4), input lift Lu (nx x 1) and readout P (4 x nx), tangent coordinates."""
    nv, na = model.nv, model.na
    nx = 2 * nv + na
    eps = 1e-6

    def full(z, u):
        mm.place_ball(model, data, z[0], z[2], x_dot_m_s=z[1], theta_dot_rad_s=z[3], voltage_V=u, sink_m=sink)
        return data.qpos.copy(), data.qvel.copy(), data.act.copy()

    q0, v0, a0 = full(np.zeros(4), 0.0)

    def tangent(q, v, a):
        dq = np.zeros(nv)
        mujoco.mj_differentiatePos(model, dq, 1.0, q0, q)
        return np.concatenate([dq, v - v0, a - a0])

    L = np.zeros((nx, 4))
    for i in range(4):
        e = np.zeros(4)
        e[i] = eps
        L[:, i] = (tangent(*full(e, 0.0)) - tangent(*full(-e, 0.0))) / (2 * eps)
    z0 = np.zeros(4)
    Lu = ((tangent(*full(z0, eps)) - tangent(*full(z0, -eps))) / (2 * eps))[:, None]
    P = readout_jacobian(model, q0, v0, lambda probe: mm.state4(model, probe, ix))
    full(z0, 0.0)           # leave data at the equilibrium
    return L, Lu, P


def readout_jacobian(model, q0, v0, state4, eps: float = 1e-6) -> np.ndarray:
    """The readout P (4 x nx) in tangent coordinates at ``(q0, v0)``: central differences of
    ``state4(data) -> [x, x_dot, theta, theta_dot]`` over each position (on the manifold) and velocity."""
    nv = model.nv
    nx = 2 * nv + model.na
    P = np.zeros((4, nx))
    probe = mujoco.MjData(model)

    def read(dx):
        q = q0.copy()
        mujoco.mj_integratePos(model, q, dx[:nv], 1.0)
        probe.qpos[:] = q
        probe.qvel[:] = v0 + dx[nv:2 * nv]
        return state4(probe)

    for j in range(2 * nv):
        e = np.zeros(nx)
        e[j] = eps
        P[:, j] = (read(e) - read(-e)) / (2 * eps)
    return P


def slow_model(model, data, actuator: int, P: np.ndarray, *, step_s: float, slow_cut_per_s: float):
    """The 4-state (A, B) the readout ``P`` sees, from ``mjd_transitionFD`` at ``data``.

    Richardson over ``step_s`` and ``2 step_s``; the motor current (the dcmotor's activation) residualised
    (dI/dt = 0); of the modes slower than ``slow_cut_per_s`` the four most visible to the readouts kept.
    Returns ``(A4, B4, poles, fast_poles, current_pole)``.
    """
    A1, B1 = _jacobians(model, data, step_s)
    A2, B2 = _jacobians(model, data, 2 * step_s)
    Ac, Bc = 2 * A1 - A2, 2 * B1 - B2
    a = 2 * model.nv + int(model.actuator_actadr[actuator])
    keep = [i for i in range(Ac.shape[0]) if i != a]
    current_pole = float(Ac[a, a])
    Ar = Ac[np.ix_(keep, keep)] - np.outer(Ac[keep, a], Ac[a, keep]) / Ac[a, a]
    Br = Bc[keep] - np.outer(Ac[keep, a], Bc[a]) / Ac[a, a]
    Pr = P[:, keep]
    lam, V = np.linalg.eig(Ar)
    U = np.linalg.inv(V)
    # visibility of each mode to the readouts, each component scaled by its typical size
    scale = np.abs(Ar).max(axis=1) + 1.0
    vis = np.linalg.norm(Pr @ V, axis=0) / np.linalg.norm(V / scale[:, None], axis=0)
    slow = np.flatnonzero(np.abs(lam) < slow_cut_per_s)
    sel = slow[np.argsort(-vis[slow])][:4]
    S = Pr @ V[:, sel]
    A4 = (S @ np.diag(lam[sel]) @ np.linalg.inv(S)).real
    B4 = (S @ (U[sel] @ Br)).real
    rest = np.setdiff1d(np.arange(lam.size), sel)
    return A4, B4, np.sort_complex(lam[sel]), np.sort_complex(lam[rest]), current_pole


def _jacobians(model, data, h):
    nx = 2 * model.nv + model.na
    saved = model.opt.timestep
    model.opt.timestep = h
    try:
        A = np.zeros((nx, nx))
        B = np.zeros((nx, model.nu))
        mujoco.mjd_transitionFD(model, data, 1e-6, True, A, B, None, None)
    finally:
        model.opt.timestep = saved
    return (A - np.eye(nx)) / h, B / h


def linearise(spec: RigSpec | None = None, *, step_s: float = 1e-5, slow_cut_per_s: float = 300.0) -> Linearisation:
    """Continuous-time 4-state A, B of the MuJoCo model (friction off) at the level equilibrium.

    Parameters
    ----------
    spec : RigSpec, optional
    step_s : float
        The reduced step of the finite-difference transition (Richardson with 2 step_s).
    slow_cut_per_s : float
        Modes slower than this (|lambda| < cut) are the rolling-contact manifold; the contact
        modes are faster than 400 /s, the slowest physical pole (the motor) is about 105 /s.

    Returns
    -------
    Linearisation
    """
    spec = load_spec() if spec is None else spec
    model = mm.load_model(spec, friction=False)
    ix = mm.indices(model)
    data = mujoco.MjData(model)
    sink = mm.contact_sink_m(model)
    L, Lu, P = _lift_and_readout(model, data, ix, sink)
    A4, B4, poles, fast, current_pole = slow_model(model, data, ix.actuator, P, step_s=step_s,
                                                   slow_cut_per_s=slow_cut_per_s)
    return Linearisation(A=A4, B=B4, poles=poles, fast_poles=fast, current_pole=current_pole, step_s=step_s)


@dataclass(frozen=True)
class AsRun:
    """Continuous-time equivalent (A, B) of the twin's discrete map over one control period as it runs."""

    A: np.ndarray
    B: np.ndarray
    poles: np.ndarray
    physics_dt_s: float
    dt_s: float
    inductance: bool


def linearise_as_run(spec: RigSpec | None = None, *, physics_dt_s: float | None = None, dt_s: float | None = None,
                     inductance: bool = False, slow_cut_per_s: float = 300.0) -> AsRun:
    """The 4-state A, B that the twin (friction off) realises over one control period at its physics step.

    ``mjd_transitionFD`` at the physics step h gives the one-step map (Phi_h, Gamma_h) of the full
    state at the level equilibrium; one control period T = n h with the voltage held is
    ``Phi_T = Phi_h^n``, ``Gamma_T = sum_k Phi_h^k Gamma_h``. Its continuous-time equivalent is the
    matrix logarithm restricted to the 4 slow modes of the rolling-contact manifold (the same
    selection as :func:`linearise`): on each eigenvector of Phi_T with eigenvalue mu, lambda =
    log(mu)/T, and the ZOH input matrix is recovered consistently, b = lambda/(mu - 1) Gamma_T (1/T
    as mu -> 1); A = S diag(lambda) S^-1, B = S b in the readout coordinates (``scipy.linalg.logm``
    of the full map is the same on that subspace, but the contact modes' aliased eigenvalues make it
    complex elsewhere).

    ``inductance=False`` (default) makes the armature current quasi-static (L -> 1 ns, as the plant's
    ``inductance=False``): the 4-state model's own assumption, which :func:`linearise` makes by
    residualising the current, so that what differs from ``A_mujoco`` is the discretisation alone.
    """
    from ballbeam.models.mjcf import physics_dt_s_for

    spec = load_spec() if spec is None else spec
    h = physics_dt_s_for(spec, physics_dt_s)
    T = 1.0 / spec.sampling.control_rate_Hz if dt_s is None else float(dt_s)
    n = int(round(T / h))
    if n < 1 or abs(n * h - T) > 1e-12:
        raise ValueError(f"the physics step {h} s does not divide the control period {T} s")
    sp = spec if inductance else spec.with_values({"motor.inductance_H": 1e-9})
    model = mm.load_model(sp, friction=False, physics_dt_s=h)
    ix = mm.indices(model)
    data = mujoco.MjData(model)
    sink = mm.contact_sink_m(model)
    _, _, P = _lift_and_readout(model, data, ix, sink)
    nx = 2 * model.nv + model.na
    Ph = np.zeros((nx, nx))
    Gh = np.zeros((nx, model.nu))
    mujoco.mjd_transitionFD(model, data, 1e-6, True, Ph, Gh, None, None)
    PT, GT = np.eye(nx), np.zeros_like(Gh)
    for _ in range(n):
        GT = Ph @ GT + Gh
        PT = Ph @ PT
    mu, V = np.linalg.eig(PT)
    U = np.linalg.inv(V)
    tiny = np.abs(mu) < 1e-200
    lam = np.where(tiny, -np.inf, np.log(np.where(tiny, 1.0, mu)) / T)
    scale = np.abs((PT - np.eye(nx)) / T).max(axis=1) + 1.0
    vis = np.linalg.norm(P @ V, axis=0) / np.linalg.norm(V / scale[:, None], axis=0)
    slow = np.flatnonzero(np.abs(lam) < slow_cut_per_s)
    sel = slow[np.argsort(-vis[slow])][:4]
    ls, ms = lam[sel], mu[sel]
    near = np.abs(ms - 1.0) < 1e-12
    zoh = np.where(near, 1.0 / T, ls / np.where(near, 1.0, ms - 1.0))
    S = P @ V[:, sel]
    A4 = (S @ np.diag(ls) @ np.linalg.inv(S)).real
    B4 = (S @ (zoh[:, None] * (U[sel] @ GT))).real
    return AsRun(A=A4, B=B4, poles=np.sort_complex(ls), physics_dt_s=h, dt_s=T, inductance=inductance)


def significant_errors(M: np.ndarray, ref: np.ndarray, *, floor: float = 1e-2) -> np.ndarray:
    """|M - ref| / |ref| on the significant entries of ``ref``, NaN elsewhere.

    Significant: larger than ``floor`` x the largest entry of its row (a matrix of several columns,
    A) or of the column (a single column, B). The rows of A span four orders of magnitude (A[1,0] =
    -0.03 beside A[1,2] = 3.77); an entry below 1 % of its row's largest moves nothing the row does.
    """
    M, ref = np.asarray(M, float), np.asarray(ref, float)
    out = np.full(ref.shape, np.nan)
    axis = 1 if ref.shape[1] > 1 else 0
    big = np.abs(ref) > floor * np.abs(ref).max(axis=axis, keepdims=True)
    big &= ref != 0
    out[big] = np.abs(M[big] - ref[big]) / np.abs(ref[big])
    return out


def relative_errors(M: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """|M - ref| / |ref| entrywise; NaN where ref is zero."""
    M, ref = np.asarray(M, float), np.asarray(ref, float)
    out = np.full(ref.shape, np.nan)
    nz = ref != 0
    out[nz] = np.abs(M[nz] - ref[nz]) / np.abs(ref[nz])
    return out


# --- amplitude sweeps ----------------------------------------------------------------------------

def _nrms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300))


def _open_loop(held, ix, sink, a12, amp, x_window):
    data = mujoco.MjData(held)
    mm.place_ball(held, data, 0.0, amp, sink_m=sink)
    t_end = float(np.sqrt(2 * x_window / (a12 * amp)))
    n = int(round(t_end / held.opt.timestep))
    t = np.empty(n)
    x = np.empty(n)
    for k in range(n):
        mm.drive_beam(held, data, amp, 0.0, 0.0, ix=ix)
        mujoco.mj_step(held, data)
        t[k] = data.time
        x[k] = mm.state4(held, data, ix)[0]
    x_lin = 0.5 * a12 * amp * t ** 2
    return t, x, x_lin


def _linear_closed_loop(A, B, design, amp, dt, n):
    K = np.asarray(design.K_standard, float).ravel()
    ki = design.ki or 0.0
    z0 = np.array([0.0, 0.0, amp, 0.0])
    if design.ki is not None:
        Acl = np.zeros((5, 5))
        Acl[:4, :4] = A - B @ K[None, :]
        Acl[:4, 4] = -B[:, 0] * ki
        Acl[4, 0] = 1.0
        z0 = np.append(z0, 0.0)
    else:
        Acl = A - B @ K[None, :]
    Phi = sla.expm(Acl * dt)
    z = z0.copy()
    xl = np.empty(n)
    thl = np.empty(n)
    for k in range(n):
        z = Phi @ z
        xl[k], thl[k] = z[0], z[2]
    return xl, thl


def _closed_loop(model, ix, sink, design, A, B, amp, duration):
    data = mujoco.MjData(model)
    mm.place_ball(model, data, 0.0, amp, sink_m=sink)
    K = np.asarray(design.K_standard, float).ravel()
    ki = design.ki or 0.0
    dt = model.opt.timestep
    n = int(round(duration / dt))
    t = np.empty(n)
    x = np.empty(n)
    th = np.empty(n)
    integ = 0.0
    for k in range(n):
        s = mm.state4(model, data, ix)
        data.ctrl[ix.actuator] = -K @ s - ki * integ
        integ += s[0] * dt
        mujoco.mj_step(model, data)
        t[k] = data.time
        s = mm.state4(model, data, ix)
        x[k], th[k] = s[0], s[2]
    # the linear closed loop (continuous, with the integral state when the design has one)
    xl, thl = _linear_closed_loop(A, B, design, amp, dt, n)
    return t, x, xl, th, thl


def amplitude_sweep(spec: RigSpec | None = None, *, amplitudes_deg=AMPLITUDES_DEG, preset_name: str = "5.3.1",
                    x_window_m: float = 0.25, closed_loop_s: float = 4.0,
                    lin: Linearisation | None = None, progress=None) -> dict:
    """The open- and closed-loop sweeps (see the module docstring). Traces are included.

    With ``lin`` (the MuJoCo model's own linearisation) the closed loop is also set against
    the linear closed loop of ``lin.A, lin.B`` (``closed_loop_error_vs_mujoco_linear``): that
    isolates the nonlinearity from the entries the analytic model lacks. ``progress(k)`` is called with
    the number of amplitudes done after each.
    """
    from ballbeam.control.presets import preset

    spec = load_spec() if spec is None else spec
    model = mm.load_model(spec, friction=False)
    ix = mm.indices(model)
    sink = mm.contact_sink_m(model)
    held = mm.hold_beam(model)
    A, B, _, _ = matrices(spec, PHYSICAL)
    design = preset(spec, preset_name)
    rows = []
    for amp_deg in amplitudes_deg:
        amp = float(np.radians(amp_deg))
        t_o, x_o, xl_o = _open_loop(held, ix, sink, A[1, 2], amp, x_window_m)
        t_c, x_c, xl_c, th_c, thl_c = _closed_loop(model, ix, sink, design, A, B, amp, closed_loop_s)
        extra = {}
        if lin is not None:
            xm, _ = _linear_closed_loop(lin.A, lin.B, design, amp, model.opt.timestep, t_c.size)
            extra["closed_loop_error_vs_mujoco_linear"] = _nrms(x_c, xm)
        rows.append({**extra,
            "amplitude_deg": float(amp_deg),
            "open_loop_error": _nrms(x_o, xl_o),
            "closed_loop_error": _nrms(x_c, xl_c),
            "closed_loop_theta_error": _nrms(th_c, thl_c),
            "_traces": {"open": (t_o, x_o, xl_o), "closed": (t_c, x_c, xl_c, th_c, thl_c)},
        })
        if progress is not None:
            progress(len(rows))

    def first_past(key):
        for r in rows:
            if r[key] > THRESHOLD:
                return r["amplitude_deg"]
        return None

    return {"preset": preset_name, "rows": rows,
            "open_loop_passes_5pct_at_deg": first_past("open_loop_error"),
            "closed_loop_passes_5pct_at_deg": first_past("closed_loop_error"),
            "closed_loop_vs_mujoco_linear_passes_5pct_at_deg":
                first_past("closed_loop_error_vs_mujoco_linear") if lin is not None else None}


def report(spec: RigSpec | None = None, *, preset_name: str = "5.3.1", with_traces: bool = False,
           physics_dt_s: float | None = None, progress=None) -> dict:
    """Everything ``validate-linearisation`` prints: a JSON-ready dict; ``progress(done, total)`` after each
    part (the linearisation, each amplitude of the sweep, the linearisation as run).

    Keys: ``A_mujoco``, ``B_mujoco``, ``A_linear``, ``B_linear`` (physical sign),
    ``A_thesis``, ``B_thesis``, ``relative_error`` / ``relative_error_thesis`` (``A`` and ``B``,
    null where the analytic entry is zero), ``max_relative_error`` / ``max_relative_error_thesis``,
    ``extra_entries`` (entries the analytic model lacks), ``A_as_run`` / ``B_as_run`` and ``as_run``
    (the twin as it runs at ``physics_dt_s``, :func:`linearise_as_run`, with its significant entries'
    errors against ``A_mujoco``), poles, ``amplitudes`` (a list of
    {amplitude_deg, open_loop_error, closed_loop_error, closed_loop_theta_error}), the amplitudes
    where 5 % is passed, and the wall time.
    """
    spec = load_spec() if spec is None else spec
    t0 = time.perf_counter()
    total = len(AMPLITUDES_DEG) + 2
    report_ = progress if progress is not None else (lambda done, n: None)
    report_(0, total)
    lin = linearise(spec)
    report_(1, total)
    A_p, B_p, _, _ = matrices(spec, PHYSICAL)
    A_t, B_t, _, _ = matrices(spec, THESIS_CH4)
    sweep = amplitude_sweep(spec, preset_name=preset_name, lin=lin, progress=lambda k: report_(1 + k, total))
    run = linearise_as_run(spec, physics_dt_s=physics_dt_s)
    report_(total, total)
    err_run = {"A": significant_errors(run.A, lin.A), "B": significant_errors(run.B, lin.B)}

    def js(M):
        return [[None if not np.isfinite(v) else float(v) for v in row] for row in np.atleast_2d(M)]

    err_p = {"A": relative_errors(lin.A, A_p), "B": relative_errors(lin.B, B_p)}
    err_t = {"A": relative_errors(lin.A, A_t), "B": relative_errors(lin.B, B_t)}
    extra = [{"entry": f"{'A' if M is lin.A else 'B'}[{i},{j}]", "value": float(M[i, j])}
             for M, R in ((lin.A, A_p), (lin.B, B_p)) for i in range(M.shape[0]) for j in range(M.shape[1])
             if R[i, j] == 0 and abs(M[i, j]) > 1e-3]
    rows = []
    for r in sweep["rows"]:
        row = {k: v for k, v in r.items() if k != "_traces"}
        rows.append(row)
    out = {
        "method": "mjd_transitionFD at a reduced step, Richardson to h->0; motor current residualised; "
                  "slow modes of the rolling-contact manifold (see ballbeam.twin.validate)",
        "state": ["x", "x_dot", "theta", "theta_dot"],
        "input": "motor voltage (V)",
        "A_mujoco": js(lin.A), "B_mujoco": js(lin.B),
        "A_linear": js(A_p), "B_linear": js(B_p),
        "A_thesis": js(A_t), "B_thesis": js(B_t),
        "relative_error": {k: js(v) for k, v in err_p.items()},
        "relative_error_thesis": {k: js(v) for k, v in err_t.items()},
        "max_relative_error": float(np.nanmax(np.concatenate([err_p["A"].ravel(), err_p["B"].ravel()]))),
        "max_relative_error_thesis": float(np.nanmax(np.concatenate([err_t["A"].ravel(), err_t["B"].ravel()]))),
        "coupling_A30": {"mujoco": float(lin.A[3, 0]), "physical": float(A_p[3, 0]), "thesis": float(A_t[3, 0])},
        "extra_entries": extra,
        "A_as_run": js(run.A), "B_as_run": js(run.B),
        "as_run": {"physics_dt_s": run.physics_dt_s, "dt_s": run.dt_s,
                   "method": "matrix log of the discrete map over one control period at the physics step "
                             "(mjd_transitionFD, current quasi-static), on the 4 slow modes; ZOH input matrix",
                   "relative_error_vs_mujoco": {k: js(v) for k, v in err_run.items()},
                   "max_significant_error": float(np.nanmax(np.concatenate([err_run["A"].ravel(),
                                                                           err_run["B"].ravel()]))),
                   "poles": [[float(z.real), float(z.imag)] for z in run.poles]},
        "poles_mujoco": [[float(z.real), float(z.imag)] for z in lin.poles],
        "poles_linear": [[float(z.real), float(z.imag)] for z in np.sort_complex(np.linalg.eigvals(A_p))],
        "motor_current_pole_per_s": lin.current_pole,
        "preset": sweep["preset"],
        "error_metric": "||x_mujoco - x_linear||_2 / ||x_linear||_2 over the response (1 ms samples)",
        "amplitudes": rows,
        "open_loop_passes_5pct_at_deg": sweep["open_loop_passes_5pct_at_deg"],
        "closed_loop_passes_5pct_at_deg": sweep["closed_loop_passes_5pct_at_deg"],
        "closed_loop_vs_mujoco_linear_passes_5pct_at_deg": sweep["closed_loop_vs_mujoco_linear_passes_5pct_at_deg"],
        "wall_time_s": time.perf_counter() - t0,
    }
    if with_traces:
        out["_traces"] = [r["_traces"] for r in sweep["rows"]]
    return out


def plot(rep: dict, path) -> None:
    """A PNG: error against amplitude (with the 5 % line) and the responses, MuJoCo against linear.

    ``rep`` must come from ``report(..., with_traces=True)``.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = rep["amplitudes"]
    amps = [r["amplitude_deg"] for r in rows]
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.6))
    ax[0].plot(amps, [100 * r["open_loop_error"] for r in rows], "o-", label="open loop (beam held at A)")
    ax[0].plot(amps, [100 * r["closed_loop_error"] for r in rows], "s-", label=f"closed loop ({rep['preset']})")
    if "closed_loop_error_vs_mujoco_linear" in rows[0]:
        ax[0].plot(amps, [100 * r["closed_loop_error_vs_mujoco_linear"] for r in rows], "^:",
                   label="closed loop vs MuJoCo's own linearisation")
    ax[0].axhline(100 * THRESHOLD, color="k", ls="--", lw=1, label="5 %")
    ax[0].set_xlabel("beam amplitude A (deg)")
    ax[0].set_ylabel("normalised RMS error of x (%)")
    ax[0].set_title("where the linear model stops being true")
    ax[0].legend()
    ax[0].grid(alpha=0.3)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, (r, tr) in enumerate(zip(rows, rep["_traces"])):
        c = colors[k % len(colors)]
        t, x, xl = tr["open"]
        ax[1].plot(t, x, color=c, label=f"{r['amplitude_deg']:g} deg MuJoCo")
        ax[1].plot(t, xl, color=c, ls="--")
        t, x, xl, _, _ = tr["closed"]
        ax[2].plot(t, x, color=c, label=f"{r['amplitude_deg']:g} deg")
        ax[2].plot(t, xl, color=c, ls="--")
    ax[1].set_title("open loop: ball released on a held beam (dashed: linear)")
    ax[1].set_xlabel("t (s)")
    ax[1].set_ylabel("x (m)")
    ax[1].legend(fontsize=8)
    ax[2].set_title("closed loop from theta0 = A (dashed: linear)")
    ax[2].set_xlabel("t (s)")
    ax[2].set_ylabel("x (m)")
    for a in ax[1:]:
        a.grid(alpha=0.3)
    fig.suptitle(f"MuJoCo vs linear model: max entry error {100 * rep['max_relative_error']:.2f} % (physical sign), "
                 f"{100 * rep['max_relative_error_thesis']:.0f} % (thesis sign); the twin as run at "
                 f"{rep['as_run']['physics_dt_s'] * 1e3:g} ms: {100 * rep['as_run']['max_significant_error']:.2f} % "
                 f"from the small-step limit (A[3,3] {rep['A_as_run'][3][3]:.2f} vs {rep['A_mujoco'][3][3]:.2f}, "
                 f"B[3] {rep['B_as_run'][3][0]:.3f} vs {rep['B_mujoco'][3][0]:.3f})", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
