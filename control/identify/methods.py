"""The identification methods (grey, structured, black) and :func:`identify`."""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any, Mapping

import numpy as np
from scipy import signal

from .blocks import (_BlockProblem, _fit_block, _nominal_grey, _parse_entry, _physical_AB, _set_entries,
                     _spec_constants, grey_entries)
from .chain import LoopChain
from .data import GREY_PARAMETERS, IdData, IdentificationError, ball_direction as _ball_direction, fit_percent, prepare_data
from .friction import BEAM_FRICTION_PARAMETERS, FRICTION_PARAMETERS, fit_beam_friction, nominal_friction
from .result import IdentificationResult
from .simulation import _fit
from .subspace import _d2c, _to_physical, moesp

__all__ = ["identify"]


# --------------------------------------------------------------------------------------
# the three methods
# --------------------------------------------------------------------------------------
def _entry_names_free() -> list[str]:
    return [f"A[{i},{j}]" for i in (1, 3) for j in range(4)] + ["B[1]", "B[3]"]


def _block_names(names, block) -> list[str]:
    rows = (0, 1) if block == 0 else (2, 3)
    return [k for k in names if _parse_entry(k)[0] in rows]


def _block_noise(noise: str, block: int) -> str:
    """The disturbance model of a block: "auto" is output error for the ball, ARMAX for the beam."""
    if noise == "auto":
        return "oe" if block == 0 else "armax"
    return noise


def _fit_entries(data: IdData, A0, B0, names, noise, skip, starts=None) -> tuple[dict, dict, dict]:
    """Fit the named free entries block by block; returns values, stderr, details.

    ``starts``: further (A, B) starting points; each block starts from the one (of A0, B0
    and these) with the smallest prediction error, so a poor start cannot trap it."""
    values, stderr, det = {}, {}, {}
    for blk in (0, 1):
        y, yo, u = data.block_signals(blk)
        bn = _block_names(names, blk)
        if not bn:
            continue

        def to_entries(p, bn=bn):
            return dict(zip(bn, p))

        def p_of(A, B, bn=bn):
            A, B = np.asarray(A, float), np.asarray(B, float).ravel()
            return np.array([(B[_parse_entry(k)[0]] if _parse_entry(k)[1] is None else A[_parse_entry(k)]) for k in bn])
        prob = _BlockProblem(y, yo, u, data.dt_s, blk, A0, B0, to_entries, _block_noise(noise, blk), len(bn), skip)
        cands = [p_of(A0, B0)] + [p_of(A, B) for A, B in (starts or [])]
        cost = []
        for c in cands:
            with np.errstate(all="ignore"):
                r = prob.simulate_error(c)
            cost.append(r if np.isfinite(r) else np.inf)
        i0 = int(np.argmin(cost))
        f = _fit_block(prob, cands[i0], bn)
        for k, v, c in zip(bn, f["p"], np.diag(f["cov"])):
            values[k] = float(v)
            stderr[k] = float(math.sqrt(max(c, 0.0)))
        det["ball" if blk == 0 else "beam"] = {"nfev": f["nfev"], "residual_std": math.sqrt(f["s2"]),
                                               "noise_model_log_c": f["noise"], "success": f["success"],
                                               "start": i0, "start_costs": [float(c) for c in cost]}
    return values, stderr, det


_BALL_GREY = ("rolling_factor", "coupling_length_m")


def _effective_angle(data: IdData, g: float) -> np.ndarray:
    """``sin(theta) + x theta'^2 / g`` of the run (theta' by central differences of the encoder)."""
    th = data.theta
    thd = np.gradient(th, data.dt_s)
    return np.sin(th) + data.x * thd * thd / g


def _grey(data: IdData, spec, fixed: Mapping[str, float], noise, skip, friction: bool = False):
    nominal = _nominal_grey(spec)
    known = GREY_PARAMETERS + ((FRICTION_PARAMETERS + (ROLLING_RESISTANCE,)) if friction else ())
    if friction:
        nominal.update(nominal_friction(spec))
        nominal[ROLLING_RESISTANCE] = float(spec.ball.rolling_resistance_coefficient)
    fixed = dict(fixed or {})
    unknown = set(fixed) - set(known)
    if unknown:
        raise IdentificationError(f"grey box: unknown parameter(s) {sorted(unknown)}; known: {', '.join(known)}"
                                  + ("" if friction else " (the Coulomb levels and the rolling resistance with --friction)"))
    free = [k for k in known if k not in fixed]
    values = {**nominal, **fixed}
    stderr: dict[str, float] = {}
    det: dict[str, Any] = {"fixed": fixed, "free": free,
                           "model": "x'' = (g theta - c theta'')/rf, theta'' = (M g x - ((K/R) Ke + b) theta' "
                                    "+ (K/R) u)/J_bm; c = coupling_length_m has no spec field (reported, "
                                    "not written to a spec overlay)"}
    cov_all = {}
    blocks = {0: [k for k in free if k in _BALL_GREY],
              1: [k for k in free if k not in _BALL_GREY and k != ROLLING_RESISTANCE]}
    rr_cov = ball_fit = None
    if friction:
        base = data.theta if data.theta_ball is None else data.theta_ball
        sg = _ball_direction(data)
        if ROLLING_RESISTANCE in fixed:
            crr = float(fixed[ROLLING_RESISTANCE])
        else:
            if not blocks[0]:
                raise IdentificationError("grey box: the rolling resistance is fitted with the ball row; with "
                                          "rolling_factor and coupling_length_m fixed, fix rolling_resistance_coefficient too")
            crr, crr_var, det["rolling_resistance"], ball_fit = _fit_rolling_resistance(
                data, spec, base, sg, values, blocks[0], noise, skip, nominal[ROLLING_RESISTANCE])
            rr_cov = crr_var
        values[ROLLING_RESISTANCE] = crr
        data = replace(data, theta_ball=base - crr * sg)
    if friction:
        det["model"] += ("; with the motor's friction: the beam row J theta'' = ... - tau_c(theta'), b the viscous part "
                         "(control.identify.friction)")
    for blk, names in blocks.items():
        if not names:
            continue
        if friction and blk == 1:
            start = {q: values[q] for q in BEAM_FRICTION_PARAMETERS}
            fv, fnames, fcov, fdet = fit_beam_friction(data, spec, start, {q: values[q] for q in BEAM_FRICTION_PARAMETERS
                                                                           if q in fixed}, skip)
            values.update(fv)
            cov_all[blk] = (fnames, fcov)
            det["beam"] = fdet
            continue
        if blk == 0:
            # where the rolling resistance was searched for, its search has fitted the ball row at its value
            f = ball_fit if ball_fit is not None else _fit_ball_row(data, spec, values, names, noise, skip)
        else:
            y, yo, u = data.block_signals(blk)

            def to_entries(p, names=names):
                v = dict(values)
                v.update(zip(names, p))
                ent = grey_entries(v, spec)
                return {k: ent[k] for k in ("A[3,0]", "A[3,3]", "B[3]")}
            A0, B0 = _physical_AB({**grey_entries(values, spec), **to_entries(np.array([values[k] for k in names]))})
            prob = _BlockProblem(y, yo, u, data.dt_s, blk, A0, B0, to_entries, _block_noise(noise, blk), len(names),
                                 skip)
            f = _fit_block(prob, np.array([values[k] for k in names]), names)
        for k, v in zip(names, f["p"]):
            values[k] = float(v)
        cov_all[blk] = (names, f["cov"])
        det["ball" if blk == 0 else "beam"] = {"nfev": f["nfev"], "residual_std": math.sqrt(f["s2"]),
                                               "noise_model_log_c": f["noise"], "success": f["success"]}
    # standard errors of the parameters and (delta method, the blocks independent) of the entries
    ent = grey_entries(values, spec)
    names_all = [k for blk in (0, 1) if blk in cov_all for k in cov_all[blk][0]]
    cov = np.zeros((len(names_all), len(names_all)))
    i = 0
    for blk in (0, 1):
        if blk in cov_all:
            nb, cb = cov_all[blk]
            cov[i:i + len(nb), i:i + len(nb)] = cb
            i += len(nb)
    for k, c in zip(names_all, np.diag(cov)):
        stderr[k] = float(math.sqrt(max(c, 0.0)))
    if rr_cov is not None:
        stderr[ROLLING_RESISTANCE] = float(math.sqrt(max(rr_cov, 0.0)))
    keys = list(ent)
    Jd = np.zeros((len(keys), len(names_all)))
    for j, k in enumerate(names_all):
        h = 1e-6 * max(abs(values[k]), 1e-3 if k == "coupling_length_m" else 1e-12)
        v2 = dict(values)
        v2[k] += h
        e2 = grey_entries(v2, spec)
        Jd[:, j] = [(e2[q] - ent[q]) / h for q in keys]
    ce = Jd @ cov @ Jd.T
    for q, c in zip(keys, np.diag(ce)):
        if np.any(Jd[keys.index(q)] != 0):
            stderr[q] = float(math.sqrt(max(c, 0.0)))
    A, B = _physical_AB(ent)
    params = {k: float(values[k]) for k in known}
    det["entries"] = ent
    return A, B, params, stderr, det


ROLLING_RESISTANCE = "rolling_resistance_coefficient"


def _fit_ball_row(data: IdData, spec, values: Mapping[str, float], names, noise, skip) -> dict:
    """The grey box's ball block: the parameters ``names`` (of rolling_factor, coupling_length_m) fitted from
    ``values`` (the others held there); :func:`~.blocks._fit_block`'s result.

    The ball row in its direct form x = 1/(rf s^2) g theta_e - (c/rf) theta: no beam parameters; with the exact
    kinematics theta_e = sin(theta) + x theta'^2 / g."""
    g = _spec_constants(spec)["g"]
    y, yo, u = data.block_signals(0)
    y_feed = data.filtered_theta() if data.theta_ball is not None else None

    def pv(p):
        v = dict(values)
        v.update(zip(names, p))
        return v["rolling_factor"], v["coupling_length_m"]

    def to_entries(p):
        return {"A[1,2]": g / pv(p)[0], "A[1,0]": 0.0, "A[1,3]": 0.0, "B[1]": 0.0}

    def feed(p):
        rf, c = pv(p)
        return -c / rf
    p0 = np.array([values[k] for k in names])
    A0, B0 = _physical_AB({**grey_entries(values, spec), **to_entries(p0)})
    prob = _BlockProblem(y, yo, u, data.dt_s, 0, A0, B0, to_entries, _block_noise(noise, 0), len(names), skip,
                         feedthrough=feed, y_feed=y_feed)
    return _fit_block(prob, p0, names)


def _fit_rolling_resistance(data: IdData, spec, base, sg, values, names, noise, skip, start: float):
    """The rolling-resistance coefficient c_rr by the ball row's fit: ``rf x'' = g theta_e - c theta'' - c_rr g
    sign(x')`` (the twin's and the nonlinear plant's Coulomb law on the ball, ``sign(x')`` from the logged x),
    i.e. the ball row's angle input ``theta_e - c_rr sign(x')``. Each candidate c_rr refits rf and c (the ball
    block's output-error fit); c_rr minimises its residual variance by successive parabolic interpolation
    (three starting points 0, c0, 2 c0), and its variance is the residual variance over the parabola's
    curvature (the Gauss-Newton variance of a one-parameter least-squares fit). ``values``: the grey box's
    parameters, the free ball ones (``names``) at their start. Returns (c_rr, variance, details, the ball block's
    fit at c_rr)."""
    n_eff = max(1, data.n - skip - 2)
    fits = {}

    def cost(c):
        fits[c] = _fit_ball_row(replace(data, theta_ball=base - c * sg), spec, values, names, noise, skip)
        return math.sqrt(fits[c]["s2"]) ** 2

    c0 = start if start > 0 else 1e-3
    pts = {c: cost(c) for c in (0.0, c0, 2.0 * c0)}
    a2 = 0.0
    for _ in range(4):
        (x1, f1), (x2, f2), (x3, f3) = sorted(sorted(pts.items(), key=lambda kv: kv[1])[:3])
        den = (x1 - x2) * (x1 - x3) * (x2 - x3)
        a2 = (x3 * (f2 - f1) + x2 * (f1 - f3) + x1 * (f3 - f2)) / den
        b1 = (x3 * x3 * (f1 - f2) + x2 * x2 * (f3 - f1) + x1 * x1 * (f2 - f3)) / den
        if not a2 > 0:
            best = min(pts, key=pts.get)
            v = 2.0 * max(pts) if best == max(pts) else best
        else:
            v = min(max(-b1 / (2.0 * a2), 0.0), 0.05)
        if any(abs(v - c) < 1e-7 for c in pts):
            break
        pts[v] = cost(v)
    best = min(pts, key=pts.get)
    var = pts[best] / (a2 * n_eff) if a2 > 0 else float("nan")
    return float(best), float(var), {"candidates": {f"{c:.6g}": f for c, f in sorted(pts.items())},
                                     "model": "rf x'' = g theta_e - c theta'' - c_rr g sign(x')"}, fits[best]


def _svf_estimate(data: IdData, cutoff_Hz: tuple[float, float] = (5.0, 20.0)) -> tuple[np.ndarray, np.ndarray]:
    """Equation-error estimate of rows 1 and 3 of A and B by state-variable filters.

    Every signal passes ``w^4/(s + w)^4`` (and its first and second derivatives, by the
    bilinear transform), and ``x'' = A[1,:] z + B[1] u``, ``theta'' = A[3,:] z + B[3] u`` are
    solved by least squares in the filtered signals. Cheap and never unstable, so a start for
    the prediction error that a poor subspace estimate cannot spoil; biased a little by the
    noise on x (an input of both rows), which the refinement removes. ``cutoff_Hz`` per row
    (ball, beam): the ball row's is low, because its target x'' comes from the noisy x.
    """
    fs = 1.0 / data.dt_s
    A = np.zeros((4, 4))
    A[0, 1] = A[2, 3] = 1.0
    B = np.zeros(4)
    for row, blk in ((1, 0), (3, 1)):
        w = 2.0 * math.pi * cutoff_Hz[blk]
        den = np.poly(np.full(4, -w))

        def filt(v, k, w=w, den=den):
            num = np.zeros(5)
            num[4 - k] = w ** 4
            b, a = signal.bilinear(num, den, fs)
            return signal.lfilter(b, a, v - v[0]) + (v[0] if k == 0 else 0.0)
        trim = slice(int(round(8.0 / w / data.dt_s)) + 1, None)
        y, yo, u = data.block_signals(blk)
        xs, ths = (y, yo) if blk == 0 else (yo, y)
        G = np.column_stack([filt(xs, 0), filt(xs, 1), filt(ths, 0), filt(ths, 1), filt(u, 0), np.ones(len(u))])[trim]
        tgt = filt(y, 2)[trim]
        sc = np.sqrt(np.einsum("ij,ij->j", G, G))
        coef = np.linalg.lstsq(G / sc, tgt, rcond=None)[0] / sc
        A[row] = coef[:4]
        B[row] = coef[4]
    return A, B


def _start(spec) -> tuple[np.ndarray, np.ndarray]:
    """The spec's analytic (A, B): the thesis' physical model, or the lever-arm layout's
    (:func:`~ballbeam.control.lever_arm.physical_model`, state ``[x, x_dot, theta, theta_dot]`` with theta
    the servo's angle)."""
    if getattr(spec, "layout", "direct") == "lever_arm":
        from ballbeam.control.lever_arm import physical_model
        lm = physical_model(spec)
        return lm.A, lm.B.ravel()
    from ballbeam.control.linear import PHYSICAL, matrices
    A0, B0m, _, _ = matrices(spec, PHYSICAL)
    return A0, B0m.ravel()


def _structured(data: IdData, spec, noise, skip, A0=None, B0=None, names=None, starts=None):
    if A0 is None:
        A0, B0 = _start(spec)
    names = names or _entry_names_free()
    values, stderr, det = _fit_entries(data, np.array(A0, float), np.array(B0, float).ravel(), names, noise, skip,
                                       starts=starts)
    A, B = _set_entries(np.array(A0, float), np.array(B0, float).ravel().copy(), values)
    return A, B, values, stderr, det


def _decimation(dt: float, target_Hz: float = 100.0) -> int:
    return max(1, int(round(1.0 / (dt * target_Hz))))


def _black(data: IdData, spec, noise, skip, feedback=None, order: int = 4):
    q = _decimation(data.dt_s)

    def dec(v):
        return signal.decimate(v, q, ftype="iir", zero_phase=True) if q > 1 else np.asarray(v, float)
    dtq = data.dt_s * q
    closed = data.e is not None
    if closed and feedback is not None:
        form = "closed loop e -> (x, theta), A = A_cl + B k (eq. 5.5)"
        inp = dec(data.e)[:, None]
        out = np.column_stack([dec(data.x), dec(data.theta)])
    elif closed:
        form = "joint input-output e -> (x, theta, u)"
        inp = dec(data.e)[:, None]
        out = np.column_stack([dec(data.x), dec(data.theta), dec(data.u)])
    else:
        form = "open loop u -> (x, theta)"
        inp = dec(data.u)[:, None]
        out = np.column_stack([dec(data.x), dec(data.theta)])
    trim = 20
    inp, out = inp[trim:-trim], out[trim:-trim]
    A_svf, B_svf = _svf_estimate(data)
    try:
        with np.errstate(all="ignore"):
            A_sub, B_sub, sv = _subspace_physical(inp, out, order, closed, feedback, dtq)
        sub = {"A": A_sub.tolist(), "B": B_sub.ravel().tolist(), "singular_values": sv[: 2 * order].tolist()}
        A0, B0, starts = A_sub, B_sub.ravel().copy(), [(A_svf, B_svf)]
    except (IdentificationError, np.linalg.LinAlgError, ValueError) as exc:
        sub = {"failed": str(exc)}
        A0, B0, starts = A_svf, B_svf, []
    # B[2] = 0: u does not move the beam's rate at once (the motor's torque accelerates it).
    # Left free it is nearly unidentifiable in closed loop (u is a combination of the states
    # and e) and pulls A[3,3], B[3] by 5-10 % on twin data. B[0] stays free: in the ball row
    # it takes up part of the beam's reaction on the ball (-c theta''/rf) that the 4-state
    # form cannot carry with the measured theta as input (fit on twin data 95.8 % against
    # 93.4 % without it).
    B0 = np.asarray(B0, float).ravel().copy()
    B0[2] = 0.0
    names = _entry_names_free() + ["B[0]"]
    A, B, values, stderr, det = _structured(data, spec, noise, skip, A0=A0, B0=B0, names=names, starts=starts)
    det["subspace"] = {**sub, "decimation": q, "form": form}
    det["svf_start"] = {"A": A_svf.tolist(), "B": B_svf.tolist()}
    det["starts"] = "per block the better (output error) of the subspace estimate (0) and the state-variable-filter " \
                    "estimate (1)" if starts else "state-variable-filter estimate (the subspace step failed)"
    return A, B, values, stderr, det


def _subspace_physical(inp, out, order, closed, feedback, dtq):
    """PI-MOESP on (decimated) data, in the physical basis with clean kinematic rows."""
    # scale every channel to unit spread: the SVD would otherwise see only the volts
    si = np.std(inp, axis=0)
    so = np.std(out, axis=0)
    Ad, Bd, Cd, Dd, sv = moesp(inp / si, out / so, order, horizon=30, stabilize=closed)
    Bd = Bd / si
    Cd = Cd * so[:, None]
    Dd = Dd * so[:, None] / si
    if closed and feedback is None:
        # u = Cu z + Du e  ->  plant z+ = (Ad - Bd Cu / Du) z + Bd / Du u
        Cu, Du = Cd[2:3], float(Dd[2, 0])
        if abs(Du) < 1e-6:
            raise IdentificationError("black box: the excitation does not reach u directly; is e the excitation "
                                      "added to the controller's output?")
        Ad = Ad - Bd @ Cu / Du
        Bd = Bd / Du
    Ac, Bc = _d2c(Ad, Bd, dtq)
    A_sub, B_sub = _to_physical(Ac, Bc, Cd[:2])
    if closed and feedback is not None:
        A_sub = A_sub + B_sub @ np.asarray(feedback, float).reshape(1, 4)
    # clean the kinematic rows (exact up to rounding in this basis)
    A_sub[0] = [0, 1, 0, 0]
    A_sub[2] = [0, 0, 0, 1]
    if not (np.all(np.isfinite(A_sub)) and np.all(np.isfinite(B_sub))):
        raise IdentificationError("black box: the subspace estimate is not finite")
    return A_sub, B_sub, sv


def _require_lever_method(method: str, ball_model: str | None) -> None:
    """IdentificationError (one line) for what the lever-arm layout has no model of yet."""
    if method == "grey":
        raise IdentificationError("the grey box's parameters (rf, J_bm, K/R, b, c) are the thesis' direct-drive "
                                  "beam's; a lever-arm spec (bb01) is identified with --method structured or black")
    if ball_model == "exact":
        raise IdentificationError("the exact ball row (sin theta + x theta'^2/g) is the direct-drive beam's; on a "
                                  "lever-arm spec the ball sees the beam's angle through the lever: --ball-model linear")


def identify(t, u, x, theta, e=None, *, method: str = "grey", feedback=None, controller=None,
             reference=None, spec=None, fixed: Mapping[str, float] | None = None,
             noise: str = "auto", skip_s: float = 0.0, chain: LoopChain | None = None,
             ball_model: str | None = None, friction: bool = False,
             validate_fraction: float = 0.0) -> IdentificationResult:
    """Identify the plant from one run.

    Parameters
    ----------
    t, u, x, theta : array_like
        Time (s), plant input (V), ball position (m), beam angle (rad), evenly sampled.
    e : array_like, optional
        Closed-loop excitation added to the controller's output (V). The black box uses it
        (joint input-output form); the fit is a closed-loop simulation when ``feedback`` or
        ``controller`` is also given.
    method : "grey", "structured" or "black"
    feedback : (4,) array_like, optional
        The state-feedback gain of the run, ``u = -K x + e`` (standard state order).
    controller : object, optional
        A runtime controller (``reset()``, ``step(x_m, theta_rad, reference_m) -> V``) the run
        used, for the closed-loop fit of observer-based loops.
    reference : array_like, optional
        Ball reference (m) of the run (default 0).
    spec : RigSpec, optional
        Known constants (g, M, Ke) and the starting point; the thesis' rig by default.
    fixed : dict, optional
        Grey box: parameters held at given values, e.g. ``{"K_over_R_N_m_per_V": 1.0447}``.
    noise : "auto", "armax" or "oe"
        Disturbance model of the blocks (see the module docstring). "auto" (default): output
        error for the ball block, whose disturbance is the position sensor's noise (coloured
        by the sensor's low-pass on the rig, which a flexible noise model would fit instead
        of the dynamics), ARMAX for the beam block, whose disturbance is the unmeasured
        input noise.
    skip_s : float
        Leading seconds of prediction errors left out of the criterion.
    chain : LoopChain, optional
        The signal chain of the run (``LoopChain.from_spec(spec)`` for the rig and the twin):
        the ball block is fitted through the position sensor's low-pass, and the fit's
        closed-loop simulation with ``controller`` has the sensor filter and the command
        path. None (default): the plant's outputs are logged directly, as in the thesis'
        Simulink loop.
    ball_model : "exact", "linear" or None
        None (default): exact on the direct layout, linear on the lever-arm one (whose ball sees the
        beam's angle through the lever, not the measured servo angle's sine). The ball block's angle input: the rolling ball's exact kinematics (default), i.e. the
        grey box's ``rf x'' = g sin(theta) + x theta'^2 - c theta''`` and, for the structured
        and black box, ``sin(theta) + x theta'^2 / g`` in place of theta in the ball row (the
        reported model is the linearisation either way), or the linear
        ``rf x'' = g theta - c theta''``. Over a 20 s
        output-error simulation of the ball's double integrator the small terms the linear
        row leaves out (``x theta'^2`` is a few % of ``g theta`` under the Sec. 5.3.1 loop)
        integrate up and bias ``rf`` and ``c`` by several %; the exact row has no such bias.
    friction : bool
        Grey box only: fit the motor's friction law (:mod:`ballbeam.models.friction`) with the
        beam row (:mod:`~ballbeam.control.identify.friction`): the viscous part as
        ``damping_N_m_s_per_rad`` (in A[3,3]) and the Coulomb levels ``coulomb_positive_N_m``,
        ``coulomb_negative_N_m``; for a run of a rig with its friction on (``u`` what the motor
        got, a dead-zone compensator's output included). The fit's closed-loop simulation then
        has the Coulomb friction too.
    validate_fraction : float
        0 (default): the model is fitted on the whole run and its fit is the simulation of the whole run.
        ``f`` in (0, 0.9): the model is fitted on the first ``1 - f`` of the run and its fit is the simulation
        of the held-out last ``f`` (a closed-loop simulation starts its controller afresh there).

    Every result carries ``warnings`` (:mod:`~ballbeam.control.identify.checks`): a fit under 50 %, a
    parameter outside its physical range, a parameter the run does not determine, a run sampled too slowly
    for the model. A numerical failure inside a method (a singular or non-converging decomposition) is an
    :class:`IdentificationError`, one line.

    Returns
    -------
    IdentificationResult

    Raises
    ------
    IdentificationError
    """
    t0 = time.perf_counter()
    if method not in ("grey", "structured", "black"):
        raise IdentificationError(f"unknown method {method!r}: use grey, structured or black")
    if spec is None:
        from ballbeam.models.spec import load_spec
        spec = load_spec()
    lever = getattr(spec, "layout", "direct") == "lever_arm"
    if lever:
        _require_lever_method(method, ball_model)
    if ball_model is None:
        ball_model = "linear" if lever else "exact"
    if ball_model not in ("exact", "linear"):
        raise IdentificationError(f"unknown ball model {ball_model!r}: use exact or linear")
    if noise not in ("auto", "armax", "oe"):
        raise IdentificationError(f"unknown noise model {noise!r}: use auto, armax or oe")
    data_all = replace(prepare_data(t, u, x, theta, e, reference=reference), chain=chain)
    if feedback is not None:
        K = np.asarray(feedback, dtype=float).ravel()
        if K.size != 4 or not np.all(np.isfinite(K)):
            raise IdentificationError(f"feedback needs 4 finite gains [x, x_dot, theta, theta_dot], got {feedback!r}")
        if data_all.e is None:
            raise IdentificationError("feedback given but no excitation e: closed-loop identification needs e")
        feedback = K
    if friction and method != "grey":
        raise IdentificationError(f"--friction fits the grey box's friction law; {method} has no friction model")
    f = float(validate_fraction)
    if not 0.0 <= f < 0.9:
        raise IdentificationError(f"validate_fraction must lie in [0, 0.9), got {validate_fraction!r}")
    n_val = int(round(f * data_all.n))
    data, val = _split(data_all, n_val, t, u, x, theta, e, reference, chain)
    skip = int(round(skip_s / data.dt_s))
    g = spec.environment.gravity_m_s2
    if ball_model == "exact":
        data = replace(data, theta_ball=_effective_angle(data, g))
        val = replace(val, theta_ball=_effective_angle(val, g))
    try:
        with np.errstate(all="ignore"):
            if method == "grey":
                A, B, params, stderr, det = _grey(data, spec, fixed or {}, noise, skip, friction=friction)
            elif method == "structured":
                A, B, params, stderr, det = _structured(data, spec, noise, skip)
            else:
                A, B, params, stderr, det = _black(data, spec, noise, skip, feedback)
            B = B.reshape(4, 1)
            if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
                raise IdentificationError(f"{method}: the estimate is not finite; the run may not excite the plant")
            fit, kind, _ = _fit(A, B, val, feedback, controller, grey=(params, spec) if friction else None)
            if friction:
                _friction_extras(det, A, B, val, feedback, controller, params, spec, chain)
    except (np.linalg.LinAlgError, FloatingPointError, ZeroDivisionError) as exc:
        raise IdentificationError(f"{method}: a numerical failure ({exc}); this log does not suit the {method} box "
                                  f"(see the warnings of --method ball, or excite the plant more)") from None
    except ValueError as exc:
        if isinstance(exc, IdentificationError):
            raise
        raise IdentificationError(f"{method}: a numerical failure ({exc}); this log does not suit the {method} box") from None
    if n_val:
        kind += f" of the held-out last {100 * f:.0f} % ({val.n} samples)"
    C = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])
    det["poles"] = [[float(z.real), float(z.imag)] for z in np.linalg.eigvals(A)]
    if chain is not None:
        det["chain"] = chain.describe()
    det["identification_samples"] = data.n
    res = IdentificationResult(method, A, B, C, np.zeros((2, 1)), params, stderr, fit, kind, data_all.dt_s,
                               data_all.n, time.perf_counter() - t0, det)
    res.warnings.extend(_warnings(res, spec, method, det, data_all))
    return res


def _split(data_all: IdData, n_val: int, t, u, x, theta, e, reference, chain):
    """(identification part, validation part) of a run; both the whole run when nothing is held out."""
    if not n_val:
        return data_all, data_all
    n = data_all.n
    cut = n - n_val

    def part(sl):
        ee = None if e is None else np.asarray(e, float)[sl]
        rr = None if reference is None else np.asarray(reference, float)[sl]
        return replace(prepare_data(np.asarray(t, float)[sl], np.asarray(u, float)[sl], np.asarray(x, float)[sl],
                                    np.asarray(theta, float)[sl], ee, reference=rr), chain=chain)
    try:
        return part(slice(0, cut)), part(slice(cut, n))
    except IdentificationError as exc:
        raise IdentificationError(f"holding out the last {n_val} of {n} samples: {exc}") from None


def _friction_extras(det, A, B, val, feedback, controller, params, spec, chain) -> None:
    """What the log allows beside the friction grey box's fit: the linear (A, B) model's fit by the same
    simulation, and the fit a perfect model reaches through the position noise where the log's chain is known."""
    from .data import fit_ceiling_percent
    from .friction import simulate_beam
    lin, lin_kind, _ = _fit(A, B, val, feedback, controller, grey=None)
    det["fit_linear_percent"] = lin
    det["fit_linear_kind"] = lin_kind
    det["beam_decoupled_fit_percent"] = fit_percent(val.theta, simulate_beam(params, spec, val.u, val.x, val.theta,
                                                                               val.dt_s))
    if chain is not None:
        sd = float(spec.noise.position_std_m)
        a = chain.sensor_alpha(val.dt_s)
        sd_eff = sd * math.sqrt((1 - a) / (1 + a)) if a else sd
        det["fit_ceiling_percent"] = {"x": fit_ceiling_percent(val.x, sd_eff)}
        det["fit_ceiling_note"] = (f"the fit of the true x through the spec's {1e3 * sd:g} mm position noise"
                                   + (" after the sensor's low-pass" if a else "") + " (fit_ceiling_percent)")


def _warnings(res: IdentificationResult, spec, method: str, det, data: IdData) -> list[str]:
    from .checks import entry_warnings, fit_warnings, grey_warnings, log_warnings, REL_SE_WARN
    out = fit_warnings(res.fit_percent, res.fit_kind)
    direct = getattr(spec, "layout", "direct") == "direct"
    if method == "grey":
        out += grey_warnings(res.parameters, res.stderr, spec, det.get("free", ()))
    elif direct:
        out += entry_warnings(res.A, res.B, spec)
    if method != "grey":
        for k in ("A[1,2]", "A[3,3]", "B[3]"):
            v, se = res.entry(k), res.stderr.get(k)
            if se is not None and (not math.isfinite(se) or (v != 0 and se > REL_SE_WARN * abs(v))):
                out.append(f"{method}: {k} = {v:.4g} +- {se:.2g} is not determined by this log (standard error over "
                           f"{REL_SE_WARN:.0%} of it)")
    out += log_warnings(data.dt_s, data.n, spec, method)
    return out
