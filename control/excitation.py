"""Excitation signals for identification experiments on the twin and on the rig (Ch. 5).

Every generator returns a plain float array sampled at ``dt_s`` (one value per control
sample, ``n = round(duration_s / dt_s)`` samples, the first at t = 0), to be added to the
controller's output (closed loop) or applied as the plant input (open loop, twin only: the
open-loop plant is unstable). Random generators take a seed or a ``numpy.random.Generator``
and are reproducible: the same seed gives the same array.

The thesis excited its loops with band-limited white noise through a Butterworth low-pass:
open loop 100 Hz, order 36; closed loop 12 Hz, order 8; observer loops 30 and 50 Hz, order 8
(Sec. 5.2-5.5). :data:`THESIS_FILTERS` holds those corners and orders.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from scipy import signal

__all__ = ["n_samples", "time_vector", "bandlimited_noise", "prbs", "chirp", "rms", "THESIS_FILTERS",
           "excitation_from_spec", "load_excitation"]

#: Butterworth corners (Hz) and orders of the thesis' excitation filters, by section.
THESIS_FILTERS: dict[str, tuple[float, int]] = {
    "5.2": (100.0, 36),   # open loop
    "5.3.1": (12.0, 8),   # closed loop, full state feedback
    "5.4.1": (30.0, 8),   # full-order observer loop
    "5.5.1": (50.0, 8),   # reduced-order observer loop
}


def _rng(seed: int | np.random.Generator | None) -> np.random.Generator:
    return seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)


def n_samples(duration_s: float, dt_s: float) -> int:
    """Number of samples of a signal of ``duration_s`` at ``dt_s`` (at least 1)."""
    if not (dt_s > 0 and math.isfinite(dt_s)):
        raise ValueError(f"dt_s must be positive and finite, got {dt_s!r}")
    if not (duration_s > 0 and math.isfinite(duration_s)):
        raise ValueError(f"duration_s must be positive and finite, got {duration_s!r}")
    return max(1, int(round(duration_s / dt_s)))


def time_vector(duration_s: float, dt_s: float) -> np.ndarray:
    """Sample times 0, dt, 2 dt, ... of a signal of ``duration_s`` (s)."""
    return np.arange(n_samples(duration_s, dt_s)) * dt_s


def bandlimited_noise(duration_s: float, dt_s: float, *, cutoff_Hz: float, order: int = 8,
                      rms_V: float | None = None, power: float | None = None,
                      seed: int | np.random.Generator | None = None) -> np.ndarray:
    """Gaussian white noise through a digital Butterworth low-pass (Ch. 5's excitation).

    Parameters
    ----------
    duration_s, dt_s : float
        Length and sample time (s).
    cutoff_Hz : float
        The filter's -3 dB corner (Hz); must be below the Nyquist frequency ``1/(2 dt_s)``.
    order : int
        Butterworth order (the thesis used 8, and 36 in open loop). Realised as
        second-order sections, so high orders stay stable.
    rms_V : float, optional
        Scale the filtered signal to exactly this RMS (V). Give this or ``power``.
    power : float, optional
        Simulink "band-limited white noise" power: the white noise before the filter has
        variance ``power / dt_s`` (what the thesis quotes; rig-facts explains why its values
        are relative levels rather than absolute ones).
    seed : int or numpy.random.Generator, optional

    Returns
    -------
    ndarray
        ``n_samples(duration_s, dt_s)`` values (V). The filter starts at rest; no samples
        are discarded, so the first few tens of ms ramp up.
    """
    if (rms_V is None) == (power is None):
        raise ValueError("give exactly one of rms_V and power")
    fs = 1.0 / dt_s
    if not (0 < cutoff_Hz < fs / 2):
        raise ValueError(f"cutoff_Hz must be in (0, {fs / 2:g}) Hz at dt_s = {dt_s:g} s, got {cutoff_Hz!r}")
    if int(order) != order or order < 1:
        raise ValueError(f"order must be a positive integer, got {order!r}")
    n = n_samples(duration_s, dt_s)
    w = _rng(seed).standard_normal(n)
    sos = signal.butter(int(order), cutoff_Hz, btype="low", fs=fs, output="sos")
    y = signal.sosfilt(sos, w)
    if rms_V is not None:
        if not rms_V >= 0:
            raise ValueError(f"rms_V must not be negative, got {rms_V!r}")
        r = math.sqrt(float(np.mean(y * y)))
        return y * (rms_V / r) if r > 0 else y
    if not power >= 0:
        raise ValueError(f"power must not be negative, got {power!r}")
    return y * math.sqrt(power / dt_s)


def prbs(duration_s: float, dt_s: float, *, amplitude_V: float, clock_s: float | None = None,
         nbits: int = 10, seed: int | np.random.Generator | None = None) -> np.ndarray:
    """Pseudo-random binary sequence of levels +-amplitude_V.

    A maximum-length sequence of ``nbits`` bits (period ``2**nbits - 1`` clock periods),
    from a seeded random start state, each bit held for ``clock_s`` (default ``dt_s``).
    Its spectrum is flat up to about ``0.44 / clock_s`` Hz.

    Returns
    -------
    ndarray
        ``n_samples(duration_s, dt_s)`` values in {-amplitude_V, +amplitude_V}.
    """
    n = n_samples(duration_s, dt_s)
    hold = 1 if clock_s is None else max(1, int(round(clock_s / dt_s)))
    if not 2 <= nbits <= 32:
        raise ValueError(f"nbits must be 2..32, got {nbits!r}")
    rng = _rng(seed)
    state = rng.integers(0, 2, size=nbits)
    if not state.any():
        state[0] = 1
    n_bits = -(-n // hold)
    seq, _ = signal.max_len_seq(nbits, state=state, length=n_bits)
    out = np.repeat(2.0 * seq.astype(float) - 1.0, hold)[:n]
    return amplitude_V * out


def chirp(duration_s: float, dt_s: float, *, f0_Hz: float, f1_Hz: float, amplitude_V: float,
          method: Literal["linear", "logarithmic", "quadratic"] = "logarithmic",
          phase_deg: float = -90.0) -> np.ndarray:
    """Swept sine from ``f0_Hz`` to ``f1_Hz`` over the whole duration (scipy.signal.chirp).

    ``phase_deg = -90`` starts the sine at zero, so the signal has no step at t = 0.
    """
    if not (0 < f0_Hz and 0 < f1_Hz < 0.5 / dt_s):
        raise ValueError(f"need 0 < f0_Hz and 0 < f1_Hz < Nyquist ({0.5 / dt_s:g} Hz)")
    t = time_vector(duration_s, dt_s)
    t1 = max(t[-1], dt_s)
    return amplitude_V * signal.chirp(t, f0=f0_Hz, t1=t1, f1=f1_Hz, method=method, phi=phase_deg)


def rms(x: np.ndarray) -> float:
    """RMS of a signal (V), for sizing excitations."""
    x = np.asarray(x, dtype=float)
    return float(math.sqrt(np.mean(x * x))) if x.size else 0.0


_KEYS = {
    "noise": {"rms": "rms_V", "power": "power", "cutoff": "cutoff_Hz", "order": "order"},
    "prbs": {"amplitude": "amplitude_V", "clock": "clock_s", "nbits": "nbits"},
    "chirp": {"amplitude": "amplitude_V", "f0": "f0_Hz", "f1": "f1_Hz", "method": "method"},
}


def excitation_from_spec(text: str, n: int, dt_s: float, seed: int | None = 0) -> np.ndarray:
    """An excitation from a short text, for command lines (``ballbeam simulate --excitation``).

    Forms (keys optional, defaults in brackets)::

        noise:rms=1,cutoff=12,order=8      band-limited noise [rms 1 V, 12 Hz, order 8]
        noise:power=0.01,cutoff=12         the same scaled by Simulink's power
        thesis:5.3.1,rms=1                 the thesis' corner and order of a section (THESIS_FILTERS)
        prbs:amplitude=1,clock=0.01,nbits=10
        chirp:f0=0.1,f1=12,amplitude=1,method=logarithmic

    Returns ``n`` samples at ``dt_s``; ``seed`` makes the random ones reproducible.

    Raises
    ------
    ValueError
        For an unknown form or key, or a bad value.
    """
    if n < 1:
        raise ValueError("the excitation needs at least one sample")
    kind, _, rest = text.strip().partition(":")
    kind = kind.strip().lower()
    parts = [p.strip() for p in rest.split(",") if p.strip()]
    kw: dict = {}
    if kind == "thesis":
        if not parts or "=" in parts[0]:
            raise ValueError(f"thesis excitation needs a section ({', '.join(THESIS_FILTERS)}), e.g. thesis:5.3.1")
        sec = parts.pop(0)
        if sec not in THESIS_FILTERS:
            raise ValueError(f"no thesis excitation for section {sec!r}; sections: {', '.join(THESIS_FILTERS)}")
        kw["cutoff_Hz"], kw["order"] = THESIS_FILTERS[sec]
        kind = "noise"
    if kind not in _KEYS:
        raise ValueError(f"unknown excitation {kind!r}: use noise, thesis, prbs or chirp")
    for p in parts:
        k, eq, v = p.partition("=")
        k = k.strip().lower()
        if not eq or k not in _KEYS[kind]:
            raise ValueError(f"{kind}: unknown or malformed setting {p!r}; settings: {', '.join(_KEYS[kind])}")
        name = _KEYS[kind][k]
        if name == "method":
            kw[name] = v.strip()
        else:
            try:
                kw[name] = int(v) if name in ("order", "nbits") else float(v)
            except ValueError:
                raise ValueError(f"{kind}: {k} = {v!r} is not a number") from None
    duration = n * dt_s
    if kind == "noise":
        if "rms_V" not in kw and "power" not in kw:
            kw["rms_V"] = 1.0
        kw.setdefault("cutoff_Hz", 12.0)
        kw.setdefault("order", 8)
        out = bandlimited_noise(duration, dt_s, seed=seed, **kw)
    elif kind == "prbs":
        kw.setdefault("amplitude_V", 1.0)
        out = prbs(duration, dt_s, seed=seed, **kw)
    else:
        kw.setdefault("amplitude_V", 1.0)
        kw.setdefault("f0_Hz", 0.1)
        kw.setdefault("f1_Hz", min(12.0, 0.4 / dt_s))
        out = chirp(duration, dt_s, **kw)
    out = np.asarray(out, dtype=float)
    if len(out) < n:
        out = np.r_[out, np.zeros(n - len(out))]
    return out[:n]


def load_excitation(text: str, n: int, dt_s: float, seed: int | None = 0) -> np.ndarray:
    """An excitation from a file or a short text (:func:`excitation_from_spec`).

    An existing file is read as: ``.npy``; a run log (a first line with names) whose ``e``
    column is taken; else comma-separated numbers. Anything else is a text form.

    Raises
    ------
    ValueError
        A one-line reason: an unreadable file, an unknown form, a bad value.
    """
    import io
    from pathlib import Path

    from ballbeam.models.files import InputFileError, read_bytes

    p = Path(text)
    if p.exists():
        try:
            raw = read_bytes(p, "excitation")    # a regular file, at most 256 MiB (models/files.py)
        except InputFileError as exc:
            raise ValueError(str(exc)) from None
        try:
            if p.suffix == ".npy":
                return np.load(io.BytesIO(raw), allow_pickle=False).astype(float).ravel()
            first = raw.split(b"\n", 1)[0].decode("utf-8")
            if any(c.isalpha() for c in first.replace("e-", "").replace("e+", "")):
                from ballbeam.models.runlog import read_log
                _, d = read_log(p, require=("e",))
                return d["e"]
            return np.loadtxt(io.StringIO(raw.decode("utf-8")), delimiter=",", ndmin=1).astype(float).ravel()
        except (ValueError, OSError) as exc:
            raise ValueError(f"{p}: cannot read the excitation ({exc})") from None
    try:
        return excitation_from_spec(text, n, dt_s, seed)
    except ValueError as exc:
        raise ValueError(f"excitation {text!r}: {exc}") from None
