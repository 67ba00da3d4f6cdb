"""No silent wrong answer: the checks that flag an identification result not to be trusted.

Every method's result goes through these; each flag is one sentence in ``result.warnings`` (and the
CLI prints it on stderr). The thresholds are module constants, named where they are used:

* the fit: a free-run (grey, structured, black) or held-out 10-step (ball) fit under
  :data:`FIT_WARN_PCT`; a ball model that does not predict the held-out part better than the same
  predictor without the beam angle by :data:`BASELINE_MARGIN_PCT`;
* physical ranges: a rolling factor outside :data:`ROLLING_FACTOR_RANGE` (a solid ball rolling on
  anything is 1.4 or more, on rails or in a groove up to about 3: 1-5 leaves room), an inertia,
  ``K/R`` or damping more than :data:`SPEC_FACTOR` times off the spec's (orders of magnitude, not the
  percent a real rig differs by), a negative inertia or gain;
* conditioning: a parameter whose standard error is over :data:`REL_SE_WARN` of its value, a
  correlation between two estimates over :data:`CORRELATION_WARN` in magnitude;
* the log: sampled too slowly for the model's fastest dynamics (the beam's pole above half the
  Nyquist frequency), too short (fewer than :data:`MIN_FIT_SAMPLES` to fit), an input that barely
  moves, a held-out part whose motion is at the noise level;
* the ball's innovations: not white (a lag-1..10 autocorrelation over :data:`WHITENESS_WARN`), the
  estimates on thirds of the log spreading more than :data:`SPREAD_FACTOR` times their standard
  error allows, and the ball at rest where the model says it rolls (static friction).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["FIT_WARN_PCT", "ROLLING_FACTOR_RANGE", "SPEC_FACTOR", "REL_SE_WARN", "grey_warnings", "entry_warnings",
           "log_warnings", "ball_warnings", "fit_warnings"]

FIT_WARN_PCT = 50.0
BASELINE_MARGIN_PCT = 5.0
ROLLING_FACTOR_RANGE = (1.0, 5.0)
SPEC_FACTOR = 10.0
REL_SE_WARN = 0.5
BALL_REL_SE_WARN = 0.2
CORRELATION_WARN = 0.995
MIN_FIT_SAMPLES = 100
WHITENESS_WARN = 0.3
SPREAD_FACTOR = 3.0
#: the beam's pole must lie below this fraction of the Nyquist frequency to be in the log
NYQUIST_FRACTION = 0.5


def _pct(v) -> str:
    return "nan" if v is None or not math.isfinite(v) else f"{v:.1f} %"


def fit_warnings(fit: dict, kind: str) -> list[str]:
    out = []
    for k in ("x", "theta"):
        v = fit.get(k)
        if v is None or not math.isfinite(v):
            out.append(f"the {kind} of {k} diverges (it leaves the beam or is not finite): the model does not "
                       f"reproduce the log")
        elif v < FIT_WARN_PCT:
            out.append(f"the {kind} fits {k} at {_pct(v)}, under {FIT_WARN_PCT:.0f} %: the model does not reproduce "
                       f"the log")
    return out


def _rolling_factor_warning(rf: float, what: str) -> list[str]:
    lo, hi = ROLLING_FACTOR_RANGE
    if not math.isfinite(rf) or not lo <= rf <= hi:
        return [f"{what}: rolling factor {rf:.4g} outside the physical range {lo:g}-{hi:g} (a solid ball rolling is "
                f"1.4 or more): not a ball rolling on a beam"]
    return []


def entry_warnings(A, B, spec) -> list[str]:
    """The physical ranges of a linear model's entries (structured and black box)."""
    from .blocks import _spec_constants
    c = _spec_constants(spec)
    out = []
    a12, a30, a33, b3 = float(A[1, 2]), float(A[3, 0]), float(A[3, 3]), float(B[3, 0] if np.ndim(B) == 2 else B[3])
    rf = c["g"] / a12 if a12 != 0 else math.inf
    out += _rolling_factor_warning(rf, "A[1,2]")
    J_spec = spec.inertia_total_kg_m2
    if a30 > 0:
        J = c["M"] * c["g"] / a30
        if not J_spec / SPEC_FACTOR <= J <= J_spec * SPEC_FACTOR:
            out.append(f"A[3,0]: the inertia it implies, M g / A[3,0] = {J:.3g} kg m^2, is more than {SPEC_FACTOR:g}x off "
                       f"the spec's {J_spec:.3g}")
    else:
        out.append(f"A[3,0] = {a30:.4g} <= 0: the ball's weight would not tilt the beam its way (physically M g / J_bm > 0)")
    if b3 <= 0:
        out.append(f"B[3] = {b3:.4g} <= 0: the voltage would turn the beam the wrong way (physically (K/R) / J_bm > 0)")
    if a33 >= 0:
        out.append(f"A[3,3] = {a33:.4g} >= 0: no damping of the beam (physically -((K/R) Ke + b) / J_bm < 0)")
    return out


def grey_warnings(params: dict, stderr: dict, spec, free) -> list[str]:
    """The grey box's physical ranges against the spec, and its poorly determined parameters."""
    from .blocks import _nominal_grey
    nominal = _nominal_grey(spec)
    out = _rolling_factor_warning(params.get("rolling_factor", math.nan), "grey box")
    for k, what in (("J_bm_kg_m2", "J_bm"), ("K_over_R_N_m_per_V", "K/R")):
        v, ref = params.get(k), nominal[k]
        if v is None:
            continue
        if not v > 0:
            out.append(f"grey box: {what} = {v:.4g} is not positive")
        elif not ref / SPEC_FACTOR <= v <= ref * SPEC_FACTOR:
            out.append(f"grey box: {what} = {v:.4g} is more than {SPEC_FACTOR:g}x off the spec's {ref:.4g}")
    b = params.get("damping_N_m_s_per_rad")
    if b is not None and b < 0:
        out.append(f"grey box: the damping {b:.4g} N m s/rad is negative")
    for k in free:
        v, se = params.get(k), stderr.get(k)
        if v is None or se is None or k == "coupling_length_m":
            continue
        if not math.isfinite(se) or (v != 0 and se > REL_SE_WARN * abs(v)):
            out.append(f"grey box: {k} = {v:.4g} +- {se:.2g} is not determined by this log (standard error over "
                       f"{REL_SE_WARN:.0%} of it); fix it (--fix) or excite the plant more")
    return out


def log_warnings(dt_s: float, n: int, spec, method: str) -> list[str]:
    """Whether a log is fast enough for the whole plant's model (grey, structured, black)."""
    from .blocks import _nominal_grey, grey_entries
    out = []
    if method != "ball" and getattr(spec, "layout", "direct") == "direct":
        ent = grey_entries(_nominal_grey(spec), spec)
        pole_Hz = abs(ent["A[3,3]"]) / (2 * math.pi)
        nyq = 0.5 / dt_s
        if pole_Hz > NYQUIST_FRACTION * nyq:
            out.append(f"the log's {1 / dt_s:.4g} Hz sampling (Nyquist {nyq:.3g} Hz) is too slow for the beam's dynamics "
                       f"(its pole near {pole_Hz:.3g} Hz in the spec): the beam row cannot be identified from it; "
                       f"--method ball needs the ball's time scale only")
    return out


def _segment_spread(res, t, x, alpha, options, refit) -> str | None:
    """Fit the ball gain on thirds of the estimation part (``refit(t, x, alpha, options)``, the ball row's own
    fit without its checks); a spread over SPREAD_FACTOR times what the standard error allows says the errors
    are not credible."""
    from dataclasses import replace

    from .errors import IdentificationError
    n = res.n_estimation
    if n < 3 * MIN_FIT_SAMPLES:
        return None
    ks = []
    opts = replace(options, validate_fraction=0.0, position_term="on" if res.details.get("position_term_used") else "off")
    for i in range(3):
        sl = slice(i * n // 3, (i + 1) * n // 3)
        try:
            r = refit(t[sl], x[sl], alpha[sl], opts)
        except IdentificationError:
            return None
        ks.append(r.ball_gain)
    se = res.stderr.get("ball_gain_m_s2_per_rad", math.nan)
    spread = float(np.std(ks, ddof=1))
    res.details["segment_ball_gains"] = ks
    res.details["segment_spread_m_s2_per_rad"] = spread
    expected = se * math.sqrt(3.0)          # a third of the data: sqrt(3) times the error of the whole
    res.details["segment_spread_expected_m_s2_per_rad"] = expected
    if math.isfinite(expected) and spread > SPREAD_FACTOR * expected:
        return (f"the ball gain fitted on thirds of the log spreads {spread:.3g} m/s^2/rad (values "
                f"{', '.join(f'{k:.3g}' for k in ks)}), {spread / expected:.1f}x what its standard error allows: "
                f"the standard error is not credible (the model misses something the log holds)")
    return None


def _stiction(res, t, x, alpha) -> str | None:
    """The ball at rest (its position within the noise over a second) while the model's drive
    ``k sin(alpha - alpha0)`` would roll it: static friction the model does not have."""
    p = res.parameters
    dt = res.dt_s
    w = max(3, int(round(1.0 / dt)))
    if len(x) < 2 * w:
        return None
    noise = max(res.details.get("innovation_std_m", 0.0), 1e-9)
    k, a0 = p["ball_gain_m_s2_per_rad"], p["angle_offset_rad"]
    drive = k * np.sin(alpha - a0)
    worst, at = 0.0, None
    for i in range(0, len(x) - w, max(1, w // 2)):
        seg = x[i:i + w]
        if np.ptp(seg) <= 4 * noise:
            d = float(np.min(np.abs(drive[i:i + w])))
            # over the window the drive would have moved the ball 0.5 d T^2; at rest it did not
            if 0.5 * d * (w * dt) ** 2 > 20 * noise and d > worst:
                worst, at = d, float(t[i])
    if at is None:
        return None
    eq = math.degrees(math.asin(min(1.0, worst / abs(k)))) if k else math.nan
    res.details["stiction_drive_m_s2"] = worst
    return (f"the ball rests (t = {at:.3g} s, for 1 s) where the model's drive k sin(alpha - alpha0) is "
            f"{worst:.3g} m/s^2 ({eq:.2g} deg of tilt): static friction the model does not have; its predictions "
            f"fail where the ball sticks")


def ball_warnings(res, t, x, alpha, g, options, refit) -> list[str]:
    out = []
    p, se = res.parameters, res.stderr
    k = p["ball_gain_m_s2_per_rad"]
    sk = se.get("ball_gain_m_s2_per_rad", math.nan)
    p10 = res.prediction_fit_pct.get("10", math.nan)
    b10 = res.baseline_fit_pct.get("10", math.nan)
    where = "held-out" if res.n_validation else "identification-data"
    if not math.isfinite(p10) or p10 < FIT_WARN_PCT:
        out.append(f"the {where} 10-step prediction fit is {_pct(p10)}, under {FIT_WARN_PCT:.0f} %: the model does not "
                   f"predict the ball")
    if math.isfinite(p10) and math.isfinite(b10) and p10 < b10 + BASELINE_MARGIN_PCT:
        out.append(f"the model predicts the {where} part 10 steps ahead at {_pct(p10)}, not {BASELINE_MARGIN_PCT:g} "
                   f"points better than a ball that ignores the beam angle ({_pct(b10)}): there the angle adds "
                   f"nothing to the prediction")
    if k <= 0:
        out.append(f"the ball gain {k:.4g} m/s^2/rad is not positive: the ball would roll uphill (check the angle's "
                   f"sign and units: --scale beam_angle=deg for degrees)")
    else:
        out += _rolling_factor_warning(g / k, "ball")
    if not math.isfinite(sk) or (k != 0 and sk > BALL_REL_SE_WARN * abs(k)):
        out.append(f"the ball gain {k:.4g} +- {sk:.2g} m/s^2/rad is not determined by this log (standard error over "
                   f"{BALL_REL_SE_WARN:.0%} of it): the angle does not move enough, or the log is too short")
    corr = res.details.get("correlation", {})
    for pair, r in corr.items():
        if abs(r) > CORRELATION_WARN and "ball_gain" in pair:
            out.append(f"the estimates {pair.replace('|', ' and ')} are {r:+.3f} correlated: the log does not tell "
                       f"them apart")
    if res.n_estimation < MIN_FIT_SAMPLES:
        out.append(f"only {res.n_estimation} samples to fit (under {MIN_FIT_SAMPLES}): too short a log for credible "
                   f"errors")
    q = _angle_quantum(alpha)
    if np.std(alpha[:res.n_estimation]) < 10 * q:
        out.append(f"the beam angle barely moves (std {np.degrees(np.std(alpha[:res.n_estimation])):.3g} deg, "
                   f"{np.std(alpha[:res.n_estimation]) / q:.1f} of its quantisation steps): no information about the ball")
    if res.n_validation:
        noise = res.details.get("innovation_std_m", 0.0)
        xv = x[res.n_estimation:]
        if np.std(xv) < 3 * noise:
            out.append(f"the held-out part barely moves (std {1e3 * np.std(xv):.3g} mm, {np.std(xv) / noise:.1f}x the "
                       f"prediction noise): its fit says little; hold out a part where the ball moves "
                       f"(--validate-fraction)")
    ac = res.details.get("innovation_autocorrelation_lag1_10", [])
    if ac and max(abs(a) for a in ac) > WHITENESS_WARN:
        j = int(np.argmax(np.abs(ac)))
        out.append(f"the prediction errors are not white (autocorrelation {ac[j]:+.2f} at lag {j + 1}): the model misses "
                   f"dynamics the log holds, and the standard errors are optimistic")
    tau = p.get("delay_s", 0.0)
    if options.delay and abs(tau) > 0.99 * options.max_delay_s:
        out.append(f"the delay {tau:.3g} s is at its bound ({options.max_delay_s:g} s): the angle and the position may "
                   f"not be from the same clock")
    if abs(p.get("angle_offset_rad", 0.0)) > math.radians(5):
        out.append(f"the angle offset {math.degrees(p['angle_offset_rad']):.3g} deg is over 5 deg: the angle is not "
                   f"zero at level, or not the beam's")
    msg = _segment_spread(res, t, x, alpha, options, refit)
    if msg:
        out.append(msg)
    msg = _stiction(res, t, x, alpha)
    if msg:
        out.append(msg)
    return out


def _angle_quantum(alpha) -> float:
    d = np.abs(np.diff(np.unique(np.asarray(alpha, float))))
    d = d[d > 0]
    return float(d.min()) if len(d) else 1e-9
