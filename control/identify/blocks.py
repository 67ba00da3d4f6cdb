"""The decoupled block fits: each block's discretised transfer functions and its prediction-error problem."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import numpy as np
from scipy import optimize, signal

from .data import IdentificationError, SPEC_GREY_PARAMETERS

__all__ = []


# --------------------------------------------------------------------------------------
# models
# --------------------------------------------------------------------------------------
def _spec_constants(spec) -> dict[str, float]:
    m = spec.motor
    return {"g": spec.environment.gravity_m_s2, "M": spec.ball.mass_kg, "Ke": m.back_emf_V_s_per_rad,
            "K": m.torque_constant_N_m_per_A, "R": m.resistance_ohm, "J_motor": m.inertia_kg_m2,
            "Rb": spec.ball.radius_m}


def _nominal_grey(spec) -> dict[str, float]:
    """The grey box's starting point: the spec's values, and c = 0 (the thesis' structure)."""
    m = spec.motor
    return {"rolling_factor": spec.rolling_factor, "J_bm_kg_m2": spec.inertia_total_kg_m2,
            "damping_N_m_s_per_rad": m.damping_N_m_s_per_rad,
            "K_over_R_N_m_per_V": m.torque_constant_N_m_per_A / m.resistance_ohm,
            "coupling_length_m": 0.0}


def grey_entries(params: Mapping[str, float], spec) -> dict[str, float]:
    """The physical model's entries from grey-box parameters (closed form).

    ``x'' = (g theta - c theta'') / rf`` with ``theta''`` of the beam row, so the ball row is
    ``A[1,2] = g/rf`` and ``A[1,j] = -c A[3,j]/rf`` (j = 0, 3), ``B[1] = -c B[3]/rf``;
    ``c = 0`` (the default when absent) is the thesis' 4-state model.
    """
    k = _spec_constants(spec)
    rf, J, b, kr = (params[q] for q in SPEC_GREY_PARAMETERS)
    c = float(params.get("coupling_length_m", 0.0))
    a30, a33, b3 = k["M"] * k["g"] / J, -(kr * k["Ke"] + b) / J, kr / J
    return {"A[1,2]": k["g"] / rf, "A[3,0]": a30, "A[3,3]": a33, "B[3]": b3,
            "A[1,0]": -c * a30 / rf, "A[1,3]": -c * a33 / rf, "B[1]": -c * b3 / rf}


def _set_entries(A: np.ndarray, B: np.ndarray, entries: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """Write entries named like ``"A[3,0]"`` or ``"B[3]"`` into A and B (in place); return them."""
    for k, v in entries.items():
        i, j = _parse_entry(k)
        if j is None:
            B[i] = v
        else:
            A[i, j] = v
    return A, B


def _physical_AB(entries: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray]:
    A = np.zeros((4, 4))
    A[0, 1] = 1.0
    A[2, 3] = 1.0
    return _set_entries(A, np.zeros(4), entries)


def _parse_entry(name: str) -> tuple[int, int | None]:
    m, idx = name[0], name[2:-1]
    if m == "A":
        i, j = (int(s) for s in idx.split(","))
        return i, j
    return int(idx), None


def _expm_small(M: np.ndarray) -> np.ndarray:
    """Matrix exponential of a small matrix: Taylor series with scaling and squaring.

    Far cheaper than scipy.linalg.expm for the 4 x 4 matrices evaluated thousands of times
    in the prediction-error loops; accurate to rounding (terms to 18th order at norm <= 0.5).
    """
    nrm = float(np.abs(M).sum(axis=1).max())
    sq = max(0, int(math.ceil(math.log2(nrm / 0.5)))) if nrm > 0.5 else 0
    X = M / (2.0 ** sq)
    eye = np.eye(M.shape[0])
    E = eye
    for k in range(18, 0, -1):
        E = eye + X @ E / k
    for _ in range(sq):
        E = E @ E
    return E


def _hold_integrals(den, dt: float):
    """``Ad, G1, G2`` of the companion form of ``den`` (zero- and first-order hold)."""
    a1, a0 = den[1], den[2]
    M = np.zeros((4, 4))
    M[0, 1] = dt
    M[1, 0] = -a0 * dt
    M[1, 1] = -a1 * dt
    M[1, 2] = dt
    M[2, 3] = 1.0
    E = _expm_small(M)
    return E[:2, :2], E[:2, 2], E[:2, 3]


def _c2d(num, den, dt: float, method: str, hold=None) -> np.ndarray:
    """Exact discretisation of ``(n1 s + n0) / (s^2 + a1 s + a0)``: numerator in q^-1.

    ``method`` "zoh" (input held over each sample) or "foh" (input linear between
    samples). The denominator is ``_den_d(den, dt)``.
    """
    num = np.atleast_1d(np.asarray(num, dtype=float))
    n1, n0 = (num[-2] if len(num) > 1 else 0.0), num[-1]
    if len(num) > 2 and num[0] != 0:
        raise ValueError("block transfer function must be strictly proper")
    return _c2d_coefficients(float(n1), float(n0), hold if hold is not None else _hold_integrals(den, dt), method)


def _c2d_coefficients(n1: float, n0: float, hold, method: str) -> np.ndarray:
    """:func:`_c2d` of the numerator ``n1 s + n0`` with the hold integrals ``(Ad, G1, G2)``, in plain floats (the
    fits' inner loop)."""
    Ad, G1, G2 = hold
    (d00, d01), (d10, d11) = Ad.tolist()

    def cadj(v0, v1):
        # C adj(zI - Ad) v as a polynomial [z^1, z^0], C = [n0, n1]
        return n0 * v0 + n1 * v1, n0 * (-d11 * v0 + d01 * v1) + n1 * (d10 * v0 - d00 * v1)
    g10, g11 = G1.tolist()
    if method == "zoh":
        return np.array([0.0, *cadj(g10, g11)])
    # foh: x+ = Ad x + (G1 - G2) u_k + G2 u_{k+1}
    g20, g21 = G2.tolist()
    p10, p11 = cadj(g20, g21)
    p00, p01 = cadj(g10 - g20, g11 - g21)
    return np.array([p10, p11 + p00, p01])


def _den_d(den, dt: float) -> np.ndarray:
    r = np.roots(den)
    return np.real(np.poly(np.exp(r * dt)))


@dataclass
class _BlockTF:
    den_c: np.ndarray
    den_d: np.ndarray
    num_o: np.ndarray  # coupling input (the other block's measured output), first-order hold
    num_u: np.ndarray  # voltage, zero-order hold
    num_1: np.ndarray  # a constant disturbance on the block's rate equation, zero-order hold


def _block_tf(A: np.ndarray, B: np.ndarray, block: int, dt: float, hold_cache: dict | None = None) -> _BlockTF:
    """Transfer functions of block ``block`` (0 ball, 1 beam) from (other output, u).

    In plain floats (the fits' inner loop). ``hold_cache``: a dict for the hold integrals by the
    block's continuous denominator (the same for every trial step that leaves it alone)."""
    i, o = (0, 2) if block == 0 else (2, 0)
    (a11, a12), (a21, a22) = A[i:i + 2, i:i + 2].tolist()
    (p00, p01), (p10, p11) = A[i:i + 2, o:o + 2].tolist()   # coefficients on the other block's [position, rate]
    b0, b1 = B[i:i + 2].tolist()
    den1, den0 = -(a11 + a22), a11 * a22 - a12 * a21
    # with the first row of adj(sI - Ab), [s - a22, a12], the other block's output entering as
    # P[:,0] y + P[:,1] y' and u as Bb u: numerators (s - a22)(p01 s + p00) + a12 (p11 s + p10), (s - a22) b0 + a12 b1
    if p01 != 0:
        raise ValueError("block transfer function must be strictly proper")
    no1, no0 = p00 + a12 * p11, -a22 * p00 + a12 * p10
    nu1, nu0 = b0 + 0.0, -a22 * b0 + a12 * b1
    h = None if hold_cache is None else hold_cache.get((den1, den0))
    if h is None:
        h = _hold_integrals((1.0, den1, den0), dt)
        if hold_cache is not None:
            _keep(hold_cache, (den1, den0), h)
    (d00, d01), (d10, d11) = h[0].tolist()
    den_d = np.array([1.0, -(d00 + d11), d00 * d11 - d01 * d10])
    return _BlockTF(np.array([1.0, den1, den0]), den_d, _c2d_coefficients(no1, no0, h, "foh"),
                    _c2d_coefficients(nu1, nu0, h, "zoh"), _c2d_coefficients(0.0, a12, h, "zoh"))


def _cpoly(rho: np.ndarray, dt: float) -> np.ndarray:
    """Monic stable q-polynomial of the disturbance model from log coefficients of s^2+c1 s+c0."""
    c1, c0 = math.exp(min(rho[0], 50.0)), math.exp(min(rho[1], 50.0))
    roots = np.linalg.eigvals(np.array([[-c1, -c0], [1.0, 0.0]]))     # np.roots' companion matrix, without its checks
    return np.real(np.poly(np.exp(roots * dt)))


def _keep(cache: dict, key, value, size: int = 16):
    """Put ``value`` in a small cache of the last trial points' values (emptied when full); return it."""
    if len(cache) >= size:
        cache.clear()
    cache[key] = value
    return value


@dataclass
class _BlockProblem:
    y: np.ndarray
    y_other: np.ndarray
    u: np.ndarray
    dt: float
    block: int
    base_A: np.ndarray
    base_B: np.ndarray
    to_entries: Callable[[np.ndarray], dict]
    noise: str
    n_dyn: int
    skip: int = 0
    #: direct term of the other block's output in this block's output (``y = G yo + D yo``):
    #: the ball's ``-c/rf theta`` of the grey box; a function of the dynamic parameters
    feedthrough: Callable[[np.ndarray], float] | None = None
    #: the signal the feedthrough multiplies (default ``y_other``)
    y_feed: np.ndarray | None = None

    def __post_init__(self):
        n = len(self.y)
        self._imp0 = np.zeros(n)
        self._imp0[0] = 1.0
        self._ones = np.ones(n)
        self.scale = float(np.std(self.y)) or 1.0
        # the solver's trial points differ from its last point in one parameter at a time (its finite-difference
        # Jacobian): what depends only on the others is kept for the next (exactly what it would recompute)
        self._hold_cache: dict = {}
        self._tf_cache: dict = {}
        self._c_cache: dict = {}
        self._impulse_cache: dict = {}

    def model(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return _set_entries(self.base_A.copy(), self.base_B.copy(), self.to_entries(p[: self.n_dyn]))

    def _tf(self, p: np.ndarray) -> _BlockTF:
        """The block's transfer functions at the dynamic parameters ``p[:n_dyn]``."""
        key = np.asarray(p[: self.n_dyn], dtype=float).tobytes()
        tf = self._tf_cache.get(key)
        if tf is None:
            A, B = self.model(p)
            tf = _keep(self._tf_cache, key, _block_tf(A, B, self.block, self.dt, self._hold_cache))
        return tf

    def _noise_poly(self, rho: np.ndarray) -> np.ndarray:
        key = np.asarray(rho, dtype=float).tobytes()
        c = self._c_cache.get(key)
        return _keep(self._c_cache, key, _cpoly(rho, self.dt)) if c is None else c

    def _impulse(self, c: np.ndarray) -> np.ndarray:
        """The impulse response of ``1/c`` (the free response's first basis column; delayed, the second)."""
        key = c.tobytes()
        h = self._impulse_cache.get(key)
        return _keep(self._impulse_cache, key, signal.lfilter([1.0], c, self._imp0)) if h is None else h

    def residual(self, p: np.ndarray, *, return_parts: bool = False):
        tf = self._tf(p)
        c = tf.den_d if self.noise == "oe" else self._noise_poly(p[self.n_dyn:])
        lf = signal.lfilter
        if self.feedthrough is None:
            y = self.y
        else:
            y = self.y - self.feedthrough(p[: self.n_dyn]) * (self.y_other if self.y_feed is None else self.y_feed)
        r = lf(tf.den_d, c, y) - lf(tf.num_u, c, self.u) - lf(tf.num_o, c, self.y_other)
        basis = self._free_basis(c, tf.num_1)
        s = self.skip
        if not (np.isfinite(r).all() and np.abs(basis).max() <= 1e150):     # (NaN fails the comparison)
            # a trial step far outside the stable region: a large, finite cost the solver rejects
            bad = np.full(len(r) - s, 1e6)
            return (bad, tf, np.zeros(3)) if return_parts else bad
        res = r[s:]
        coef = _lsq_rows(basis[:, s:], res)
        res = res - np.einsum("i,ij->j", coef, basis[:, s:])
        if return_parts:
            return res, tf, coef
        return res / self.scale

    def simulate_error(self, p: np.ndarray) -> float:
        """Sum of squared output errors (scaled) of the dynamic parameters ``p`` (huge if it diverges)."""
        noise = self.noise
        self.noise = "oe"
        try:
            r = self.residual(np.asarray(p[: self.n_dyn], dtype=float))
        finally:
            self.noise = noise
        return float(r @ r)

    def simulate(self, p: np.ndarray) -> np.ndarray:
        """Output-error simulation of the block from the measured inputs (initial state fitted)."""
        tf = self._tf(p)
        lf = signal.lfilter
        d = tf.den_d
        forced = lf(tf.num_u, d, self.u) + lf(tf.num_o, d, self.y_other)
        basis = self._free_basis(d, tf.num_1)
        if not (np.isfinite(forced).all() and np.abs(basis).max() <= 1e150):
            return np.full(len(self.y), np.nan)     # the block's free run diverges: no fit to report
        coef = _lsq_rows(basis, self.y - forced)
        return forced + np.einsum("i,ij->j", coef, basis)

    def _free_basis(self, c: np.ndarray, num_1: np.ndarray) -> np.ndarray:
        """(3, N): the block's free response to its two initial conditions (the impulse response of ``1/c``, and
        delayed by a sample) and to a constant disturbance on its rate equation (``num_1/c`` of a step)."""
        h = self._impulse(c)
        basis = np.empty((3, len(h)))
        basis[0] = h
        basis[1, 0] = 0.0
        basis[1, 1:] = h[:-1]           # lfilter of a delayed impulse is the impulse response delayed
        basis[2] = signal.lfilter(num_1, c, self._ones)
        return basis


def _lsq_rows(G: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Least squares ``min |r - coef @ G|`` for a few rows ``G`` (k, N), by the normal equations scaled to a unit
    diagonal (their scale from the Gram matrix's diagonal: no scaled copy of G). The products by einsum, numpy's
    own loops, as in :meth:`_BlockProblem.residual`: BLAS runs products of rows this long on threads, which then
    spin between the fit's many calls and take a core from the other processes (measured: twice the CPU time
    with two threads, up to 10x on a loaded machine)."""
    if not (np.isfinite(G).all() and np.isfinite(r).all()):
        raise np.linalg.LinAlgError("least squares on non-finite values")
    gram = np.einsum("ij,kj->ik", G, G)
    sc = np.sqrt(np.diag(gram))
    sc[sc == 0] = 1.0
    coef = np.linalg.lstsq(gram / np.outer(sc, sc), np.einsum("ij,j->i", G, r) / sc, rcond=1e-12)[0]
    return coef / sc


def _fit_block(prob: _BlockProblem, p0: np.ndarray, names: Sequence[str]) -> dict:
    if prob.noise == "oe":
        q0 = np.asarray(p0, dtype=float)
    else:
        # start the disturbance model at the best of a few predictors: c(s) = (s + p)^2 for
        # p from 1 to 1000 rad/s, and c = a (output error); the criterion is flat near c = a
        tf = prob._tf(np.asarray(p0, dtype=float))
        starts = [(math.log(max(-tf.den_c[1], 1e-3)), math.log(max(tf.den_c[2], 1e-4)))]
        starts += [(math.log(2.0 * pole), math.log(pole * pole)) for pole in (1.0, 10.0, 100.0, 1000.0)]
        best = min(starts, key=lambda r: float(np.sum(prob.residual(np.r_[p0, r]) ** 2)))
        q0 = np.r_[p0, best]
    nd = prob.n_dyn
    lo = np.full(len(q0), -np.inf)
    hi = np.full(len(q0), np.inf)
    if len(q0) > nd:
        lo[nd:] = [-20.0, -25.0]
        hi[nd:] = [math.log(4.0 / prob.dt), math.log(4.0 / prob.dt ** 2)]
        q0[nd:] = np.clip(q0[nd:], lo[nd:] + 1e-6, hi[nd:] - 1e-6)
    with np.errstate(all="ignore"):
        try:
            sol = optimize.least_squares(prob.residual, q0, method="trf", x_scale="jac", bounds=(lo, hi),
                                         xtol=1e-10, ftol=1e-10, gtol=1e-10, max_nfev=200)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise IdentificationError(f"the {'ball' if prob.block == 0 else 'beam'} block did not converge "
                                      f"({exc}); try another method or a richer excitation") from None
    res = sol.fun * prob.scale
    N, npar = len(res), len(sol.x)
    s2 = float(res @ res) / max(1, N - npar)
    J = sol.jac * prob.scale
    try:
        cov = s2 * np.linalg.pinv(J.T @ J)
    except np.linalg.LinAlgError:
        cov = np.full((npar, npar), np.nan)
    return {"x": sol.x, "p": sol.x[:nd], "cov": cov[:nd, :nd], "names": list(names), "s2": s2,
            "nfev": int(sol.nfev), "success": bool(sol.success), "noise": sol.x[nd:].tolist()}
