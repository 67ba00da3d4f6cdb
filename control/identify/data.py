"""Run data for identification: preparation and checks, the fit measures, coherence."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy import signal

from ballbeam.models.runlog import non_finite

from .chain import LoopChain
from .errors import IdentificationError

__all__ = ["STATES", "MIN_SAMPLES", "GREY_PARAMETERS", "SPEC_GREY_PARAMETERS", "IdentificationError", "IdData", "prepare_data", "fit_percent", "fit_ceiling_percent", "coherence", "coherence_segment", "ball_direction", "MIN_AVERAGES"]


STATES = ("x", "x_dot", "theta", "theta_dot")


MIN_SAMPLES = 500


#: grey-box parameter names (the keys of ``IdentificationResult.parameters``)
GREY_PARAMETERS = ("rolling_factor", "J_bm_kg_m2", "damping_N_m_s_per_rad", "K_over_R_N_m_per_V",
                   "coupling_length_m")


#: the grey box's parameters of the thesis' 4-state structure (those with a spec field)
SPEC_GREY_PARAMETERS = GREY_PARAMETERS[:4]


# --------------------------------------------------------------------------------------
# data
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class IdData:
    """An evenly sampled run, validated by :func:`prepare_data`."""

    t: np.ndarray
    u: np.ndarray
    x: np.ndarray
    theta: np.ndarray
    e: np.ndarray | None
    reference: np.ndarray | None
    dt_s: float
    chain: "LoopChain | None" = None
    #: the ball block's angle input: ``sin(theta) + x theta'^2 / g`` for the exact kinematics
    #: (see :func:`identify`'s ``ball_model``), None for the linear ``theta``
    theta_ball: np.ndarray | None = None

    @property
    def n(self) -> int:
        return len(self.t)

    def block_signals(self, block: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(output, other block's output, u) of block 0 (ball) or 1 (beam).

        The ball block's output is the logged x, which has passed the position sensor's
        low-pass: its inputs (theta, u) pass the same filter, so the fitted dynamics are the
        ball's own (the filter commutes with them)."""
        if block == 1:
            return self.theta, self.x, self.u
        th = self.theta if self.theta_ball is None else self.theta_ball
        if self.chain is not None and self.chain.sensor_filter_Hz:
            f = self.chain.sensor_filter
            return self.x, f(th, self.dt_s), f(self.u, self.dt_s)
        return self.x, th, self.u

    def filtered_theta(self) -> np.ndarray:
        """theta through the sensor's low-pass (the ball block's time base)."""
        if self.chain is not None and self.chain.sensor_filter_Hz:
            return self.chain.sensor_filter(self.theta, self.dt_s)
        return self.theta


def prepare_data(t, u, x, theta, e=None, *, reference=None, min_samples: int = MIN_SAMPLES,
                 rel_tol: float = 1e-3) -> IdData:
    """Check and package a run.

    Raises
    ------
    IdentificationError
        For columns of unequal length, NaN or infinite values, fewer than ``min_samples``
        samples, uneven or non-increasing sampling (steps differing from the median step by
        more than ``rel_tol`` of it), or a constant input.
    """
    cols = {"t": t, "u": u, "x": x, "theta": theta}
    if e is not None:
        cols["e"] = e
    if reference is not None:
        cols["reference"] = reference
    arr = {}
    for k, v in cols.items():
        a = np.asarray(v, dtype=float).ravel()
        arr[k] = a
    lengths = {k: len(a) for k, a in arr.items()}
    if len(set(lengths.values())) != 1:
        raise IdentificationError(f"columns of unequal length: {lengths}")
    n = lengths["t"]
    if n < min_samples:
        raise IdentificationError(f"too few samples: {n}, identification needs at least {min_samples}")
    for k, a in arr.items():
        bad = non_finite(a)
        if bad:
            raise IdentificationError(f"column {k!r} has {bad[0]} NaN or infinite value(s), "
                                      f"the first at sample {bad[1]} (t index {bad[1]}); remove or fill them first")
    d = np.diff(arr["t"])
    dt = float(np.median(d))
    if not dt > 0:
        raise IdentificationError("time column 't' is not increasing")
    dev = np.abs(d - dt)
    if dev.max() > rel_tol * dt:
        i = int(np.argmax(dev))
        raise IdentificationError(f"uneven sampling: step {d[i]:.6g} s at t = {arr['t'][i]:.6g} s against the "
                                  f"median {dt:.6g} s; resample the run to a fixed step first")
    if np.ptp(arr["u"]) <= 1e-12 * max(1.0, float(np.abs(arr["u"]).max())):
        raise IdentificationError("the input u is constant: a constant input carries no information about "
                                  "the dynamics; excite the plant (see ballbeam.control.excitation)")
    if "e" in arr and np.ptp(arr["e"]) <= 1e-12:
        raise IdentificationError("the excitation e is constant: a closed-loop run needs a varying excitation")
    return IdData(arr["t"], arr["u"], arr["x"], arr["theta"], arr.get("e"), arr.get("reference"), dt)


def fit_percent(y, yhat) -> float:
    """Ch. 5's fit: ``100 (1 - ||y - yhat|| / ||y - mean(y)||)`` (%), 100 is perfect."""
    y = np.asarray(y, dtype=float)
    yhat = np.asarray(yhat, dtype=float)
    den = float(np.linalg.norm(y - y.mean()))
    if den == 0:
        return float("nan")
    return 100.0 * (1.0 - float(np.linalg.norm(y - yhat)) / den)


def fit_ceiling_percent(y, noise_std: float) -> float:
    """The best fit (%) a perfect model can reach on a measurement with white noise of ``noise_std``.

    With ``y = s + n`` the residual of the true model is ``n``, so the fit is
    ``100 (1 - ||n|| / ||y - mean(y)||) = 100 (1 - sigma_n / std(y))`` in the limit of many
    samples (``std(y)^2 = sigma_s^2 + sigma_n^2``).
    """
    sd = float(np.std(np.asarray(y, dtype=float)))
    return float("nan") if sd == 0 else 100.0 * (1.0 - float(noise_std) / sd)


#: the fewest Welch averages a coherence estimate is given with: with one segment the coherence is 1 by
#: construction, and its bias (about 1/averages for uncorrelated signals) is under 15 % from 8 on
MIN_AVERAGES = 8
#: the shortest segment (frequency bins) worth an estimate
MIN_SEGMENT = 64


def coherence_segment(n: int, nperseg: int = 1024, min_averages: int = MIN_AVERAGES) -> int | None:
    """The Welch segment length for ``n`` samples: ``nperseg`` (mscohere's 1024), halved until the 75 %-overlap
    averaging has at least ``min_averages`` segments; None when that would leave fewer than
    :data:`MIN_SEGMENT` samples a segment (no estimate worth printing)."""
    L = int(nperseg)
    while L >= MIN_SEGMENT:
        if n >= L and 1 + (n - L) // (L - (3 * L) // 4) >= min_averages:
            return L
        L //= 2
    return None


def coherence(inp, out, dt_s: float, *, nperseg: int = 1024, min_averages: int = MIN_AVERAGES):
    """Magnitude-squared coherence with mscohere's conventions.

    Symmetric Hann window of ``nperseg`` (1024), 75 % overlap, no detrending (Sec. 5.2); the window is
    shortened (halved) until Welch's averaging has at least ``min_averages`` segments
    (:func:`coherence_segment`): with one segment the estimate is 1 at every frequency whatever the
    signals. Returns ``(f_Hz, Cxy)``, or ``(None, None)`` for a run too short for any such estimate.
    """
    inp = np.asarray(inp, dtype=float)
    out = np.asarray(out, dtype=float)
    nseg = coherence_segment(len(inp), nperseg, min_averages)
    if nseg is None:
        return None, None
    win = signal.windows.hann(nseg, sym=True)
    return signal.coherence(inp, out, fs=1.0 / dt_s, window=win, nperseg=nseg,
                            noverlap=(3 * nseg) // 4, detrend=False)


def ball_direction(data: "IdData", cutoff_Hz: float = 5.0) -> np.ndarray:
    """sign(x') of the run: the ball rate by central differences through a zero-phase 2nd-order low-pass."""
    dt = data.dt_s
    v = np.gradient(np.asarray(data.x, float), dt)
    if cutoff_Hz < 0.45 / dt:
        b, a = signal.butter(2, cutoff_Hz, fs=1.0 / dt)
        v = signal.filtfilt(b, a, v)
    return np.sign(v)
