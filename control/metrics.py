"""Metrics of a run: per-step settling, rise and overshoot, or tracking figures; tilt, voltage, saturation.

Reference kind (:func:`reference_kind`)
    A reference that only jumps (a step, a square wave: every change is a single sample's, the value held
    in between) is cut into steps, with the step figures below. A reference that moves over consecutive
    samples (a sine, a ramp, any other profile) has no steps to settle: it gets the tracking figures of
    :mod:`ballbeam.control.tracking` instead (the error after a settling window, the lag, and for a sine the
    gain and phase at its frequency). A figure that does not apply to the kind is absent from the result,
    never 0 or NaN.

Steps
    The reference is cut into steps where it changes value (:func:`reference_steps`). A run
    whose ball does not start at the first reference value has a first step from the initial
    position ``x[0]`` to that value. A square wave is one step per edge. Each step lasts until
    the next one (or the end of the run). A step of size zero (a zero reference with the ball at
    0, or a repeated value) has no settling, rise or overshoot: they are ``None``, never 0 s.

Settling (:func:`settling_time`)
    The time from the step until the ball last enters the band of ``p`` % of the step's size
    around the reference, provided it then stays in the band for at least the hold time until
    the step ends: :data:`HOLD_S`, 1 s (5 % of the usual 20 s run, and a fifth of the
    thesis designs' 5-6 s settling times). A ball that is not seen to stay in the band that
    long is not settled (``None``): a 20 s run
    that enters the band at 19.99 s is not settled. ``settling_time_80_s`` is the 20 % band
    (the response stays within 80 % of the way there), the figure the thesis quotes for its
    experiments (Sec. 4.5.2.2).

Rise time
    10 % to 90 % of the step, from the first sample at or beyond 10 % to the first at or beyond
    90 %; ``None`` if 90 % is never reached.

Overshoot
    The largest excursion beyond the new reference, in % of the step's size (0 if none).

Steady-state error
    The mean of ``x - reference`` over the last ``tail_s`` of the step (or the last quarter of
    the step when that is shorter, and at least its last sample), the rest of the step being transient.

Run summary (:func:`run_metrics`)
    With one step, its figures. With several (a square wave), the worst over the steps: the
    longest settling and rise times (``None`` if any step does not settle or rise), the largest
    overshoot and the largest-magnitude steady-state error; ``step_count`` and
    ``steps_settled_5`` count the steps and those that settle to 5 %. ``run_metrics(...,
    per_step=True)`` adds ``steps``, one dict per step, and :func:`step_summary` gives the
    median, minimum and maximum of each per-step figure.

Whole run (every kind)
    ``tilt_min_deg``, ``tilt_max_deg``, ``tilt_range_deg``, ``rms_voltage_V``, ``peak_voltage_V``,
    ``saturation_time_s`` (time at the voltage limit) and ``left_beam``.

:data:`WORST` says which extreme of each metric is the bad one (e.g. the *minimum* of
``tilt_min_deg``), for summaries over many runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .tracking import SETTLE_S, TRACKING_METRIC_NAMES, tracking_metrics

__all__ = ["run_metrics", "settling_time", "rise_time", "reference_steps", "reference_kind", "step_metrics",
           "step_summary", "Step", "METRIC_NAMES", "STEP_METRIC_NAMES", "TRACKING_METRIC_NAMES", "WORST", "HOLD_S"]

#: How long (s) the ball must stay in the band, before its step ends, to count as settled.
HOLD_S = 1.0

#: The metrics of a run whose reference is steps (:func:`reference_kind`), in order.
METRIC_NAMES = (
    "settling_time_2_s", "settling_time_5_s", "settling_time_80_s", "rise_time_s", "overshoot_percent",
    "steady_state_error_m", "tilt_min_deg", "tilt_max_deg", "tilt_range_deg", "rms_voltage_V",
    "peak_voltage_V", "saturation_time_s", "left_beam", "step_count", "steps_settled_5",
)
#: Those of them that only a step reference has.
STEP_METRIC_NAMES = ("settling_time_2_s", "settling_time_5_s", "settling_time_80_s", "rise_time_s",
                     "overshoot_percent", "steady_state_error_m", "step_count", "steps_settled_5")

#: The bad extreme of each metric over many runs: "max" (larger is worse), "min" (smaller is
#: worse), "abs" (larger magnitude is worse, sign kept), "count" (neither).
WORST = {
    "settling_time_2_s": "max", "settling_time_5_s": "max", "settling_time_80_s": "max", "rise_time_s": "max",
    "overshoot_percent": "max", "steady_state_error_m": "abs", "tilt_min_deg": "min", "tilt_max_deg": "max",
    "tilt_range_deg": "max", "rms_voltage_V": "max", "peak_voltage_V": "max", "saturation_time_s": "max",
    "step_count": "count", "steps_settled_5": "min",
    "tracking_rms_error_m": "max", "tracking_max_error_m": "max", "tracking_lag_s": "abs",
}

_BANDS = {"settling_time_2_s": 0.02, "settling_time_5_s": 0.05, "settling_time_80_s": 0.20}


@dataclass(frozen=True)
class Step:
    """One step of the reference: samples ``start`` to ``stop`` (exclusive), ``before`` to ``after`` (m)."""

    start: int
    stop: int
    before: float
    after: float

    @property
    def size(self) -> float:
        return self.after - self.before


def _dt(t: np.ndarray) -> float:
    return float(np.median(np.diff(t))) if t.size > 1 else 0.0


def reference_steps(x, reference) -> list[Step]:
    """The steps of a run: one per change of the reference, and a first one from ``x[0]``."""
    x, reference = np.asarray(x, dtype=float), np.asarray(reference, dtype=float)
    changes = (np.flatnonzero(np.abs(np.diff(reference)) > 1e-12) + 1).tolist()
    starts = [0] + changes
    stops = changes + [reference.size]
    steps = []
    for k, (a, b) in enumerate(zip(starts, stops)):
        before = float(x[0]) if k == 0 else float(reference[a - 1])
        steps.append(Step(a, b, before, float(reference[a])))
    return steps


def reference_kind(reference) -> str:
    """``"steps"`` when the reference only jumps (no two consecutive samples both change), else ``"continuous"``."""
    r = np.asarray(reference, dtype=float)
    changed = np.abs(np.diff(r)) > 1e-12
    return "continuous" if bool(np.any(changed[1:] & changed[:-1])) else "steps"


def _settle(t, x, reference, step: Step, band_fraction: float, hold_s: float, dt: float) -> float | None:
    size = abs(step.size)
    if size == 0:
        return None
    err = np.abs(x[step.start:step.stop] - reference[step.start:step.stop])
    outside = np.flatnonzero(err > band_fraction * size)
    first_in = 0 if outside.size == 0 else int(outside[-1]) + 1
    end_s = float(t[step.stop - 1]) + dt            # the step lasts to the next sample after its last
    if first_in >= err.size or end_s - float(t[step.start + first_in]) < hold_s - 1e-9:
        return None
    return float(t[step.start + first_in] - t[step.start])


def settling_time(t, x, reference, band_fraction: float, *, hold_s: float = HOLD_S) -> float | None:
    """Settling time (s) of the last step of the reference (see the module's definition).

    With a constant reference the step is from the initial position to the reference.
    ``None`` for a step of size zero, or when the ball is not within the band for ``hold_s``
    before the run ends.
    """
    t, x, reference = (np.asarray(a, dtype=float) for a in (t, x, reference))
    return _settle(t, x, reference, reference_steps(x, reference)[-1], band_fraction, hold_s, _dt(t))


def rise_time(t, x, step: Step) -> float | None:
    """10-90 % rise time (s) of ``step`` (``None`` for a zero step or one that never reaches 90 %)."""
    t, x = np.asarray(t, dtype=float), np.asarray(x, dtype=float)
    if step.size == 0:
        return None
    frac = (x[step.start:step.stop] - step.before) / step.size
    lo, hi = np.flatnonzero(frac >= 0.1), np.flatnonzero(frac >= 0.9)
    if hi.size == 0:
        return None
    return float(t[step.start + hi[0]] - t[step.start + lo[0]])


def step_metrics(t, reference, x, *, hold_s: float = HOLD_S, tail_s: float = 2.0) -> list[dict]:
    """One dict per step: its time, size, settling (2, 5, 20 %), rise time, overshoot, steady-state error."""
    t, reference, x = (np.asarray(a, dtype=float) for a in (t, reference, x))
    dt = _dt(t)
    out = []
    for s in reference_steps(x, reference):
        seg, ref = x[s.start:s.stop], reference[s.start:s.stop]
        ts = t[s.start:s.stop]
        tail = ts >= ts[-1] + dt - min(tail_s, 0.25 * (ts[-1] + dt - ts[0]))
        tail[-1] = True                              # a step of one sample still has its last one
        m = {"t_s": float(ts[0]), "before_m": s.before, "after_m": s.after, "size_m": s.size}
        for k, band in _BANDS.items():
            m[k] = _settle(t, x, reference, s, band, hold_s, dt)
        m["rise_time_s"] = rise_time(t, x, s)
        if s.size != 0:
            peak = (seg.max() - s.after) if s.size > 0 else (s.after - seg.min())
            m["overshoot_percent"] = max(0.0, float(peak / abs(s.size) * 100.0))
        else:
            m["overshoot_percent"] = None
        m["steady_state_error_m"] = float(np.mean(seg[tail] - ref[tail]))
        out.append(m)
    return out


_STEP_KEYS = ("settling_time_2_s", "settling_time_5_s", "settling_time_80_s", "rise_time_s", "overshoot_percent",
              "steady_state_error_m")


def step_summary(steps: list[dict]) -> dict:
    """Median, minimum and maximum of each per-step figure over the steps where it is defined,
    and how many steps define it."""
    out = {}
    for k in _STEP_KEYS:
        v = np.array([s[k] for s in steps if s[k] is not None], dtype=float)
        out[k] = {"n": int(v.size), "of": len(steps)}
        if v.size:
            out[k].update(median=float(np.median(v)), min=float(v.min()), max=float(v.max()))
    return out


def _worst(values: list, how: str):
    if any(v is None for v in values) or not values:
        return None
    if how == "abs":
        return max(values, key=abs)
    return max(values)


def run_metrics(t, reference, x, theta, u, *, voltage_limit_V: float, travel_m: float,
                left_beam: bool | None = None, tail_s: float = 2.0, hold_s: float = HOLD_S,
                per_step: bool = False, settle_s: float = SETTLE_S) -> dict:
    """The metrics of a run as one dict (SI units; angles in degrees where the name says so).

    Parameters
    ----------
    t, reference, x, theta, u : arrays
        Time (s), reference (m), ball position (m), beam angle (rad), motor voltage (V).
    voltage_limit_V : float
        The controller's limit: samples at it count as saturated.
    travel_m : float
        Ball travel limit; reaching it counts as leaving the beam.
    left_beam : bool, optional
        The plant's own flag (the end stops); or-ed with the travel check.
    tail_s : float
        Length of the end of each step over which its steady-state error is averaged.
    hold_s : float
        How long the ball must stay in the band before its step ends to count as settled.
    per_step : bool
        Add ``steps``: the list of :func:`step_metrics` (a step reference only).
    settle_s : float
        A continuous reference's start-up window, left out of its tracking figures.

    A step reference: the step figures of the one step, or the worst over the steps of a run with
    several (module docstring); those of a zero-size step are ``None``. A continuous reference: the
    tracking figures of :func:`~ballbeam.control.tracking.tracking_metrics` instead, and none of the
    step figures. The whole-run figures in both cases.
    """
    t, reference, x, theta, u = (np.asarray(a, dtype=float) for a in (t, reference, x, theta, u))
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0
    if reference_kind(reference) == "steps":
        steps = step_metrics(t, reference, x, hold_s=hold_s, tail_s=tail_s)
        out = _step_figures(steps)
        if per_step:
            out["steps"] = steps
    else:
        out = tracking_metrics(t, reference, x, settle_s=settle_s)
    deg = np.degrees(theta)
    sat = np.abs(u) >= voltage_limit_V * (1 - 1e-9)
    off = bool(np.any(np.abs(x) >= travel_m)) or bool(left_beam)
    out.update({
        "tilt_min_deg": float(deg.min()),
        "tilt_max_deg": float(deg.max()),
        "tilt_range_deg": float(deg.max() - deg.min()),
        "rms_voltage_V": float(math.sqrt(np.mean(u * u))),
        "peak_voltage_V": float(np.abs(u).max()),
        "saturation_time_s": float(np.count_nonzero(sat) * dt),
        "left_beam": off,
    })
    for k in ("step_count", "steps_settled_5", "steps"):     # in METRIC_NAMES' order, the per-step list last
        if k in out:
            out[k] = out.pop(k)
    return out


def _step_figures(steps: list[dict]) -> dict:
    real = [s for s in steps if s["size_m"] != 0]
    out: dict = {}
    for k in _STEP_KEYS:
        if k == "steady_state_error_m":
            # defined for a zero step too: it is where the ball rests against where it should
            out[k] = _worst([s[k] for s in (real or steps)], "abs")
        else:
            out[k] = _worst([s[k] for s in real], WORST[k]) if real else None
    out["step_count"] = len(real)
    out["steps_settled_5"] = sum(s["settling_time_5_s"] is not None for s in real)
    return out
