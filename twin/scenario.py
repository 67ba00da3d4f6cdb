"""Scenarios: reference profile, initial ball position, a push on the ball, duration.

A scenario is plain data, checked against the rig spec before anything runs: a reference
beyond the beam's travel, a negative duration or a push that makes no sense raise
:class:`ScenarioError` with one line saying what is wrong.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from ballbeam.models.spec import RigSpec

__all__ = ["ScenarioError", "Reference", "Push", "Scenario"]


class ScenarioError(ValueError):
    """An impossible scenario."""


@dataclass(frozen=True)
class Reference:
    """A reference profile for the ball position (m).

    kind
        ``step``: ``offset`` until ``start_s``, then ``amplitude``.
        ``square``: ``offset +- amplitude``, period ``period_s``, starting high at ``start_s``.
        ``ramp``: from ``offset`` at ``start_s`` to ``amplitude`` at ``start_s + period_s``.
        ``sine``: ``offset + amplitude sin(2 pi (t - start_s) / period_s)``.
    """

    kind: Literal["step", "square", "ramp", "sine"] = "step"
    amplitude: float = 0.2
    offset: float = 0.0
    start_s: float = 0.0
    period_s: float = 10.0

    def extremes(self) -> tuple[float, float]:
        if self.kind in ("square", "sine"):
            return self.offset - abs(self.amplitude), self.offset + abs(self.amplitude)
        return min(self.offset, self.amplitude), max(self.offset, self.amplitude)

    def sample(self, t: np.ndarray) -> np.ndarray:
        """The reference at times ``t`` (s)."""
        t = np.asarray(t, dtype=float)
        tau = t - self.start_s
        if self.kind == "step":
            return np.where(tau >= 0, self.amplitude, self.offset)
        if self.kind == "square":
            phase = np.mod(tau, self.period_s) / self.period_s
            wave = np.where(phase < 0.5, 1.0, -1.0)
            return np.where(tau >= 0, self.offset + self.amplitude * wave, self.offset)
        if self.kind == "ramp":
            f = np.clip(tau / self.period_s, 0.0, 1.0)
            return self.offset + f * (self.amplitude - self.offset)
        if self.kind == "sine":
            return np.where(tau >= 0, self.offset + self.amplitude * np.sin(2 * np.pi * tau / self.period_s),
                            self.offset)
        raise ScenarioError(f"unknown reference kind {self.kind!r} (step, square, ramp, sine)")


@dataclass(frozen=True)
class Push:
    """A push on the ball along the beam: ``force_N`` for ``duration_s`` from ``time_s``."""

    time_s: float = 5.0
    force_N: float = 0.1
    duration_s: float = 0.05


@dataclass(frozen=True)
class Scenario:
    """What to run: reference, initial state, disturbance, duration (SI units)."""

    duration_s: float = 20.0
    reference: Reference = field(default_factory=Reference)
    x0_m: float = 0.0
    theta0_rad: float = 0.0
    push: Push | None = None
    excitation_V: np.ndarray | None = field(default=None, compare=False, repr=False)

    def validate(self, spec: RigSpec, dt_s: float) -> None:
        """Raise :class:`ScenarioError` if this scenario cannot run on the rig of ``spec``."""
        travel = spec.limits.ball_travel_m
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ScenarioError(f"duration must be positive, got {self.duration_s} s")
        if self.duration_s > 3600:
            raise ScenarioError(f"duration {self.duration_s} s is longer than an hour")
        if not (math.isfinite(dt_s) and 0 < dt_s <= self.duration_s):
            raise ScenarioError(f"sample time must be positive and below the duration, got {dt_s} s")
        r = self.reference
        if r.kind not in ("step", "square", "ramp", "sine"):
            raise ScenarioError(f"unknown reference kind {r.kind!r} (step, square, ramp, sine)")
        for v in (r.amplitude, r.offset, r.start_s, r.period_s):
            if not math.isfinite(v):
                raise ScenarioError("reference parameters must be finite")
        lo, hi = r.extremes()
        if lo <= -travel or hi >= travel:
            raise ScenarioError(f"reference reaches {lo if lo <= -travel else hi:+.3f} m, beyond the beam's "
                                f"travel of +-{travel} m")
        if r.kind != "step" and not r.period_s > 0:
            raise ScenarioError(f"reference period must be positive, got {r.period_s} s")
        if not abs(self.x0_m) < travel:
            raise ScenarioError(f"initial ball position {self.x0_m} m is beyond the travel of +-{travel} m")
        lim = spec.measured_angle_limit_rad      # the beam's, or on a lever-arm rig the servo's (theta)
        if not abs(self.theta0_rad) < lim:
            raise ScenarioError(f"initial angle theta {self.theta0_rad} rad is beyond +-{lim:.4f} rad")
        if self.push is not None:
            p = self.push
            if not (math.isfinite(p.force_N) and math.isfinite(p.time_s) and math.isfinite(p.duration_s)):
                raise ScenarioError("push parameters must be finite")
            if not (0 <= p.time_s < self.duration_s):
                raise ScenarioError(f"push at {p.time_s} s is outside the run (0 to {self.duration_s} s)")
            if not p.duration_s > 0:
                raise ScenarioError(f"push duration must be positive, got {p.duration_s} s")
            if abs(p.force_N) > 5.0:
                raise ScenarioError(f"a push of {p.force_N} N is more than a finger gives (5 N at most)")
        if self.excitation_V is not None:
            e = np.asarray(self.excitation_V, dtype=float)
            if e.ndim != 1 or not np.all(np.isfinite(e)):
                raise ScenarioError("excitation must be a finite 1-D array of volts")

    def n_samples(self, dt_s: float) -> int:
        return int(round(self.duration_s / dt_s))
