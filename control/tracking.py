"""Tracking metrics of a run whose reference moves continuously (a sine, a ramp, any other non-step profile).

Settling window
    The first :data:`SETTLE_S` (5 s: about the 5 % settling time of the thesis' step designs, 5-6 s) after
    the reference starts to move are the start-up transient and are left out; every figure is over the rest
    of the run, from ``tracking_from_s``. A run that ends inside the window has no tracking figures.

Error
    ``tracking_rms_error_m`` and ``tracking_max_error_m``: the RMS and the largest magnitude of
    ``x - reference`` over the window.

Lag (:func:`best_lag`)
    ``tracking_lag_s``: the delay ``d`` of the reference that the ball follows best, the ``d`` minimising
    the sum of ``(x(t) - reference(t - d))^2`` over the window (positive: the ball is behind). Searched
    over whole samples within +-:data:`SETTLE_S` (and within half a period for a sine, where the lag is
    otherwise ambiguous), refined between samples by the parabola through the smallest sum and its two
    neighbours. A pure delay ``x(t) = r(t - D)`` gives ``D``; a sine answered with phase ``phi`` gives
    ``-phi / omega`` whatever its gain. Absent when the best ``d`` is at the edge of the search (the lag
    is beyond it) or the reference does not move over the window.

Sine (:func:`sine_response`)
    When the reference over the window is a sine (its zero crossings evenly spaced, and a least-squares
    sine at their frequency leaving under 0.1 % of its amplitude), ``reference_period_s`` is its period and
    ``tracking_gain`` and ``tracking_phase_deg`` are the ball's response at that frequency: the ratio of
    the amplitudes and the difference of the phases (negative: the ball lags) of least-squares sines at the
    reference's frequency fitted over the last whole periods of the window.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["tracking_metrics", "best_lag", "sine_response", "SETTLE_S", "TRACKING_METRIC_NAMES"]

#: Start-up window (s) after the reference starts to move, left out of the tracking figures.
SETTLE_S = 5.0

TRACKING_METRIC_NAMES = ("tracking_from_s", "tracking_rms_error_m", "tracking_max_error_m", "tracking_lag_s",
                         "reference_period_s", "tracking_gain", "tracking_phase_deg")

_SINE_RESIDUAL = 1e-3        # a least-squares sine must leave under this fraction of the amplitude
_CROSSING_SPREAD = 0.01      # zero crossings evenly spaced within this fraction of a half period


def best_lag(dt: float, reference: np.ndarray, x: np.ndarray, start: int, max_lag_s: float) -> float | None:
    """The delay (s) of ``reference`` that best matches ``x`` over samples ``start`` onwards (module docstring).

    Every whole-sample shift ``k`` in ``[-K, K]`` compares ``x[i]`` with ``reference[i - k]`` over the same
    samples ``i`` (``start`` to ``n - K``), so ``K`` is also bounded by ``start``. The sums of squares are
    ``sum x^2 - 2 c(k) + sum r^2``, with the cross term ``c`` for all shifts at once by FFT.
    """
    r, x = np.asarray(reference, float), np.asarray(x, float)
    n = x.size
    K = min(int(math.floor(max_lag_s / dt + 1e-9)), start, (n - start) // 3)
    if K < 1:
        return None
    a, b = start, n - K
    xw, rseg = x[a:b], r[a - K:b + K]
    if np.ptp(rseg) == 0.0:
        return None
    m = xw.size
    nfft = 1 << int(math.ceil(math.log2(rseg.size + m)))
    cross = np.fft.irfft(np.fft.rfft(rseg, nfft) * np.conj(np.fft.rfft(xw, nfft)), nfft)[:2 * K + 1]
    s2 = np.concatenate(([0.0], np.cumsum(rseg * rseg)))
    shifts = np.arange(2 * K + 1)
    err = float(xw @ xw) - 2.0 * cross + (s2[shifts + m] - s2[shifts])      # err[s]: shift k = K - s
    s = int(np.argmin(err))
    if s == 0 or s == 2 * K:
        return None
    lo, mid, hi = err[s - 1], err[s], err[s + 1]
    curv = lo - 2.0 * mid + hi
    frac = 0.5 * (lo - hi) / curv if curv > 0 else 0.0
    return float((K - s - frac) * dt)


def _crossings(t: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Times where ``v`` changes sign, by linear interpolation between the samples either side."""
    pos = v > 0
    i = np.flatnonzero(pos[1:] != pos[:-1])
    return t[i] + (t[i + 1] - t[i]) * (-v[i]) / (v[i + 1] - v[i])


def sine_response(t: np.ndarray, reference: np.ndarray, x: np.ndarray) -> dict | None:
    """``reference_period_s``, ``tracking_gain``, ``tracking_phase_deg`` when ``reference`` is a sine
    over these samples (module docstring), else ``None``."""
    t, r, x = (np.asarray(a, float) for a in (t, reference, x))
    centre, amp = 0.5 * (r.max() + r.min()), 0.5 * (r.max() - r.min())
    if not amp > 0:
        return None
    tc = _crossings(t, r - centre)
    if tc.size < 3:
        return None
    gaps = np.diff(tc)
    half = (tc[-1] - tc[0]) / (tc.size - 1)
    if np.max(np.abs(gaps - half)) > _CROSSING_SPREAD * half:
        return None
    period = 2.0 * half
    dt = float(np.median(np.diff(t)))
    n_per = int(math.floor((t[-1] - t[0] + dt) / period + 1e-9))
    if n_per < 1:
        return None
    keep = t >= t[-1] + dt - n_per * period - 0.5 * dt            # the last whole periods
    w = 2.0 * math.pi / period
    tk = t[keep]
    basis = np.column_stack([np.sin(w * tk), np.cos(w * tk), np.ones_like(tk)])
    coef, *_ = np.linalg.lstsq(basis, np.column_stack([r[keep], x[keep]]), rcond=None)
    resid = r[keep] - basis @ coef[:, 0]
    if math.sqrt(float(np.mean(resid * resid))) > _SINE_RESIDUAL * amp:
        return None
    # a sin(wt) + b cos(wt) = Im{(a + j b) e^{jwt}}: the phasor a + j b
    h = complex(coef[0, 1], coef[1, 1]) / complex(coef[0, 0], coef[1, 0])
    return {"reference_period_s": float(period), "tracking_gain": float(abs(h)),
            "tracking_phase_deg": float(math.degrees(math.atan2(h.imag, h.real)))}


def tracking_metrics(t, reference, x, *, settle_s: float = SETTLE_S) -> dict:
    """The tracking figures of a run (module docstring); ``{}`` when the run ends inside the settling window."""
    t, r, x = (np.asarray(a, float) for a in (t, reference, x))
    if t.size < 3:
        return {}
    dt = float(np.median(np.diff(t)))
    moves = np.flatnonzero(np.abs(np.diff(r)) > 1e-12)
    t_move = float(t[moves[0]]) if moves.size else float(t[0])
    start = int(np.searchsorted(t, t_move + settle_s - 0.5 * dt))
    if t.size - start < 3:
        return {}
    err = x[start:] - r[start:]
    out = {"tracking_from_s": float(t[start]),
           "tracking_rms_error_m": float(math.sqrt(float(np.mean(err * err)))),
           "tracking_max_error_m": float(np.max(np.abs(err)))}
    sine = sine_response(t[start:], r[start:], x[start:])
    max_lag = settle_s if sine is None else min(settle_s, 0.5 * sine["reference_period_s"])
    lag = best_lag(dt, r, x, start, max_lag)
    if lag is not None:
        out["tracking_lag_s"] = lag
    if sine is not None:
        out.update(sine)
    return out
