"""Closed-loop and decoupled simulation of an identified plant, and the fit of a plant on a run."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from scipy import linalg, signal

from ballbeam.control.closed_loop import ChainedPlant, ClosedLoop

from .blocks import _BlockProblem
from .chain import LoopChain
from .data import IdData, fit_percent, prepare_data
from .plant import GreyPlant

__all__ = ["simulate_closed_loop", "validate"]


# --------------------------------------------------------------------------------------
# simulation for fit and validation
# --------------------------------------------------------------------------------------
def _powers(Ad: np.ndarray, N: int, block: int = 256) -> np.ndarray:
    """``Ad^k`` for k = 0..N-1 as an (N, n, n) array, in batches (no per-sample Python loop)."""
    n = Ad.shape[0]
    first = np.empty((min(block, N), n, n))
    P = np.eye(n)
    for k in range(len(first)):
        first[k] = P
        P = Ad @ P
    out = [first]
    step = P  # Ad^block
    cur = first
    done = len(first)
    while done < N:
        cur = cur @ step
        out.append(cur[: N - done])
        done += len(out[-1])
    return np.concatenate(out)[:N]


def _dsim(Ad: np.ndarray, Bd: np.ndarray, Cd: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forced response (zero initial state) and free-response basis of a stable discrete system.

    Returns ``y`` (N, outputs) and ``free`` (N, outputs, n) with ``free[k] = Cd Ad^k``.
    """
    N = len(w)
    Pk = _powers(Ad, N)
    free = np.einsum("oi,kij->koj", Cd, Pk)
    h = free @ Bd.ravel()  # (N, outputs): impulse response C Ad^k Bd
    y = np.empty((N, Cd.shape[0]))
    for o in range(Cd.shape[0]):
        y[:, o] = np.r_[0.0, signal.fftconvolve(h[:, o], w)[: N - 1]]
    return y, free


def simulate_closed_loop(A, B, feedback, e, dt_s: float, *, reference=None, y_measured=None):
    """Simulate ``x' = A x + B u``, ``u = -K (x - [r,0,0,0]) + e`` (zero-order hold on u).

    With ``y_measured`` ((N, 2) of x, theta) the initial state is fitted to it by least
    squares; otherwise it is zero.

    Returns
    -------
    y : (N, 2) ndarray
        Simulated x (m) and theta (rad).
    u : (N,) ndarray
        The plant input of the simulation (V).
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(4, 1)
    K = np.asarray(feedback, dtype=float).reshape(1, 4)
    e = np.asarray(e, dtype=float)
    w = e if reference is None else e + K[0, 0] * np.asarray(reference, dtype=float)
    Acl = A - B @ K
    M = linalg.expm(np.block([[Acl, B], [np.zeros((1, 5))]]) * dt_s)
    Ad, Bd = M[:4, :4], M[:4, 4:]
    Cfull = np.vstack([np.eye(4)])
    ys, free = _dsim(Ad, Bd, Cfull, w)
    x0 = np.zeros(4)
    if y_measured is not None:
        ym = np.asarray(y_measured, dtype=float)
        G = np.vstack([free[:, 0, :], free[:, 2, :]])
        r = np.r_[ym[:, 0] - ys[:, 0], ym[:, 1] - ys[:, 2]]
        sc = np.r_[np.full(len(e), 1.0 / (np.std(ym[:, 0]) or 1.0)), np.full(len(e), 1.0 / (np.std(ym[:, 1]) or 1.0))]
        x0, *_ = np.linalg.lstsq(G * sc[:, None], r * sc, rcond=None)
    states = ys + np.einsum("koj,j->ko", free, x0)
    u = w - states @ K.ravel()
    return states[:, [0, 2]], u


def simulate_grey_state_feedback(parameters, spec, feedback, e, dt_s: float, *, reference=None, x0=None) -> np.ndarray:
    """The grey box with its friction (:class:`~.plant.GreyPlant`) under state feedback on its own state,
    ``u = -K (s - [r, 0, 0, 0]) + e`` held over each sample (the loop of :func:`simulate_closed_loop`, the
    thesis' Simulink loop). Returns (x, theta) per sample; NaN from a sample where the plant has left."""
    K = [float(v) for v in np.ravel(feedback)]
    N = len(e)
    el = np.asarray(e, dtype=float).tolist()
    r = (np.zeros(N) if reference is None else np.asarray(reference, dtype=float)).tolist()
    plant = GreyPlant(parameters, spec, dt_s, x0)
    out = np.full((N, 2), math.nan)
    k0, k1, k2, k3 = K
    for k in range(N):
        x, xd, th, w = plant.x, plant.xd, plant.beam[0], plant.beam[1]
        if abs(x) > 1e3 or abs(th) > 1e3 or not (math.isfinite(x) and math.isfinite(th)):
            break
        out[k, 0], out[k, 1] = x, th
        plant.step(el[k] - (k0 * (x - r[k]) + k1 * xd + k2 * th + k3 * w))
    return out


class _ZohPlant:
    """The linear plant discretised exactly (zero-order hold), as a plant of the closed-loop step.

    ``reset`` puts it on its full initial state ``x0`` (positions and rates); its angle is
    absolute, as the logged one is.
    """

    def __init__(self, A, B, dt_s: float, x0=None):
        A = np.asarray(A, dtype=float)
        B = np.asarray(B, dtype=float).reshape(4, 1)
        M = linalg.expm(np.block([[A, B], [np.zeros((1, 5))]]) * dt_s)
        self.Ad, self.Bd = M[:4, :4].tolist(), M[:4, 4].tolist()
        self.x0 = [0.0] * 4 if x0 is None else [float(v) for v in x0]
        self.reset()

    def reset(self, *_ignored) -> None:
        self.s = list(self.x0)

    def observe(self) -> tuple[float, float]:
        return self.s[0], self.s[2]

    def step(self, motor_V: float, push_N: float = 0.0) -> tuple[float, float]:
        s0, s1, s2, s3 = self.s
        (a0, a1, a2, a3), Bd = self.Ad, self.Bd      # unrolled: this is the closed-loop fit's inner loop
        x = a0[0] * s0 + a0[1] * s1 + a0[2] * s2 + a0[3] * s3 + Bd[0] * motor_V
        th = a2[0] * s0 + a2[1] * s1 + a2[2] * s2 + a2[3] * s3 + Bd[2] * motor_V
        self.s = [x, a1[0] * s0 + a1[1] * s1 + a1[2] * s2 + a1[3] * s3 + Bd[1] * motor_V,
                  th, a3[0] * s0 + a3[1] * s1 + a3[2] * s2 + a3[3] * s3 + Bd[3] * motor_V]
        return x, th


def _simulate_with_controller(A, B, controller, e, dt_s, reference=None, x0=None, chain: LoopChain | None = None,
                              grey=None):
    """Step the plant (exact ZOH discretisation) with a runtime controller object, through the
    closed-loop step (:class:`~ballbeam.control.closed_loop.ClosedLoop`).

    With ``chain`` the loop has the rig's pieces the controller sees, without noise: the
    position sensor's low-pass on x (what is logged and fed back), and the command path
    (volts / amplifier gain, the board limit, the command low-pass, times the gain, the
    amplifier's rail) between the controller and the plant. Returns the measured (x, theta)
    per sample; NaN from a sample where the plant has left (|x| or |theta| above 1e3).
    ``grey`` = (parameters, spec): the plant is that grey box with its friction (:class:`GreyPlant`), not A, B.
    """
    N = len(e)
    r = (np.zeros(N) if reference is None else np.asarray(reference, dtype=float)).tolist()
    el = np.asarray(e, dtype=float).tolist()
    plant = _ZohPlant(A, B, dt_s, x0) if grey is None else GreyPlant(grey[0], grey[1], dt_s, x0)
    rig = ChainedPlant(None, plant, dt_s, noise_samples=N, constants=(chain or LoopChain()).constants(dt_s))
    loop = ClosedLoop(controller, rig)
    # the encoder's zero at theta = 0 (the logged angle is absolute), the sensor settled at x0
    loop.reset(plant.x0[0], 0.0)
    rec = [[0.0] * N for _ in range(9)]
    run = loop.stepper(r, el, [0.0] * N, rec)
    for k in range(N):
        run(k, k + 1)
        xs, ths = plant.observe()
        if abs(xs) > 1e3 or abs(ths) > 1e3:
            rec[2][k + 1:] = rec[3][k + 1:] = [math.nan] * (N - k - 1)
            break
    y = np.column_stack([rec[2], rec[3]])    # the measured x and theta
    return y


def _decoupled_sim(A, B, data: IdData) -> np.ndarray:
    out = np.empty((data.n, 2))
    for blk in (0, 1):
        y, yo, u = data.block_signals(blk)
        prob = _BlockProblem(y, yo, u, data.dt_s, blk, A, B, lambda p: {}, "oe", 0)
        out[:, blk] = prob.simulate(np.zeros(0))
    return out


def validate(A, B, t, u, x, theta, e=None, *, feedback=None, controller=None, reference=None,
             chain: LoopChain | None = None, grey=None) -> tuple[dict, str, np.ndarray]:
    """Fit (%) of a plant on a run, by simulation.

    Returns
    -------
    fit : dict
        ``{"x": ..., "theta": ...}`` (%).
    kind : str
        "closed-loop simulation" (feedback given: e -> y), "closed-loop simulation with the
        controller" (a runtime controller object) or "decoupled simulation" (each block
        driven by the other's measured output and the logged u).
    yhat : (N, 2) ndarray

    ``grey`` = (parameters, spec) of ``identify --friction``: the closed-loop simulation with the controller
    runs that grey box as fitted, friction and the ball's exact kinematics included
    (:class:`~ballbeam.control.identify.plant.GreyPlant`), in place of A, B.
    """
    data = replace(prepare_data(t, u, x, theta, e, reference=reference), chain=chain)
    return _fit(np.asarray(A, float), np.asarray(B, float).reshape(4, 1), data, feedback, controller, grey=grey)


def _grey_decoupled(A, B, data: IdData, grey) -> np.ndarray:
    """The decoupled simulation of the grey box with its friction: the beam block's free run with the Coulomb
    law from the logged u and x (:func:`~.friction.simulate_beam`), the ball block from the logged angle with
    the rolling resistance on its input as it was fitted (``theta_e - c_rr sign(x')``)."""
    from .friction import simulate_beam
    params, spec = grey
    out = _decoupled_sim(A, B.ravel(), _with_rolling_resistance(data, params))
    out[:, 1] = simulate_beam(params, spec, data.u, data.x, data.theta, data.dt_s)
    return out


def _with_rolling_resistance(data: IdData, params) -> IdData:
    from .data import ball_direction
    crr = float(params.get("rolling_resistance_coefficient", 0.0) or 0.0)
    if crr == 0.0:
        return data
    base = data.theta if data.theta_ball is None else data.theta_ball
    return replace(data, theta_ball=base - crr * ball_direction(data))


def _fit(A, B, data: IdData, feedback, controller, grey=None):
    """The fit (%) of a plant on a run, by the simulation the run allows; with ``grey`` = (parameters, spec) of
    ``identify --friction`` every branch simulates that grey box as fitted, friction included."""
    ym = np.column_stack([data.x, data.theta])
    friction = grey is not None
    if feedback is not None and data.e is not None:
        if friction:
            # from the logged start at rest, as the controller branch: the linear model's least-squares start
            # is that model's, and a stick-slip loop run from it drifts off the log
            yhat = simulate_grey_state_feedback(grey[0], grey[1], feedback, data.e, data.dt_s,
                                                reference=data.reference, x0=[data.x[0], 0.0, data.theta[0], 0.0])
            kind = "closed-loop simulation of the grey box with friction"
        else:
            yhat, _ = simulate_closed_loop(A, B, feedback, data.e, data.dt_s, reference=data.reference, y_measured=ym)
            kind = "closed-loop simulation"
    elif controller is not None and data.e is not None:
        yhat = _simulate_with_controller(A, B, controller, data.e, data.dt_s, data.reference,
                                         x0=[data.x[0], 0.0, data.theta[0], 0.0], chain=data.chain, grey=grey)
        kind = "closed-loop simulation with the controller" + (" and the signal chain" if data.chain else "")
        if friction:
            kind += " (grey box with friction)"
    else:
        yhat = _grey_decoupled(A, B, data, grey) if friction else _decoupled_sim(A, B.ravel(), data)
        kind = "decoupled simulation" + (" of the grey box with friction" if friction else "")
    if not np.all(np.isfinite(yhat)):
        return {"x": float("nan"), "theta": float("nan")}, kind, yhat
    fit = {"x": fit_percent(data.x, yhat[:, 0]), "theta": fit_percent(data.theta, yhat[:, 1])}
    return fit, kind, yhat
