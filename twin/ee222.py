"""The EE222/ME237 ball-and-beam benchmark (UC Berkeley, HybridRobotics/ball-and-beam-project) as a
scenario on a lever-arm twin: its reference and its score, a metric of a run of
:func:`ballbeam.twin.sim.simulate` (the one closed-loop step) on the lever-arm plant.

- reference (get_ref_traj.m:10-18): ``0.04 sin(2 pi t / 10)`` m for 90 s (get_controller_score.m:8);
- score (get_controller_score.m:12-28): 1800 x the time-mean squared tracking error
  + 5 x the time-mean squared input + 10 if, after 1 s, |ball| >= 0.19 m or |theta| >= 60 deg.
"""

from __future__ import annotations

import math

import numpy as np

from .scenario import Reference, Scenario

__all__ = ["EE222_REFERENCE", "EE222_DURATION_S", "ee222_scenario", "ee222_score", "ee222_metrics"]

EE222_REFERENCE = Reference(kind="sine", amplitude=0.04, period_s=10.0)     # get_ref_traj.m:10-16
EE222_DURATION_S = 90.0                                                       # get_controller_score.m:8
_W_TRACK, _W_INPUT, _W_SAFETY = 1800.0, 5.0, 10.0                            # get_controller_score.m:19-21
_SAFE_BALL_M, _SAFE_THETA_RAD, _SAFE_AFTER_S = 0.19, math.radians(60.0), 1.0  # get_controller_score.m:16-17


def ee222_scenario() -> Scenario:
    return Scenario(duration_s=EE222_DURATION_S, reference=EE222_REFERENCE)


def ee222_score(t, p, theta, p_ref, u) -> dict:
    """The EE222 score of a run (samples evenly spaced, each held for one period).

    ``ee222_complete`` says whether the run covers the course's 90 s. A shorter run is incomplete: it has
    no ``ee222_score`` (the course scores 90 s), only its tracking and energy costs, the time means over
    the run's own length.
    """
    t, p, theta, p_ref, u = (np.asarray(a, float) for a in (t, p, theta, p_ref, u))
    if not (t.shape == p.shape == theta.shape == p_ref.shape == u.shape):
        raise ValueError("ee222_score: the series differ in length")
    dt = t[1] - t[0]
    span = t[-1] - t[0]
    tracking = float(np.sum((p - p_ref) ** 2) * dt / span)
    control = float(np.sum(u ** 2) * dt / span)
    late = t > _SAFE_AFTER_S
    unsafe = bool(np.any(np.abs(p[late]) >= _SAFE_BALL_M) or np.any(np.abs(theta[late]) >= _SAFE_THETA_RAD))
    complete = bool(t[-1] + dt >= EE222_DURATION_S - 1e-9)     # each sample holds for dt: n samples cover n dt
    out = {"ee222_complete": complete}
    if complete:
        out["ee222_score"] = _W_TRACK * tracking + _W_INPUT * control + _W_SAFETY * unsafe
    out.update({"ee222_tracking_cost": _W_TRACK * tracking, "ee222_energy_cost": _W_INPUT * control,
                "ee222_safety_violation": unsafe})
    return out


def ee222_metrics(run) -> dict:
    """The EE222 score of a run of :func:`ballbeam.twin.sim.simulate` on a lever-arm twin (true ball
    position and servo angle, the motor voltage), plus the largest beam angle; a run whose ball
    left the beam scores ``inf`` whatever its length, as EE222's ends there (its ode event,
    run_matlab_ball_and_beam.m:54-58); a shorter run that kept the ball is incomplete (:func:`ee222_score`)."""
    d = run.data
    m = ee222_score(d["t"], d["x_true"], d["theta_true"], d["reference"], d["u"])
    m["rms_error_m"] = float(np.sqrt(np.mean((d["x_true"] - d["reference"]) ** 2)))
    if run.left_beam:
        m["ee222_score"] = math.inf
    if "alpha" in d:
        m["max_abs_alpha_rad"] = float(np.max(np.abs(d["alpha"])))
    return m
