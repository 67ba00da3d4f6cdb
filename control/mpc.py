"""Linear MPC on the discretised, physically signed model, solved as a sparse QP by OSQP.

Model and cost
--------------
The physical 4-state model (:data:`~ballbeam.control.linear.PHYSICAL`) is discretised by
exact zero-order hold at the MPC period ``Ts = 1 / rate_Hz``. In deviation coordinates
about the reference's equilibrium (``x = r`` at rest on the level beam, held by
``u_ss = -A[3,0] r / B[3]``, less the estimated input disturbance ``dhat_V``) the state is
``d = [x - r, x', theta, theta']`` and the input ``du = u - u_ss + dhat_V``. Each solve minimises

    sum_{k<N} d_k' Q d_k + du_k' R du_k + d_N' P d_N + rho2 |s|^2 + rho1 sum(s)

over the sparse variables ``[d_0..d_N, du_0..du_{N-1}, s_theta, s_x]`` subject to
``d_0 = dhat``, ``d_{k+1} = Ad d_k + Bd du_k`` (equalities), the hard input limit
``|u_k| <= U`` with ``U`` the board's command limit x the amplifier gain (read from the
spec), and the soft beam-angle and travel limits ``|theta_k| <= theta_max + s_theta``,
``|x_k| <= x_max + s_x`` (``s >= 0``; one slack per limit over the horizon, an exact
penalty through ``rho1``). ``P`` is the discrete Riccati solution for ``(Q, R)``, so where
no constraint binds the first move is the discrete LQR's ``-K d`` (the tests check it
against python-control's ``dlqr``). Offset-free tracking comes from the disturbance
estimate of :class:`~ballbeam.control.nonlinear_design.RateObserver` (the reduced-order
observer with a constant input disturbance): any constant input disturbance (the dead
zone's residue, a torque-constant error) is estimated and cancelled, and the limits apply
to the total voltage ``u_ss - dhat + du``. (An integral state would do the same but, with
the error integrating during the whole step, overshoot by 20-50 % at these weights.)

Timing
------
The loop runs at its own rate (1 kHz on the rig). Every ``hold = round(1 / (rate_Hz dt_s))``
samples, and at once when the reference changes, the controller takes the state and asks for
a solve; the solve's first move is applied **from the next sample** and held for ``hold``
samples (the zero-order hold the prediction model assumes); between solves the observer still
runs every sample. So that the move fits the sample it is applied at, the QP starts from the
model's prediction of the state one loop period ahead under the move held now,
``d_1 = Ad1 d + Bd1 (u_now - u_ss)`` (``Ad1, Bd1``: the model at ``dt_s``), not from the state
measured now. The solve itself runs in :meth:`MPC.between_samples`, which the rig's loop calls
in its idle time after the sample's output is written (:mod:`ballbeam.hardware.loop`), so a
sample's computation holds no QP solve; where nobody calls it (``simulate``, the Gymnasium
environments, tests) :meth:`MPC.step` solves at the next sample before anything else, with
the same numbers, so the twin and the rig run the same controller to the bit. OSQP
warm-starts each solve from the previous solution, with a fixed step size ``rho``
(``adaptive_rho`` off: its re-factorisations made single solves 20x slower than the median
one). A solve that fails (a non-finite or infeasible answer) falls back to the terminal LQR
law, limited, and is counted.

OSQP is an optional dependency: ``pip install 'ballbeam[mpc]'``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ballbeam.models.spec import RigSpec

from . import design as dz
from .linear import PHYSICAL, matrices
from .nonlinear_design import RateObserver, check_finite, compensate, motor_limit_V

__all__ = ["MPCDesign", "MPCProblem", "MPC", "import_osqp"]


def import_osqp():
    """The osqp module, or ImportError with a one-line hint."""
    try:
        import osqp
    except ImportError:
        raise ImportError("the mpc controller needs OSQP: pip install 'ballbeam[mpc]' (or pip install osqp)") from None
    return osqp


#: the longest horizon: the QP has 5 N + 6 variables and 7 N + 4 rows, and OSQP's time per solve
#: grows with N; the default 15 (0.3 s ahead at 50 Hz) solves in well under a millisecond, 1000
#: (20 s ahead, longer than the ball's whole settling) is the most any look-ahead of this rig can use
MAX_HORIZON = 1000
HORIZON_WHY = "N MPC periods of look-ahead; 1000 at 50 Hz is 20 s, past any settling of the ball"
#: OSQP's iteration cap is a C integer; beyond 1e5 iterations a solve takes longer than any MPC period
MAX_ITER = 100_000
MAX_ITER_WHY = "OSQP's cap per solve; 1e5 iterations take longer than any MPC period"
#: the fastest MPC: the control loop's own top rate (tools/_validate.MAX_RATE_HZ)
MAX_RATE_HZ = 1e5
#: weights beyond this are a typo (the presets' are below 100)
MAX_WEIGHT = 1e6


def _real(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0


@dataclass(frozen=True)
class MPCDesign:
    """An MPC design (``ballbeam design --structure mpc``).

    Attributes
    ----------
    rate_Hz : float
        MPC rate; the loop holds each move for ``1 / rate_Hz``.
    horizon : int
        Prediction horizon N (steps of the MPC period).
    Q : 4 floats
        Stage weights on ``[x - r, x', theta, theta']`` (diagonal).
    R : float
        Stage weight on the input (V^-2).
    theta_limit_rad, travel_limit_m : float or None
        The soft limits; None: the spec's beam-angle limit and ball travel.
    slack_quadratic, slack_linear : float
        The slacks' penalties (``rho2``, ``rho1``).
    eps : float
        OSQP's absolute and relative tolerance.
    max_iter : int
        OSQP's iteration cap (the answer at the cap is used when finite).
    time_limit_s : float or None
        OSQP's time limit per solve: a real-time bound on the computation (the answer at the
        limit is used when finite, limited like any other); None (default): no limit, so that a
        simulation does not depend on the machine's speed or load and stays bit-reproducible.
    """

    rate_Hz: float = 50.0
    horizon: int = 15
    Q: tuple = (10.0, 1.0, 10.0, 1.0)
    R: float = 0.05
    theta_limit_rad: float | None = None
    travel_limit_m: float | None = None
    slack_quadratic: float = 1e4
    slack_linear: float = 1e3
    eps: float = 1e-4
    max_iter: int = 200
    time_limit_s: float | None = None

    structure = "mpc"

    def __post_init__(self):
        if not (_real(self.rate_Hz) and 0 < self.rate_Hz <= MAX_RATE_HZ):
            raise ValueError(f"rate_Hz must lie in (0, {MAX_RATE_HZ:g}] Hz, got {self.rate_Hz!r} (the MPC runs inside "
                             f"the control loop, at most at its rate)")
        if not (isinstance(self.horizon, int) and not isinstance(self.horizon, bool) and 1 <= self.horizon <= MAX_HORIZON):
            raise ValueError(f"horizon must be a whole number of 1 to {MAX_HORIZON}, got {self.horizon!r} "
                             f"({HORIZON_WHY})")
        if not (isinstance(self.max_iter, int) and not isinstance(self.max_iter, bool)
                and 1 <= self.max_iter <= MAX_ITER):
            raise ValueError(f"max_iter must be a whole number of 1 to {MAX_ITER}, got {self.max_iter!r} ({MAX_ITER_WHY})")
        for name, lo, hi in (("eps", 1e-12, 1.0), ("slack_quadratic", 0.0, 1e12), ("slack_linear", 0.0, 1e12)):
            v = getattr(self, name)
            if not (_real(v) and lo <= v <= hi):
                raise ValueError(f"{name} must lie in [{lo:g}, {hi:g}], got {v!r}")
        if any(not (_real(q) and q <= MAX_WEIGHT) for q in self.Q) or not (_real(self.R) and self.R <= MAX_WEIGHT):
            raise ValueError(f"Q and R: weights at most {MAX_WEIGHT:g} (the presets' are below 100; beyond that the "
                             f"QP is ill-conditioned), got Q {self.Q!r}, R {self.R!r}")
        if self.time_limit_s is not None and not (_real(self.time_limit_s) and self.time_limit_s <= 1.0):
            raise ValueError(f"time_limit_s must be at most 1 s (a solve per MPC period), got {self.time_limit_s!r}")
        if len(self.Q) != 4 or any(not (q >= 0 and math.isfinite(q)) for q in self.Q):
            raise ValueError(f"Q needs 4 nonnegative weights [x, x_dot, theta, theta_dot], got {self.Q!r}")
        if not (self.R > 0 and math.isfinite(self.R)):
            raise ValueError(f"R must be positive, got {self.R!r}")
        for name in ("theta_limit_rad", "travel_limit_m"):
            v = getattr(self, name)
            if v is not None and not (v > 0 and math.isfinite(v)):
                raise ValueError(f"{name} must be positive, got {v!r}")
        if not (self.slack_quadratic > 0 and self.slack_linear >= 0):
            raise ValueError("slack penalties: slack_quadratic > 0 and slack_linear >= 0")
        if not (self.eps > 0 and self.max_iter >= 1):
            raise ValueError("eps must be positive and max_iter at least 1")
        if self.time_limit_s is not None and not (self.time_limit_s > 0 and math.isfinite(self.time_limit_s)):
            raise ValueError(f"time_limit_s must be positive or None, got {self.time_limit_s!r}")

    def build(self, spec: RigSpec, dt_s: float, voltage_limit_V: float, *,
              deadzone: Callable[[float], float] | None = None, anti_windup: bool = True) -> "MPC":
        return MPC(MPCProblem(self, spec, dt_s, voltage_limit_V), deadzone=deadzone, anti_windup=anti_windup)


class MPCProblem:
    """The QP of an :class:`MPCDesign` on a spec: matrices, limits, the OSQP workspace.

    Attributes
    ----------
    Ad, Bd : the model discretised at ``Ts``
    K, P : discrete LQR gain and Riccati solution of ``(Ad, Bd, Q, R)`` (python-control ``dlqr``)
    u_limit_V, theta_max_rad, x_max_m : the limits
    hold : samples of the loop per MPC period
    """

    def __init__(self, d: MPCDesign, spec: RigSpec, dt_s: float, voltage_limit_V: float, *,
                 osqp_settings: dict | None = None):
        import control as ct
        from scipy import sparse

        osqp = import_osqp()
        if not (dt_s > 0 and math.isfinite(dt_s)):
            raise ValueError(f"dt_s must be positive, got {dt_s!r}")
        self.design = d
        self.spec = spec
        self.dt_s = float(dt_s)
        self.hold = max(1, int(round(1.0 / (d.rate_Hz * dt_s))))
        self.Ts = self.hold * self.dt_s
        self.u_limit_V = motor_limit_V(spec, voltage_limit_V)
        self.theta_max_rad = d.theta_limit_rad if d.theta_limit_rad is not None else spec.limits.beam_angle_rad
        self.x_max_m = d.travel_limit_m if d.travel_limit_m is not None else spec.limits.ball_travel_m
        A, B, _, _ = matrices(spec, PHYSICAL)
        self.a30, self.b3 = float(A[3, 0]), float(B[3, 0])
        self.Ad, self.Bd = dz.discretize(A, B, self.Ts)
        self.Ad1, self.Bd1 = dz.discretize(A, B, self.dt_s)   # one loop period: the solve's look-ahead
        Q = np.diag(np.asarray(d.Q, dtype=float))
        R = np.array([[float(d.R)]])
        K, P, _ = ct.dlqr(self.Ad, self.Bd, Q, R)
        self.K, self.P = np.asarray(K, dtype=float), np.asarray(P, dtype=float)

        N, nx = d.horizon, 4
        self.N, self.nx = N, nx
        nd = (N + 1) * nx
        self.iu = nd                       # first input
        self.isl = nd + N                  # the two slacks
        nz = nd + N + 2
        # cost (OSQP: 1/2 z' H z + q' z)
        H = sparse.block_diag([sparse.kron(sparse.eye(N), 2 * Q), 2 * self.P, sparse.kron(sparse.eye(N), 2 * R),
                               2 * d.slack_quadratic * sparse.eye(2)], format="csc")
        q = np.zeros(nz)
        q[self.isl:] = d.slack_linear
        # equalities: d_0 = dhat; d_{k+1} - Ad d_k - Bd du_k = 0
        Ax = sparse.kron(sparse.eye(N + 1), -sparse.eye(nx)) + sparse.kron(sparse.eye(N + 1, k=-1), self.Ad)
        Bu = sparse.kron(sparse.vstack([sparse.csc_matrix((1, N)), sparse.eye(N)]), self.Bd)
        Aeq = sparse.hstack([Ax, Bu, sparse.csc_matrix((nd, 2))])
        # input bounds
        Ain = sparse.hstack([sparse.csc_matrix((N, nd)), sparse.eye(N), sparse.csc_matrix((N, 2))])
        # soft limits on theta (state 2) and x - r (state 0) at k = 1..N: upper rows (row - s <= b), lower (row + s >= -b)
        def pick(i):
            sel = sparse.lil_matrix((N, nd))
            for k in range(N):
                sel[k, (k + 1) * nx + i] = 1.0
            return sel.tocsc()
        rows = []
        for i, j in ((2, 0), (0, 1)):
            col = sparse.lil_matrix((N, 2))
            col[:, j] = -1.0
            rows.append(sparse.hstack([pick(i), sparse.csc_matrix((N, N)), col]))
            col = sparse.lil_matrix((N, 2))
            col[:, j] = 1.0
            rows.append(sparse.hstack([pick(i), sparse.csc_matrix((N, N)), col]))
        Asl = sparse.hstack([sparse.csc_matrix((2, nd + N)), sparse.eye(2)])
        Acon = sparse.vstack([Aeq, Ain, *rows, Asl], format="csc")
        m = Acon.shape[0]
        inf = np.inf
        self.l = np.zeros(m)
        self.u = np.zeros(m)
        o = nd
        self.s_in = slice(o, o + N)
        o += N
        self.s_th_up, self.s_th_lo = slice(o, o + N), slice(o + N, o + 2 * N)
        o += 2 * N
        self.s_x_up, self.s_x_lo = slice(o, o + N), slice(o + N, o + 2 * N)
        o += 2 * N
        self.l[self.s_th_up], self.u[self.s_th_up] = -inf, self.theta_max_rad
        self.l[self.s_th_lo], self.u[self.s_th_lo] = -self.theta_max_rad, inf
        self.l[o:], self.u[o:] = 0.0, inf
        self.l[self.s_x_up] = -inf
        self.u[self.s_x_lo] = inf
        settings = dict(eps_abs=d.eps, eps_rel=d.eps, max_iter=d.max_iter, warm_starting=True, polishing=False,
                        verbose=False, check_termination=5, time_limit=d.time_limit_s or 1e10,
                        adaptive_rho=False)
        settings.update(osqp_settings or {})
        self.prob = osqp.OSQP()
        self.prob.setup(H, q, Acon, self.l, self.u, **settings)
        self.nz, self.m = nz, m
        self._ok = {osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE,
                    osqp.SolverStatus.OSQP_MAX_ITER_REACHED, osqp.SolverStatus.OSQP_TIME_LIMIT_REACHED}
        self.Acon = Acon

    def u_ss(self, reference_m: float, disturbance_V: float = 0.0) -> float:
        """Voltage holding the ball at rest at the reference on the level beam, less the disturbance."""
        return -self.a30 * reference_m / self.b3 - disturbance_V

    def solve(self, dhat, reference_m: float, disturbance_V: float = 0.0) -> tuple[float, bool, np.ndarray | None]:
        """(first move u in V, solved, the whole solution or None) for the deviation state ``dhat``."""
        nx = self.nx
        l, u = self.l, self.u
        l[:nx] = -np.asarray(dhat, dtype=float)   # rows of d_0: -d_0 = -dhat
        u[:nx] = l[:nx]
        uss = self.u_ss(reference_m, disturbance_V)
        lim = self.u_limit_V
        l[self.s_in] = -lim - uss
        u[self.s_in] = lim - uss
        xm = self.x_max_m
        u[self.s_x_up] = xm - reference_m
        l[self.s_x_lo] = -xm - reference_m
        self.prob.update(l=l, u=u)
        res = self.prob.solve(raise_error=False)
        z = res.x
        if res.info.status_val not in self._ok or z is None or not np.isfinite(z[self.iu]):
            return float("nan"), False, None
        return float(z[self.iu]) + uss, True, z

    def predict(self, dhat, u_V: float, reference_m: float, disturbance_V: float = 0.0) -> np.ndarray:
        """The deviation state one loop period after ``dhat`` with the voltage ``u_V`` held (the model)."""
        du = u_V - self.u_ss(reference_m, disturbance_V)
        return self.Ad1 @ np.asarray(dhat, dtype=float) + self.Bd1[:, 0] * du

    def lqr_move(self, dhat, reference_m: float, disturbance_V: float = 0.0) -> float:
        """The terminal LQR's move ``u_ss - K dhat`` (the fallback), unlimited."""
        return self.u_ss(reference_m, disturbance_V) - float(self.K[0] @ np.asarray(dhat, dtype=float))


class MPC:
    """The runtime MPC controller (``reset``, ``step(x, theta, r) -> V``, ``estimate``).

    Parameters
    ----------
    problem : MPCProblem
    deadzone : callable, optional
    anti_windup : bool
        Accepted for the common interface; the MPC has no integral to wind up (the disturbance
        estimate is driven by the limited voltage the controller put out).
    """

    def __init__(self, problem: MPCProblem, *, deadzone: Callable[[float], float] | None = None,
                 anti_windup: bool = True):
        self.problem = problem
        self.dt_s = problem.dt_s
        self.voltage_limit_V = problem.u_limit_V
        self.deadzone = deadzone
        self.anti_windup = bool(anti_windup)
        self.observer = RateObserver(problem.spec, problem.dt_s)
        self.reset()

    def reset(self) -> None:
        self.observer.reset()
        self._k = 0
        self._ref: float | None = None
        self._pending: tuple | None = None   # (predicted state, reference, disturbance) of the next solve
        self.u_lin = 0.0
        self.solves = 0
        self.fallbacks = 0
        self.slack_theta = 0.0
        self.slack_x = 0.0
        self.problem.prob.warm_start(x=np.zeros(self.problem.nz), y=np.zeros(self.problem.m))

    def between_samples(self) -> None:
        """Solve the QP asked for at the last sample, if any (the loop's idle time; module docstring)."""
        if self._pending is not None:
            self._solve()

    def _solve(self) -> None:
        pb = self.problem
        d1, r, dist = self._pending
        self._pending = None
        try:
            u, ok, z = pb.solve(d1, r, dist)
        except Exception as exc:  # noqa: BLE001 - OSQP's own errors, whatever their type: one line
            from .runtime import ControllerError
            raise ControllerError(f"the MPC's QP solver failed at solve {self.solves + 1} "
                                  f"({type(exc).__name__}: {' '.join(str(exc).split())[:200]})") from None
        self.solves += 1
        if not ok:
            self.fallbacks += 1
            u = pb.lqr_move(d1, r, dist)
        else:
            self.slack_theta, self.slack_x = float(z[pb.isl]), float(z[pb.isl + 1])
        lim = pb.u_limit_V
        self.u_lin = lim if u > lim else (-lim if u < -lim else u)

    def step(self, x_m: float, theta_rad: float, reference_m: float) -> float:
        check_finite(x_m, theta_rad, reference_m)
        if self._pending is not None:    # nobody called between_samples: solve now, the same numbers
            self._solve()
        pb = self.problem
        xd, thd, dist = self.observer.rates(x_m, theta_rad)
        u = self.u_lin                   # held over this sample
        if self._k % pb.hold == 0 or reference_m != self._ref:
            self._k = 0
            self._ref = reference_m
            self._pending = (pb.predict((x_m - reference_m, xd, theta_rad, thd), u, reference_m, dist),
                             reference_m, dist)
        self._k += 1
        self.observer.update(x_m, theta_rad, u)
        return compensate(u, pb.u_limit_V, self.deadzone)

    estimate_names = ("x_dot", "theta_dot", "disturbance_V", "slack_theta", "slack_x")

    def estimate_values(self) -> tuple[float, ...]:
        o = self.observer
        return o.x_dot, o.theta_dot, o.disturbance_V, self.slack_theta, self.slack_x

    def estimate(self) -> dict[str, float]:
        return dict(zip(self.estimate_names, self.estimate_values()))

    def describe(self) -> dict:
        pb = self.problem
        return {"mpc_rate_Hz": 1.0 / pb.Ts, "hold_samples": pb.hold, "applied_after_samples": 1, "horizon": pb.N,
                "u_limit_V": pb.u_limit_V, "theta_limit_rad": pb.theta_max_rad, "travel_limit_m": pb.x_max_m,
                "K_lqr": pb.K.ravel().tolist(), "qp_variables": pb.nz, "qp_constraints": pb.m}

