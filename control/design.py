"""Controller and observer design on plain arrays (Ch. 4.2-4.3), built on python-control.

Every function takes numpy arrays and returns numpy arrays; the sign convention is
``u = -K x`` throughout (the thesis mixes ``u = k x`` and ``u = -k x``; rig-facts).

Integral action appends the state ``x_I' = C_t x - r`` (the integral of the tracking
error), so ``u = -K x - k_I x_I`` (eq. 4.17-4.18).

The reduced-order (Gopinath) observer of Sec. 4.2.3 splits the state into the measured
part ``x_a`` (the first ``n_meas`` states, with ``C = [I 0]``) and the estimated part
``x_b``; the observer's error dynamics are ``A_bb - L A_ab``.
"""

from __future__ import annotations

import control as ct
import numpy as np

__all__ = [
    "acker", "place", "lqr", "integral_augment", "observer_place", "observer_lqe",
    "partition", "reduced_observer_place", "reduced_observer_lqe", "discretize",
    "closed_loop_poles", "full_observer_matrices", "reduced_observer_matrices", "check_poles", "MAX_POLE_RAD_S",
    "POLE_WHY",
]

#: the fastest pole (controller or observer) a design may ask for: the 1 kHz loop realises poles up to
#: about pi/dt = 3.1e3 rad/s and the presets' fastest is 240 rad/s; beyond 1e6 rad/s a pole is a typo,
#: and its gains (the pole's power, up to the 5th) overflow the estimates to NaN
MAX_POLE_RAD_S = 1e6
POLE_WHY = "the 1 kHz loop realises poles up to ~3e3 rad/s; the presets' fastest is 240"


def check_poles(poles, what: str) -> np.ndarray:
    """``poles`` as a complex array, each finite with magnitude at most :data:`MAX_POLE_RAD_S`;
    ValueError (one line) otherwise."""
    arr = np.asarray(poles, dtype=complex).ravel()
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what}: poles must be finite, got {_show(arr)}")
    big = np.abs(arr) > MAX_POLE_RAD_S
    if np.any(big):
        raise ValueError(f"{what}: pole {_show(arr[big][:1])} is beyond {MAX_POLE_RAD_S:g} rad/s ({POLE_WHY})")
    return arr


def _show(arr) -> str:
    return ", ".join(f"{complex(v).real:g}" if complex(v).imag == 0 else f"{complex(v):g}" for v in arr[:6])


def _a(M) -> np.ndarray:
    return np.atleast_2d(np.asarray(M, dtype=float))


def acker(A, B, poles) -> np.ndarray:
    """State feedback gain by Ackermann's formula (SISO), eq. 4.21.

    Returns
    -------
    K : (1, n) ndarray with eig(A - B K) = poles.
    """
    return np.asarray(ct.acker(_a(A), _a(B), check_poles(poles, "acker")), dtype=float).reshape(1, -1)


def place(A, B, poles) -> np.ndarray:
    """State feedback gain by robust pole placement (python-control ``place``)."""
    return np.asarray(ct.place(_a(A), _a(B), check_poles(poles, "place")), dtype=float)


def lqr(A, B, Q, R) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Continuous LQR: K = R^-1 B' P with A'P + PA - PBR^-1B'P + Q = 0 (eq. 4.26-4.27).

    Returns
    -------
    K : (m, n) ndarray
    P : (n, n) ndarray, the Riccati solution
    E : (n,) ndarray, the closed-loop eigenvalues
    """
    K, P, E = ct.lqr(_a(A), _a(B), _a(Q), _a(R))
    return np.asarray(K, dtype=float), np.asarray(P, dtype=float), np.asarray(E)


def integral_augment(A, B, Ct) -> tuple[np.ndarray, np.ndarray]:
    """The plant augmented with the integral of ``Ct x - r`` (eq. 4.17).

    Parameters
    ----------
    A : (n, n), B : (n, m), Ct : (p, n) the tracked outputs.

    Returns
    -------
    Aa : (n+p, n+p), Ba : (n+p, m)
    """
    A, B, Ct = _a(A), _a(B), _a(Ct)
    n, p = A.shape[0], Ct.shape[0]
    Aa = np.block([[A, np.zeros((n, p))], [Ct, np.zeros((p, p))]])
    Ba = np.vstack([B, np.zeros((p, B.shape[1]))])
    return Aa, Ba


def observer_place(A, C, poles) -> np.ndarray:
    """Full-order observer gain L with eig(A - L C) = poles (``place`` on the dual)."""
    return place(_a(A).T, _a(C).T, poles).T


def observer_lqe(A, G, C, Qn, Rn) -> np.ndarray:
    """Kalman (LQG) observer gain L = P C' Rn^-1 (eq. 4.30-4.31).

    Parameters
    ----------
    A : (n, n), G : (n, q) process noise input, C : (p, n),
    Qn : (q, q) or scalar process noise intensity, Rn : (p, p) measurement noise.
    """
    G = _a(G)
    Qn = np.eye(G.shape[1]) * float(Qn) if np.ndim(Qn) == 0 else _a(Qn)
    L, _, _ = ct.lqe(_a(A), G, _a(C), Qn, _a(Rn))
    return np.asarray(L, dtype=float)


def partition(A, B, n_meas: int):
    """Split A and B for a reduced-order observer whose first ``n_meas`` states are measured.

    Returns
    -------
    Aaa, Aab, Aba, Abb, Ba, Bb : ndarrays
    """
    A, B = _a(A), _a(B)
    k = n_meas
    return A[:k, :k], A[:k, k:], A[k:, :k], A[k:, k:], B[:k], B[k:]


def reduced_observer_place(A, B, poles, n_meas: int) -> np.ndarray:
    """Reduced-order observer gain L with eig(A_bb - L A_ab) = poles."""
    _, Aab, _, Abb, _, _ = partition(A, B, n_meas)
    return observer_place(Abb, Aab, poles)


def reduced_observer_lqe(A, B, G, Qn, Rn, n_meas: int) -> np.ndarray:
    """Reduced-order Kalman gain: the x_b subsystem observed through ``A_ab x_b``.

    ``G`` is the process-noise input of the x_b equations (for the thesis' Sec. 4.6 design
    ``G = A_ba``); ``Rn`` the noise on the derived measurement ``x_a' - A_aa x_a - B_a u``.
    """
    _, Aab, _, Abb, _, _ = partition(A, B, n_meas)
    return observer_lqe(Abb, G, Aab, Qn, Rn)


def discretize(A, B, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation (python-control ``c2d``, method 'zoh')."""
    A, B = _a(A), _a(B)
    sysd = ct.c2d(ct.ss(A, B, np.eye(A.shape[0]), np.zeros((A.shape[0], B.shape[1]))), dt_s, method="zoh")
    return np.asarray(sysd.A), np.asarray(sysd.B)


def closed_loop_poles(A, B, K) -> np.ndarray:
    """eig(A - B K), sorted by real part then imaginary part."""
    e = np.linalg.eigvals(_a(A) - _a(B) @ _a(K))
    return e[np.lexsort((e.imag, e.real))]


def full_observer_matrices(A, B, C, L) -> tuple[np.ndarray, np.ndarray]:
    """The full-order observer as one LTI system (eq. 4.8).

    ``xhat' = F xhat + G [y; u]`` with ``F = A - L C`` and ``G = [L, B]``.
    """
    A, B, C, L = _a(A), _a(B), _a(C), _a(L)
    return A - L @ C, np.hstack([L, B])


def reduced_observer_matrices(A, B, L, n_meas: int) -> tuple[np.ndarray, np.ndarray]:
    """The reduced-order observer as one LTI system in the pseudo-state ``z = xhat_b - L y``.

    ``z' = F z + G [y; u]`` with ``F = A_bb - L A_ab``, ``G = [F L + A_ba - L A_aa, B_b - L B_a]``
    (eq. 4.15-4.16 without the feedback folded in); ``xhat_b = z + L y``.
    """
    Aaa, Aab, Aba, Abb, Ba, Bb = partition(A, B, n_meas)
    L = _a(L)
    F = Abb - L @ Aab
    G = np.hstack([F @ L + Aba - L @ Aaa, Bb - L @ Ba])
    return F, G
