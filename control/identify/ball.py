"""The ball row alone (``identify --method ball``): from the beam angle to the ball position, open or closed loop.

The model::

    x'' = k sin(alpha(t - tau) - alpha0) - c x' - p x,          y = x + measurement noise,

with ``k`` the ball gain (g / rf for a ball rolling on the beam: ``rf = g / k`` is the rolling
factor), ``alpha0`` the angle at which the ball rests (a sensor or level offset), ``c`` a viscous
rolling loss, ``tau`` the lag of the logged angle behind the angle the ball feels (a logger's or a
sensor's delay; negative where the angle is logged late) and ``p`` a position term (a curved or
sagging beam, a centring spring; fitted only where the data need it, see :func:`identify_ball`).

The ball's double integrator is unstable, so a free simulation over a closed-loop log diverges from
any error in the start or the parameters. The criterion here is the prediction error of the model's
steady-state Kalman predictor (innovations form): the state ``[x, x']`` is predicted one sample
ahead from the measured ``alpha`` (a first-order hold of its samples, :class:`_Input`) and corrected by the
measured ``x`` with the gain of the Riccati equation for white acceleration noise of intensity
``q`` and white position noise of variance ``r``; ``log(q/r)`` is estimated with the physical
parameters (Ljung's innovations-form PEM; a predictor of an unstable plant is stable). The initial
state enters the innovations linearly and is projected out. ``scipy.optimize.least_squares``
minimises the sum of squared innovations; the standard errors are ``sqrt(diag(s^2 (J^T J)^-1))``
of its Jacobian, credible where the innovations are white (checked: their lag-1..10
autocorrelation is reported, and :mod:`tests.test_identify_ball` compares the errors with the
spread over data segments).

The parameters come from the first part of the log; the last ``validate_fraction`` is held out and
the model's k-step-ahead predictions there (the predictor's state at ``t - k`` run ``k`` steps on the
measured angle) give ``prediction_fit_pct`` (Ch. 5's fit measure). Beside it, the same predictor
without the beam angle (``k = 0``: a ball coasting with the estimated loss): a ball model that does
not predict better than that has found nothing in the angle, and says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import optimize

from ballbeam.models.runlog import non_finite

from .blocks import _expm_small, _keep
from .checks import ball_warnings
from .data import IdentificationError, fit_percent

__all__ = ["BallOptions", "BallResult", "identify_ball", "ball_predictions", "HORIZONS"]

#: the k-step-ahead horizons of ``prediction_fit_pct`` (samples)
HORIZONS = (1, 10, 20)
#: the parameter names, in the order of the solver's vector
_NAMES = ("ball_gain_m_s2_per_rad", "angle_offset_rad", "damping_per_s", "delay_s", "log_noise_ratio",
          "position_term_per_s2")


@dataclass(frozen=True)
class BallOptions:
    """Options of :func:`identify_ball`.

    ``validate_fraction``: the held-out last part of the log. ``position_term``: "auto" (fitted where
    the held-out prediction needs it), "on" or "off". ``delay``: fit the lag (True) or hold it at 0.
    ``max_delay_s``: the lag's bound either way. ``horizons``: the k of the k-step fits.
    """

    validate_fraction: float = 0.5
    position_term: str = "auto"
    delay: bool = True
    max_delay_s: float = 0.3
    horizons: tuple[int, ...] = HORIZONS


@dataclass
class BallResult:
    parameters: dict[str, float]
    stderr: dict[str, float]
    prediction_fit_pct: dict[str, float]
    baseline_fit_pct: dict[str, float]
    n_estimation: int
    n_validation: int
    dt_s: float
    details: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    @property
    def ball_gain(self) -> float:
        return self.parameters["ball_gain_m_s2_per_rad"]


# --------------------------------------------------------------------------------------------
# the model: discretisation, predictor, innovations
# --------------------------------------------------------------------------------------------
#: Gauss-Legendre nodes and weights on [0, 1] for the hold integrals of :func:`_discrete`
_GL_NODES, _GL_WEIGHTS = (lambda n, w: (0.5 * (n + 1.0), 0.5 * w))(*np.polynomial.legendre.leggauss(12))


def _discrete(k: float, c: float, p: float, dt: float):
    """Exact discretisation of ``[x, v]' = [[0, 1], [-p, -c]] [x, v] + [0, k] u`` with ``u`` linear between
    samples (first-order hold): ``s+ = Ad s + G0 u_k + G1 u_k+1``; and the discrete process-noise
    covariance of unit white acceleration noise. Without a position term (``p = 0``) ``e^{A s} = [[1, (1 -
    e^{-c s})/c], [0, e^{-c s}]]`` and the hold integrals are 12-point Gauss-Legendre quadratures of smooth
    exponentials (exact to rounding for ``|c| dt`` up to ~10); with one, Van Loan's matrix exponentials."""
    if p == 0.0:
        s = _GL_NODES * dt
        w = _GL_WEIGHTS * dt
        x = c * s
        e = np.exp(-x)
        phi1 = np.where(np.abs(x) > 1e-8, -np.expm1(-x) / np.where(x == 0, 1.0, c), s)   # (1 - e^{-cs})/c
        ex = math.exp(-c * dt)
        Ad = np.array([[1.0, (-math.expm1(-c * dt) / c) if abs(c * dt) > 1e-8 else dt], [0.0, ex]])
        # u(tau) over the sample, tau = dt - s: G0 weighs u_k by s/dt, G1 weighs u_k+1 by 1 - s/dt
        r = s / dt
        G0 = k * np.array([w @ (phi1 * r), w @ (e * r)])
        G1 = k * np.array([w @ (phi1 * (1.0 - r)), w @ (e * (1.0 - r))])
        Q = np.array([[w @ (phi1 * phi1), w @ (phi1 * e)], [w @ (phi1 * e), w @ (e * e)]])
        return Ad, G0, G1, Q
    A = np.array([[0.0, 1.0], [-p, -c]])
    M = np.zeros((4, 4))
    M[:2, :2] = A * dt
    M[1, 2] = k * dt
    M[2, 3] = 1.0
    E = _expm_small(M)
    Ad, g1, g2 = E[:2, :2], E[:2, 2], E[:2, 3]
    V = np.zeros((4, 4))
    V[:2, :2] = -A * dt
    V[1, 3] = dt
    V[2:, 2:] = A.T * dt
    F = _expm_small(V)
    Q = F[2:, 2:].T @ F[:2, 2:]
    return Ad, g1 - g2, g2, 0.5 * (Q + Q.T)


def _gain(Ad, Q, ratio: float):
    """Steady-state one-step predictor gain ``K`` and innovation variance ``S`` (in units of the measurement
    variance) for process noise ``ratio Q``: the filtering Riccati equation solved by the structure-preserving
    doubling algorithm (quadratic convergence; 2 x 2 arithmetic in plain floats, the solver's inner loop)."""
    (a00, a01), (a10, a11) = np.asarray(Ad, float).tolist()     # plain floats, not numpy scalars (5x slower)
    (q00, q01), (q10, q11) = np.asarray(Q, float).tolist()
    ratio = float(ratio)
    # SDA on the dual (control-form) DARE: A0 = Ad', G0 = C' R^-1 C = e0 e0', H0 = ratio Q
    A = [a00, a10, a01, a11]                      # Ad' row-major
    G = [1.0, 0.0, 0.0, 0.0]
    H = [ratio * q00, ratio * q01, ratio * q10, ratio * q11]
    for _ in range(60):
        # W = (I + G H)^-1
        m00, m01 = 1.0 + G[0] * H[0] + G[1] * H[2], G[0] * H[1] + G[1] * H[3]
        m10, m11 = G[2] * H[0] + G[3] * H[2], 1.0 + G[2] * H[1] + G[3] * H[3]
        det = m00 * m11 - m01 * m10
        if not (det != 0.0 and math.isfinite(det)):
            raise IdentificationError("ball: the Riccati equation of the predictor has no solution at this point")
        w00, w01, w10, w11 = m11 / det, -m01 / det, -m10 / det, m00 / det
        # AW = A W
        aw00, aw01 = A[0] * w00 + A[1] * w10, A[0] * w01 + A[1] * w11
        aw10, aw11 = A[2] * w00 + A[3] * w10, A[2] * w01 + A[3] * w11
        An = [aw00 * A[0] + aw01 * A[2], aw00 * A[1] + aw01 * A[3], aw10 * A[0] + aw11 * A[2], aw10 * A[1] + aw11 * A[3]]
        # G + A W G A'
        t00, t01 = aw00 * G[0] + aw01 * G[2], aw00 * G[1] + aw01 * G[3]
        t10, t11 = aw10 * G[0] + aw11 * G[2], aw10 * G[1] + aw11 * G[3]
        Gn = [G[0] + t00 * A[0] + t01 * A[1], G[1] + t00 * A[2] + t01 * A[3],
              G[2] + t10 * A[0] + t11 * A[1], G[3] + t10 * A[2] + t11 * A[3]]
        # H + A' H W A  (W A = (A' W')' ...): compute H W first
        hw00, hw01 = H[0] * w00 + H[1] * w10, H[0] * w01 + H[1] * w11
        hw10, hw11 = H[2] * w00 + H[3] * w10, H[2] * w01 + H[3] * w11
        r00, r01 = hw00 * A[0] + hw01 * A[2], hw00 * A[1] + hw01 * A[3]
        r10, r11 = hw10 * A[0] + hw11 * A[2], hw10 * A[1] + hw11 * A[3]
        Hn = [H[0] + A[0] * r00 + A[2] * r10, H[1] + A[0] * r01 + A[2] * r11,
              H[2] + A[1] * r00 + A[3] * r10, H[3] + A[1] * r01 + A[3] * r11]
        done = abs(Hn[0] - H[0]) + abs(Hn[3] - H[3]) + abs(Hn[1] - H[1]) <= 1e-13 * (abs(Hn[0]) + abs(Hn[3]) + 1e-300)
        A, G, H = An, Gn, Hn
        if done:
            break
    else:
        raise IdentificationError("ball: the Riccati equation of the predictor did not converge at this point")
    if not all(math.isfinite(v) for v in H):
        raise IdentificationError("ball: the Riccati equation of the predictor has no solution at this point")
    P = np.array([[H[0], H[1]], [H[2], H[3]]])
    S = float(P[0, 0]) + 1.0
    K = (Ad @ P[:, 0]) / S
    return K, S


#: sub-steps per sample of the angle's spline (the input term's quadrature); 1: a first-order hold of the
#: samples. A spline with 8 sub-steps takes 5x as long and moved the gain's bias on a 10 Hz log of a beam with
#: a 50 ms servo lag (tests/_idsim.simulate_ball) from +2.7 % to +2.0 %: what the beam does between the samples
#: is not in the log either way (the remaining bias is that aliasing), so the default is the hold
SUBSTEPS = 1


class _Input:
    """The angle's contribution to the state over each sample interval, ``W[i] = int e^{A(t_i+1 - s)} b u(s) ds``
    with ``u(s) = sin(alpha(s - tau) - alpha0)``, exact for ``u`` linear between :data:`SUBSTEPS` points a
    sample: with one, the first-order hold of the samples (the delay by linear interpolation); with more, the
    angle through a cubic spline of its samples."""

    def __init__(self, t, alpha, substeps: int = SUBSTEPS):
        from scipy.interpolate import CubicSpline
        self.t = np.asarray(t, float)
        self.m = int(substeps)
        self.spline = CubicSpline(self.t, np.asarray(alpha, float), bc_type="not-a-knot") if self.m > 1 else None
        frac = np.arange(self.m + 1) / self.m
        dt = np.diff(self.t)
        self.tf = self.t[:-1, None] + dt[:, None] * frac[None, :]          # (N-1, m+1)
        self.t0, self.t1 = float(self.t[0]), float(self.t[-1])
        self.alpha = np.asarray(alpha, float)

    def terms(self, k, c, p, a0, tau, dt, hold=None):
        Ad_s, G0_s, G1_s = hold if (hold is not None and self.m == 1) else _discrete(k, c, p, dt / self.m)[:3]
        m = self.m
        Cf = np.zeros((m + 1, 2))
        P = np.eye(2)
        pw = [P]
        for _ in range(m):
            P = Ad_s @ P
            pw.append(P)
        for jj in range(m):
            Cf[jj] += pw[m - 1 - jj] @ G0_s
            Cf[jj + 1] += pw[m - 1 - jj] @ G1_s
        ts = np.clip(self.tf - tau, self.t0, self.t1)
        a = self.spline(ts) if self.spline is not None else (self.alpha[:, None] if tau == 0.0 else None)
        if a is None:
            a = np.interp(ts.ravel(), self.t, self.alpha).reshape(ts.shape)
        elif self.spline is None:
            a = np.column_stack([self.alpha[:-1], self.alpha[1:]])
        u = np.sin(a - a0)
        return u @ Cf, np.r_[u[:, 0], u[-1, -1]]


def _powers_seq(F, v0, N) -> np.ndarray:
    """``F^i v0`` for i = 0..N-1 (N, 2), by the recurrence of F's characteristic polynomial (Cayley-Hamilton)."""
    from scipy.signal import lfilter
    tr, det = F[0, 0] + F[1, 1], F[0, 0] * F[1, 1] - F[0, 1] * F[1, 0]
    v0 = np.asarray(v0, float)
    v1 = F @ v0
    den = [1.0, -tr, det]
    imp = np.zeros(N)
    imp[0] = 1.0
    return np.column_stack([lfilter([v0[j], v1[j] - tr * v0[j]], den, imp) for j in range(2)])


def _run(Ad, W, K, y, H=None):
    """The predictor over the samples from a zero start: the one-step predicted states ``s(i|i-1)`` (N, 2), the
    basis ``H`` (N, 2) of the innovations' dependence on the initial state (``e = E - H s0``), and the
    innovations ``E``. ``s(i+1) = F s(i) + W(i) + K y(i)`` with ``F = Ad - K C`` (``W`` the angle's term over
    interval i, :class:`_Input`) is a linear filter of its input, so it runs as ``lfilter`` calls. ``H``: the
    basis where the caller has it (it depends on ``F`` alone)."""
    from scipy.signal import lfilter
    N = len(y)
    F = Ad - np.outer(K, [1.0, 0.0])
    w = np.zeros((N, 2))
    w[:-1] = W + np.outer(y[:-1], K)
    (f00, f01), (f10, f11) = F
    den = [1.0, -(f00 + f11), f00 * f11 - f01 * f10]
    S = np.column_stack([lfilter([0.0, 1.0, -f11], den, w[:, 0]) + lfilter([0.0, 0.0, f01], den, w[:, 1]),
                         lfilter([0.0, 0.0, f10], den, w[:, 0]) + lfilter([0.0, 1.0, -f00], den, w[:, 1])])
    E = y - S[:, 0]
    if H is None:
        H = _free_basis(F, N)
    return S, H, E


def _free_basis(F, N: int) -> np.ndarray:
    """The first row of ``F^i``, i = 0..N-1: ``e0' F^i = (F'^i e0)'``."""
    return _powers_seq(F.T, [1.0, 0.0], N)


@dataclass
class _Problem:
    t: np.ndarray
    alpha: np.ndarray
    y: np.ndarray
    dt: float
    free: tuple[str, ...]
    fixed: dict[str, float]
    skip: int = 5

    def __post_init__(self):
        self.inp = _Input(self.t, self.alpha)
        self._gain_cache: dict = {}
        self._discrete_cache: dict = {}

    def _gain_and_basis(self, Ad, Q, lr: float):
        """The predictor's gain and its free-response basis, kept for the next trial point: they depend on the
        loss, the position term and the noise ratio only, and the solver's finite differences in the ball gain,
        the offset and the delay leave those alone."""
        key = (Ad.tobytes(), Q.tobytes(), lr)
        got = self._gain_cache.get(key)
        if got is None:
            K, _ = _gain(Ad, Q, math.exp(lr))
            got = _keep(self._gain_cache, key, (K, _free_basis(Ad - np.outer(K, [1.0, 0.0]), len(self.y))))
        return got

    def values(self, z) -> dict[str, float]:
        v = dict(self.fixed)
        v.update(zip(self.free, z))
        return v

    def predictor(self, v):
        k, a0, c, tau, lr, p = (v[n] for n in _NAMES)
        key = (float(k), float(c), float(p))         # the solver's steps in the offset, delay, noise ratio keep it
        disc = self._discrete_cache.get(key)
        if disc is None:
            disc = _keep(self._discrete_cache, key, _discrete(k, c, p, self.dt))
        Ad, G0, G1, Q = disc
        K, H = self._gain_and_basis(Ad, Q, lr)
        W, u = self.inp.terms(k, c, p, a0, tau, self.dt, hold=(Ad, G0, G1))
        return Ad, W, K, u, H

    def innovations(self, v, return_state: bool = False):
        Ad, W, K, u, H = self.predictor(v)
        S, H, E = _run(Ad, W, K, self.y, H)
        sl = slice(self.skip, None)
        coef, *_ = np.linalg.lstsq(H[sl], E[sl], rcond=None)
        e = E - H @ coef
        if return_state:
            # the predicted states with the fitted start: the zero-start states plus the free response
            Sx = S + _powers_seq(Ad - np.outer(K, [1.0, 0.0]), coef, len(self.y))
            return e, Sx, (Ad, W, K, u)
        return e[sl]

    def residual(self, z):
        v = self.values(z)
        try:
            r = self.innovations(v)
        except IdentificationError:
            return np.full(len(self.y) - self.skip, 1e3 * (np.std(self.y) or 1.0))
        if not np.all(np.isfinite(r)):
            return np.full(len(self.y) - self.skip, 1e3 * (np.std(self.y) or 1.0))
        return r


def ball_predictions(states: np.ndarray, Ad, W, horizon: int) -> np.ndarray:
    """k-step-ahead predictions of x: ``out[i]`` is x at sample i predicted from the one-step state at
    ``i - horizon + 1`` (data up to ``i - horizon``) run ``horizon - 1`` steps on the measured angle;
    NaN for the first ``horizon - 1`` samples."""
    N = len(states)
    P = states.copy()
    for _ in range(horizon - 1):
        nxt = np.full_like(P, np.nan)
        nxt[1:] = P[:-1] @ Ad.T + W
        P = nxt
    return P[:, 0]


# --------------------------------------------------------------------------------------------
# the estimate
# --------------------------------------------------------------------------------------------
def _bounds(name: str, dt: float, max_delay: float, y_scale: float):
    return {"ball_gain_m_s2_per_rad": (-200.0, 200.0), "angle_offset_rad": (-0.5, 0.5),
            "damping_per_s": (-5.0, 50.0), "delay_s": (-min(max_delay, 2 * dt), max_delay),
            "log_noise_ratio": (-40.0, 40.0), "position_term_per_s2": (-200.0, 200.0)}[name]


def _start(t, alpha, y, dt):
    """A start for the solver: k and alpha0 from a least-squares fit of the smoothed acceleration."""
    from scipy.signal import savgol_filter
    w = max(5, int(round(0.25 / dt)) | 1)
    w = min(w, (len(y) // 2) * 2 - 1)
    if w < 5:
        return 5.0, 0.0
    acc = savgol_filter(y, w, 3, deriv=2, delta=dt)
    G = np.column_stack([alpha, np.ones_like(alpha)])
    coef, *_ = np.linalg.lstsq(G, acc, rcond=None)
    k = float(coef[0]) if abs(coef[0]) > 0.1 else 5.0
    a0 = float(np.clip(-coef[1] / k, -0.2, 0.2))
    return k, a0


def _best_ratio(prob: "_Problem", z0, il: int, dt: float, lo: float, hi: float) -> float:
    """The log noise ratio of a grid (decades around the value of one sample's worth of acceleration noise per
    unit of position noise, ``1/dt^3``) with the smallest cost at ``z0``."""
    best, arg = math.inf, float(z0[il])
    for dec in range(-4, 5):
        z = np.array(z0, float)
        z[il] = min(max(math.log(10.0 ** dec / dt ** 3), lo + 1e-9), hi - 1e-9)
        r = prob.residual(z)
        c = float(r @ r)
        if c < best:
            best, arg = c, z[il]
    return arg


def _fit(prob: _Problem, z0, lo, hi):
    with np.errstate(all="ignore"):
        try:
            sol = optimize.least_squares(prob.residual, z0, bounds=(lo, hi), x_scale="jac", max_nfev=300,
                                         xtol=1e-10, ftol=1e-12, gtol=1e-10)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise IdentificationError(f"ball: the prediction-error fit failed numerically ({exc})") from None
    r = sol.fun
    N, n = len(r), len(sol.x)
    s2 = float(r @ r) / max(1, N - n)
    J = sol.jac
    try:
        JtJ = J.T @ J
        cond = float(np.linalg.cond(JtJ))
        cov = s2 * np.linalg.inv(JtJ)
    except np.linalg.LinAlgError:
        cond, cov = math.inf, np.full((n, n), np.nan)
    return sol, s2, cov, cond


def identify_ball(t, x, alpha, *, g: float = 9.81, options: BallOptions = BallOptions(),
                  checks: bool = True) -> BallResult:
    """Identify the ball row from a log of the beam angle ``alpha`` (rad) and the ball position ``x`` (m).

    ``g``: gravity (m/s^2) for the rolling factor g / k. ``checks``: run :func:`~.checks.ball_warnings`
    (they refit thirds of the log; off for those refits themselves).

    Raises
    ------
    IdentificationError
        For data it cannot use (too few samples, a constant angle) or a numerical failure.
    """
    return _identify(t, x, alpha, g, options, checks)


def _identify(t, x, alpha, g: float, options: BallOptions, checks: bool, baseline: bool = True) -> BallResult:
    """:func:`identify_ball`; ``baseline`` False: without the no-angle predictor's fit (``baseline_fit_pct`` empty),
    for the checks' refits of parts of the log, which use their ball gain only."""
    t = np.asarray(t, float).ravel()
    x = np.asarray(x, float).ravel()
    alpha = np.asarray(alpha, float).ravel()
    if not (len(t) == len(x) == len(alpha)):
        raise IdentificationError(f"ball: columns of unequal length (t {len(t)}, x {len(x)}, angle {len(alpha)})")
    for name, v in (("t", t), ("x", x), ("beam angle", alpha)):
        bad = non_finite(v)
        if bad:
            raise IdentificationError(f"ball: column {name!r} has {bad[0]} NaN or infinite value(s), the first "
                                      f"at sample {bad[1]}")
    if len(t) < 40:
        raise IdentificationError(f"ball: too few samples: {len(t)}; the ball row needs at least 40 (20 to fit, "
                                  f"20 to validate)")
    d = np.diff(t)
    dt = float(np.median(d))
    if not dt > 0 or np.max(np.abs(d - dt)) > 1e-3 * dt:
        raise IdentificationError("ball: uneven sampling; put the log on a uniform grid first (ballbeam import-log)")
    if np.ptp(alpha) <= 0:
        raise IdentificationError("ball: the beam angle is constant: it carries no information about the ball")
    f = float(options.validate_fraction)
    if not 0.0 <= f < 0.9:
        raise IdentificationError(f"ball: --validate-fraction must lie in [0, 0.9), got {f}")
    n_val = int(round(f * len(t)))
    n_est = len(t) - n_val
    if n_est < 20 or (f > 0 and n_val < 20):
        raise IdentificationError(f"ball: {len(t)} samples leave {n_est} to fit and {n_val} to validate; "
                                  f"at least 20 each")
    te, xe, ae = t[:n_est], x[:n_est], alpha[:n_est]
    k0, a00 = _start(te, ae, xe, dt)
    sy = float(np.std(xe)) or 1.0
    fits = {}
    terms = {"off": (False,), "on": (True,), "auto": (False, True)}[options.position_term]
    for with_p in terms:
        free = ["ball_gain_m_s2_per_rad", "angle_offset_rad", "damping_per_s", "log_noise_ratio"]
        fixed = {"delay_s": 0.0, "position_term_per_s2": 0.0}
        if options.delay:
            free.insert(3, "delay_s")
            fixed.pop("delay_s")
        if with_p:
            free.append("position_term_per_s2")
            fixed.pop("position_term_per_s2")
        prob = _Problem(te, ae, xe, dt, tuple(free), fixed)
        start = {"ball_gain_m_s2_per_rad": k0, "angle_offset_rad": a00, "damping_per_s": 0.5, "delay_s": 0.0,
                 "log_noise_ratio": math.log(max(1e-6, 1.0 / dt ** 3)), "position_term_per_s2": 0.0}
        lo = np.array([_bounds(n, dt, options.max_delay_s, sy)[0] for n in free])
        hi = np.array([_bounds(n, dt, options.max_delay_s, sy)[1] for n in free])
        z0 = np.clip(np.array([start[n] for n in free]), lo + 1e-9, hi - 1e-9)
        # the noise ratio's start: the best of a grid by the cost alone (the criterion can be flat far from it)
        il = free.index("log_noise_ratio")
        z0[il] = _best_ratio(prob, z0, il, dt, lo[il], hi[il])
        best = _fit(prob, z0, lo, hi)
        fits[with_p] = (prob, *best)
    return _assemble(t, x, alpha, dt, n_est, n_val, fits, g, options, checks, baseline)


def _horizon_fits(states, Ad, W, x, n_est: int, n_val: int, skip: int, horizons) -> dict[str, float]:
    """The k-step-ahead prediction fit (%) for each horizon k, over the held-out part (from ``n_est``; the whole
    log after ``skip`` where nothing is held out), each prediction made from samples of that part only."""
    first = n_est if n_val else skip
    vs = np.arange(len(x))[first:]
    out = {}
    for h in horizons:
        ph = ball_predictions(states, Ad, W, h)
        idx = vs[vs - h + 1 >= first]
        out[str(h)] = fit_percent(x[idx], ph[idx]) if len(idx) > 2 else float("nan")
    return out


def _assemble(t, x, alpha, dt, n_est, n_val, fits, g, options, checks: bool = True, baseline: bool = True) -> BallResult:
    out = {}
    for with_p, (prob, sol, s2, cov, cond) in fits.items():
        v = prob.values(sol.x)
        full = _Problem(t, alpha, x, dt, prob.free, prob.fixed, prob.skip)
        e, states, (Ad, W, _, _) = full.innovations(v, return_state=True)
        pred = _horizon_fits(states, Ad, W, x, n_est, n_val, prob.skip, options.horizons)
        out[with_p] = dict(prob=prob, sol=sol, s2=s2, cov=cov, cond=cond, v=v, e=e, pred=pred)
    # the position term only where it predicts the held-out part better (10 steps, by a point or more)
    choice = False
    if True in out and False in out:
        p10, q10 = out[True]["pred"].get("10", math.nan), out[False]["pred"].get("10", math.nan)
        choice = bool(math.isfinite(p10) and (not math.isfinite(q10) or p10 > q10 + 1.0))
    elif True in out:
        choice = True
    sel = out[choice]
    prob, v, cov = sel["prob"], sel["v"], sel["cov"]
    se = {n: float(math.sqrt(max(cov[i, i], 0.0))) if np.isfinite(cov[i, i]) else float("nan")
          for i, n in enumerate(prob.free)}
    params = {n: float(v[n]) for n in _NAMES}
    k = params["ball_gain_m_s2_per_rad"]
    se_k = se.get("ball_gain_m_s2_per_rad", float("nan"))
    params["rolling_factor"] = g / k if k != 0 else float("inf")
    se["rolling_factor"] = g / (k * k) * se_k if k != 0 else float("nan")
    params["noise_ratio_per_s3"] = math.exp(params.pop("log_noise_ratio"))
    se.pop("log_noise_ratio", None)
    # the baseline: the same predictor with no beam angle (k = 0), its loss, noise ratio and start fitted
    base = _baseline(t, x, alpha, dt, n_est, n_val, prob.skip, options) if baseline else {}
    e_est = sel["e"][prob.skip:n_est]
    ac = _autocorr(e_est, 10)
    details = {
        "model": "x'' = k sin(alpha(t - tau) - alpha0) - c x' - p x; innovations-form prediction error with a "
                 "steady-state Kalman predictor (white acceleration and position noise), a first-order hold of alpha",
        "free": list(prob.free), "position_term_used": choice,
        "fits_by_position_term": {("with" if wp else "without"): {"prediction_fit_pct": o["pred"],
                                                                  "cost": float(o["sol"].cost)}
                                  for wp, o in out.items()},
        "innovation_std_m": float(np.std(e_est)), "innovation_autocorrelation_lag1_10": [float(a) for a in ac],
        "condition_number": sel["cond"], "nfev": int(sel["sol"].nfev), "solver_status": int(sel["sol"].status),
        "correlation": _correlation(cov, prob.free),
    }
    res = BallResult(params, se, sel["pred"], base, n_est, n_val, dt, details)
    if checks:
        def refit(ts, xs, alphas, opts):
            return _identify(ts, xs, alphas, g, opts, checks=False, baseline=False)
        res.warnings.extend(ball_warnings(res, t, x, alpha, g, options, refit))
    return res


def _baseline(t, x, alpha, dt, n_est, n_val, skip, options) -> dict[str, float]:
    free = ("damping_per_s", "log_noise_ratio")
    fixed = {"ball_gain_m_s2_per_rad": 0.0, "angle_offset_rad": 0.0, "delay_s": 0.0, "position_term_per_s2": 0.0}
    prob = _Problem(t[:n_est], alpha[:n_est], x[:n_est], dt, free, fixed, skip)
    lo, hi = np.array([-5.0, -40.0]), np.array([50.0, 40.0])
    z0 = np.array([0.5, 0.0])
    z0[1] = _best_ratio(prob, z0, 1, dt, lo[1], hi[1])
    best = _fit(prob, z0, lo, hi)[0]
    v = prob.values(best.x)
    full = _Problem(t, alpha, x, dt, free, fixed, skip)
    _, states, (Ad, W, _, _) = full.innovations(v, return_state=True)
    return _horizon_fits(states, Ad, W, x, n_est, n_val, skip, options.horizons)


def _autocorr(e: np.ndarray, lags: int) -> list[float]:
    e = e - e.mean()
    d = float(e @ e)
    if d == 0:
        return [0.0] * lags
    return [float(e[:-L] @ e[L:] / d) for L in range(1, lags + 1)]


def _correlation(cov, names) -> dict[str, float]:
    out = {}
    sd = np.sqrt(np.abs(np.diag(cov)))
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            if sd[i] > 0 and sd[j] > 0:
                out[f"{names[i]}|{names[j]}"] = float(cov[i, j] / (sd[i] * sd[j]))
    return out
