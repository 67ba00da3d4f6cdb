"""``ballbeam identify``: the plant's parameters from a run log (Ch. 5), or the ball row alone from any lab's log."""

from __future__ import annotations

import argparse
import sys

from ._args import add_out_arg, add_spec_arg, default_out_path, parse_numbers

METHODS = ("grey", "structured", "black", "ball")


def add_parser(sub, name: str) -> argparse.ArgumentParser:
    p = sub.add_parser(
        name, help="identify the plant from a run log (grey box, structured, black box; or the ball row alone)",
        description="Estimate A, B of the plant (states x, x', theta, theta'; input u) from a run log or any CSV "
                    "with columns t, u, x, theta (and e, the excitation, for closed-loop runs), or with --method ball "
                    "the ball row alone from the beam angle (columns t, x and beam_angle, or theta on a direct-drive "
                    "rig; an imported log: ballbeam import-log). Prints the estimates with standard errors, the fit "
                    "(Ch. 5's definition) and every warning (also on stderr): a result flagged there should not be "
                    "trusted.")
    p.add_argument("log", metavar="LOG.csv", help="the input: a run log (ballbeam format, e.g. from import-log) or a "
                                                  "CSV with t,u,x,theta[,e]")
    p.add_argument("--method", choices=METHODS, default=None,
                   help="grey box (physical parameters), structured state space (free entries), black box "
                        "(subspace start, prediction-error refinement), or ball: the ball row x'' = k sin(alpha - "
                        "alpha0) - c x' from the beam angle, by a Kalman-predictor prediction error that works in "
                        "closed loop (default: grey; structured on a lever-arm spec such as bb01)")
    p.add_argument("--validate-fraction", type=float, default=None, metavar="F",
                   help="hold out the last F of the log: the model is fitted on the rest and its fit is that of the "
                        "held-out part (default: 0.5 for --method ball, whose fit is k-step-ahead prediction; 0 for "
                        "the others, whose fit is a free-run simulation of the whole log)")
    p.add_argument("--feedback", metavar="K1,K2,K3,K4",
                   help="state-feedback gain of the run, u = -K x + e (standard order); the fit is then a "
                        "closed-loop simulation from e (default: none, an open-loop fit from u)")
    p.add_argument("--controller", metavar="PRESET_OR_FILE",
                   help="the controller the run used (a thesis preset such as 5.3.1 or 5.5.1, or a design JSON); "
                        "the fit is then a closed-loop simulation with it, filters and observers included "
                        "(default: none, an open-loop fit from u)")
    p.add_argument("--fix", action="append", default=[], metavar="NAME=VALUE",
                   help="grey box: hold a parameter (rolling_factor, J_bm_kg_m2, damping_N_m_s_per_rad, "
                        "K_over_R_N_m_per_V, coupling_length_m) at a value; repeatable "
                        "(coupling_length_m=0 is the thesis' 4-state structure; with --friction also "
                        "coulomb_positive_N_m, coulomb_negative_N_m, rolling_resistance_coefficient) "
                        "(default: none, every parameter fitted)")
    p.add_argument("--friction", action="store_true",
                   help="grey box: fit the motor's friction law (models/friction.py: viscous, in A[3,3], and a Coulomb "
                        "level per direction) and the ball's rolling resistance on the wires with the other "
                        "parameters, for a log of a rig with its friction on; every fit then simulates that grey "
                        "box, printed beside the linear model's fit; --write-spec's overlay then holds the "
                        "motor_friction fields (instead of motor.damping_N_m_s_per_rad) and "
                        "ball.rolling_resistance_coefficient")
    p.add_argument("--deadzone-comp", choices=["on", "off"], default="off",
                   help="whether the run's controller had the Table 6.2 dead-zone compensation (for the closed-loop "
                        "fit with --controller; the logged u is the compensated voltage either way)")
    p.add_argument("--chain", choices=["auto", "spec", "none"], default="auto",
                   help="the signal chain between plant and controller (position sensor low-pass, command "
                        "path): spec (the spec's electronics), none, or auto (default: the elements a twin log's "
                        "meta says were on, the spec's for a rig log, none for a plain CSV or an imported log)")
    p.add_argument("--ball-model", choices=["exact", "linear"], default=None,
                   help="the ball row's kinematics: exact (rf x'' = g sin theta + x theta'^2 - c theta'') or linear "
                        "(default: exact, linear on a lever-arm spec such as bb01)")
    p.add_argument("--position-term", choices=["auto", "on", "off"], default="auto",
                   help="--method ball: the position term -p x in the ball row: fitted where the held-out prediction "
                        "needs it (auto), always, or never")
    p.add_argument("--noise", choices=["auto", "armax", "oe"], default="auto",
                   help="disturbance model: auto (output error for the ball, estimated for the beam; default), "
                        "armax (estimated for both) or oe (output error)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_out_arg(p, "result.json (and coherence.png where it is estimated; spec.toml with --write-spec)")
    p.add_argument("--write-spec", action="store_true",
                   help="also write DIR/spec.toml, a rig spec overlay with the identified parameters (for ballbeam "
                        "simulate --spec DIR/spec.toml); with --method ball the rolling factor (as "
                        "ball.contact_depth_m) on --spec, which must be the log's rig for an imported log; without "
                        "--out, DIR is a new out/identify-<UTC time>/")
    add_spec_arg(p)
    return p


def _fixed(items, friction: bool = False):
    from ballbeam.control.identify import GREY_PARAMETERS, IdentificationError
    from ballbeam.control.identify.friction import FRICTION_PARAMETERS
    known = GREY_PARAMETERS + ((FRICTION_PARAMETERS + ("rolling_resistance_coefficient",)) if friction else ())
    out = {}
    for it in items:
        if "=" not in it:
            raise IdentificationError(f"--fix needs NAME=VALUE, got {it!r}")
        k, v = it.split("=", 1)
        if k not in known:
            raise IdentificationError(f"--fix: unknown parameter {k!r}; known: {', '.join(known)}"
                                      + ("" if friction else " (the Coulomb levels and the rolling resistance "
                                                             "with --friction)"))
        try:
            out[k] = float(v)
        except ValueError:
            raise IdentificationError(f"--fix {k}: {v!r} is not a number") from None
    return out


def _require_lever_args(args, spec) -> None:
    """A lever-arm spec (bb01): structured or black box (the default structured); what needs the thesis'
    grey box (its parameters, --fix, --friction, --write-spec's spec fields) is refused in one line."""
    from ballbeam.control.identify import IdentificationError
    if args.method is None:
        args.method = "structured"
    if args.method in ("grey", "ball"):
        what = ("the grey box's parameters (rf, J_bm, K/R, b, c) are the thesis' direct-drive beam's"
                if args.method == "grey" else "the ball row needs the beam's angle, which a lever-arm rig's log "
                                              "does not hold as theta")
        raise IdentificationError(f"{what}; a lever-arm spec ({spec.source}) is identified with --method structured "
                                  f"or black")
    for flag, given in (("--fix", bool(args.fix)), ("--friction", args.friction), ("--write-spec", args.write_spec)):
        if given:
            raise IdentificationError(f"{flag} needs the grey box's parameters, which are the thesis' direct-drive "
                                      f"beam's; a lever-arm spec ({spec.source}) is identified with --method "
                                      f"structured or black")


def _chain(mode, meta, spec, log):
    from ballbeam.control.identify import LoopChain
    return LoopChain.from_log(spec, meta, mode, log_name=str(log))


def _coherence_band(dt_s):
    return min(12.0, 0.5 / dt_s)


def _coherence_plot(path, curves, name, dt_s) -> bool:
    """The coherence ``curves`` ({column: (f, c)}, from input ``name``) as a plot; False where one was not
    estimated (too few averages)."""
    if any(f is None for f, _ in curves.values()):
        return False
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for col, (f, c) in curves.items():
        ax.plot(f, c, label=f"{name} -> {col}")
    ax.set_xscale("log")
    ax.set_xlim(max(f[1], 0.1), 0.5 / dt_s)
    ax.set_ylim(0, 1.05)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("coherence")
    ax.set_title(f"coherence (Hann {2 * (len(f) - 1)}, 75 % overlap, no detrending)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.subplots_adjust(left=0.09, right=0.98, bottom=0.12, top=0.92)     # fixed margins: tight_layout took 40 % of the plot
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def _columns(meta, data, method, spec, log):
    """The log's columns for the method, or one line naming what is missing."""
    from ballbeam.control.identify import IdentificationError
    have = set(data)
    if method == "ball":
        if "beam_angle" in have:
            return "beam_angle"
        if "theta" in have and getattr(spec, "layout", "direct") == "direct":
            return "theta"
        raise IdentificationError(f"{log}: --method ball needs the beam angle: a beam_angle column (or theta on a "
                                  f"direct-drive rig); found {', '.join(sorted(have))}")
    missing = [c for c in ("u", "theta") if c not in have]
    if missing:
        inp = meta.get("input")
        hint = (" (an imported log whose input is the beam angle: --method ball identifies the ball row from it)"
                if "beam_angle" in have or inp == "beam_angle" else "")
        raise IdentificationError(f"{log}: the {method} box needs the motor voltage u and the motor-side angle theta; "
                                  f"missing {', '.join(missing)}{hint}")
    return None


def _warn(warnings, log) -> None:
    for w in warnings:
        print(f"ballbeam identify {log}: warning: {w}", file=sys.stderr)


def run(args) -> int:
    from ._validate import check_args
    if args.write_spec and not args.out:         # the overlay goes in a folder: a new one under out/ (printed)
        args.out = default_out_path("identify")
    check_args(args)
    import json
    from pathlib import Path

    import numpy as np

    from ballbeam.control.identify import IdentificationError, coherence, identify, overlay_text
    from ballbeam.models.runlog import read_log
    from ballbeam.models.spec import load_spec

    spec = load_spec(args.spec)
    if spec.layout == "lever_arm":
        _require_lever_args(args, spec)
    elif args.method is None:
        args.method = "grey"
    vf = args.validate_fraction if args.validate_fraction is not None else (0.5 if args.method == "ball" else 0.0)
    if not 0.0 <= vf < 0.9:
        raise IdentificationError(f"--validate-fraction must lie in [0, 0.9), got {vf:g}")
    K = parse_numbers(args.feedback, "--feedback")
    if args.friction and args.method != "grey":
        from .cli import UserError
        raise UserError(f"--friction fits the grey box's friction law; --method {args.method} has none")
    if args.method == "ball":
        for flag, given in (("--feedback", args.feedback), ("--controller", args.controller), ("--fix", args.fix)):
            if given:
                raise IdentificationError(f"{flag} is for the whole plant's model; --method ball needs none (it works "
                                          f"in open or closed loop without knowing the controller)")
    fixed = _fixed(args.fix, args.friction)
    meta, data = read_log(args.log, require=("t", "x"))
    angle = _columns(meta, data, args.method, spec, args.log)
    if args.write_spec and meta.get("source") == "imported" and args.spec is None:
        raise IdentificationError(f"--write-spec: {args.log} is imported from another rig and no --spec of that rig "
                                  f"is given; the overlay would change the thesis rig's spec (give --spec FILE)")
    if args.method == "ball":
        return _run_ball(args, spec, meta, data, angle, vf)
    e = data.get("e")
    ctrl = None
    if args.controller:
        from ballbeam.tools._args import controller_from_args
        dt = float(np.median(np.diff(data["t"]))) if len(data["t"]) > 1 else 1e-3
        ctrl, _ = controller_from_args(args, spec, dt, spec.motor_voltage_limit_V)
    chain = _chain(args.chain, meta, spec, args.log)
    res = identify(data["t"], data["u"], data["x"], data["theta"], e, method=args.method,
                   feedback=K, controller=ctrl, reference=data.get("reference") if e is not None else None,
                   spec=spec, fixed=fixed, noise=args.noise, chain=chain, ball_model=args.ball_model,
                   friction=args.friction, validate_fraction=vf)
    src = e if e is not None else data["u"]
    band_hi = _coherence_band(res.dt_s)
    curves = {col: coherence(src, data[col], res.dt_s) for col in ("x", "theta")}    # the means and the plot's
    coh = {col: None if f is None else float(np.mean(c[(f > 0) & (f <= band_hi)])) for col, (f, c) in curves.items()}
    out = res.to_json()
    out["log"] = str(args.log)
    out["chain"] = None if chain is None else chain.describe()
    out["coherence_mean"] = {"input": "e" if e is not None else "u", "band_Hz": [0.0, band_hi], **coh}
    if args.write_spec:
        text = overlay_text(res, spec, log_name=Path(args.log).name)
        Path(args.out).mkdir(parents=True, exist_ok=True)      # checked creatable by check_args
        (Path(args.out) / "spec.toml").write_text(text, encoding="utf-8")
        out["spec_overlay"] = str(Path(args.out) / "spec.toml")
        out["spec_overlay_note"] = ("the overlay maps A[1,2], A[3,0], A[3,3], B[3] to spec fields"
                                    + (" (the viscous part and both Coulomb levels to motor_friction)" if args.friction
                                       else "") + "; the coupling length c (A[1,0], A[1,3], B[1]) has no spec field "
                                    "and is not written")
    coh_png = False
    if args.out:
        d = Path(args.out)
        d.mkdir(parents=True, exist_ok=True)
        (d / "result.json").write_text(json.dumps(out, indent=2), encoding="utf-8")
        coh_png = _coherence_plot(d / "coherence.png", curves, "e" if e is not None else "u", res.dt_s)
    _warn(res.warnings, args.log)
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"identify {args.log}: {args.method} box, {res.n_samples} samples at {1 / res.dt_s:.4g} Hz, "
          f"{(res.n_samples - 1) * res.dt_s:.3f} s of log"
          + (f" (fitted on the first {res.details['identification_samples']})" if vf else ""))
    print("  parameters (estimate +- standard error):")
    for k, v in res.parameters.items():
        se = res.stderr.get(k)
        print(f"    {k:28s} {v:12.6g}" + (f" +- {se:.3g}" if se is not None else ""))
    print("  A =\n    " + np.array2string(res.A, precision=5, suppress_small=True).replace("\n", "\n    "))
    print("  B = " + np.array2string(res.B.ravel(), precision=5, suppress_small=True))
    for k in ("A[1,2]", "A[3,0]", "A[3,3]", "B[3]"):
        se = res.stderr.get(k)
        print(f"    {k:7s} {res.entry(k):12.6g}" + (f" +- {se:.3g}" if se is not None else ""))
    if spec.layout == "lever_arm":
        from ballbeam.control.lever_arm import physical_model
        ref = physical_model(spec)
        print("  the spec's lever-arm model (control.lever_arm.physical_model) for comparison:")
        for k, (i, j) in (("A[1,2]", (1, 2)), ("A[3,3]", (3, 3))):
            print(f"    {k:7s} {ref.A[i, j]:12.6g}")
        print(f"    B[3]    {ref.B[3, 0]:12.6g}")
    if "coupling_length_m" in res.parameters:
        print("  (coupling_length_m c: x'' = (g theta - c theta'')/rf; no spec field, not in --write-spec's overlay)")
    print(f"  fit ({res.fit_kind}): x {res.fit_percent['x']:.1f} %, theta {res.fit_percent['theta']:.1f} %")
    det = res.details
    if "fit_linear_percent" in det:
        lin = det["fit_linear_percent"]
        print(f"  beside it, the linear (A, B) without friction by the same simulation: x {lin['x']:.1f} %, "
              f"theta {lin['theta']:.1f} %")
        if "fit_ceiling_percent" in det:
            print(f"  the most any model can fit x through the position noise: {det['fit_ceiling_percent']['x']:.1f} % "
                  f"({det['fit_ceiling_note']})")
        print(f"  beam block with the friction, driven by the logged u and x: theta {det['beam_decoupled_fit_percent']:.1f} %")
    name = "e" if e is not None else "u"
    for col in ("x", "theta"):
        if coh[col] is None:
            print(f"  coherence {name} -> {col}: not estimated ({res.n_samples} samples give fewer than 8 Welch averages "
                  f"of a 64-sample window)")
        else:
            print(f"  coherence {name} -> {col}: mean {coh[col]:.3f} over 0-{band_hi:.3g} Hz (Welch, 8 or more averages)")
    if args.write_spec:
        print(f"  spec overlay written to {out['spec_overlay']} (use --spec {out['spec_overlay']})")
    if args.out:
        print(f"  wrote {Path(args.out) / 'result.json'}" + (f" and {Path(args.out) / 'coherence.png'}" if coh_png else ""))
    if res.warnings:
        print(f"  {len(res.warnings)} warning(s), also on stderr: do not trust this result as it is")
    return 0


def _run_ball(args, spec, meta, data, angle: str, vf: float) -> int:
    import json
    import math
    from pathlib import Path

    import numpy as np

    from ballbeam.control.identify.ball import BallOptions, identify_ball
    from ballbeam.control.identify.overlay import ball_overlay_text

    if args.chain == "spec":
        from ballbeam.control.identify import IdentificationError
        raise IdentificationError("--chain spec: the ball row is fitted from the logged angle and position as they are; "
                                  "no chain enters it")
    g = spec.environment.gravity_m_s2
    res = identify_ball(data["t"], data["x"], data[angle], g=g,
                        options=BallOptions(validate_fraction=vf, position_term=args.position_term))
    p, se = res.parameters, res.stderr
    n = len(data["t"])
    out = {
        "method": "ball", "log": str(args.log), "angle_column": angle,
        "model": res.details["model"],
        "ball_gain_m_s2_per_rad": p["ball_gain_m_s2_per_rad"],
        "ball_gain_stderr_m_s2_per_rad": se.get("ball_gain_m_s2_per_rad"),
        "rolling_factor": p["rolling_factor"], "rolling_factor_stderr": se.get("rolling_factor"),
        "angle_offset_rad": p["angle_offset_rad"], "angle_offset_stderr_rad": se.get("angle_offset_rad"),
        "delay_s": p["delay_s"], "delay_stderr_s": se.get("delay_s"),
        "damping_per_s": p["damping_per_s"], "damping_stderr_per_s": se.get("damping_per_s"),
        "position_term_per_s2": p["position_term_per_s2"], "position_term_stderr_per_s2": se.get("position_term_per_s2"),
        "noise_ratio_per_s3": p["noise_ratio_per_s3"],
        "prediction_fit_pct": res.prediction_fit_pct,
        "baseline_fit_pct": res.baseline_fit_pct,
        "validate_fraction": vf, "n_samples": n, "n_estimation": res.n_estimation, "n_validation": res.n_validation,
        "dt_s": res.dt_s, "rate_Hz": 1.0 / res.dt_s, "duration_s": (n - 1) * res.dt_s,
        "source": meta.get("source"), "details": res.details, "warnings": list(res.warnings),
    }

    from ballbeam.control.identify.result import json_ready
    out = json_ready(out)
    if args.write_spec:
        text = ball_overlay_text(p["rolling_factor"], se.get("rolling_factor", math.nan), spec,
                                 log_name=Path(args.log).name, base=str(Path(args.spec).resolve()) if args.spec and
                                 Path(args.spec).exists() else (args.spec or "default"),
                                 prediction_fit_pct=res.prediction_fit_pct.get("10"))
        Path(args.out).mkdir(parents=True, exist_ok=True)      # checked creatable by check_args
        (Path(args.out) / "spec.toml").write_text(text, encoding="utf-8")
        out["spec_overlay"] = str(Path(args.out) / "spec.toml")
    if args.out:
        d = Path(args.out)
        d.mkdir(parents=True, exist_ok=True)
        (d / "result.json").write_text(json.dumps(out, indent=2), encoding="utf-8")
    _warn(res.warnings, args.log)
    if args.json:
        print(json.dumps(out))
        return 0

    def pm(name, unit="", scale=1.0, fmt=".4g"):
        v, s = p[name] * scale, se.get(name)
        return f"{v:{fmt}}" + (f" +- {s * scale:.2g}" if s is not None and math.isfinite(s) else "") + unit
    print(f"identify {args.log}: ball row, {n} samples at {1 / res.dt_s:.4g} Hz, {(n - 1) * res.dt_s:.3f} s of log "
          f"(fitted on the first {res.n_estimation}, {res.n_validation} held out)")
    print("  x'' = k sin(alpha(t - tau) - alpha0) - c x' - p x   (alpha: the column " + angle + ")")
    print(f"    ball gain k       {pm('ball_gain_m_s2_per_rad', ' m/s^2/rad')}")
    print(f"    rolling factor    {pm('rolling_factor')}  (g / k)")
    print(f"    angle offset      {pm('angle_offset_rad', ' deg', 180 / math.pi)}")
    print(f"    delay             {pm('delay_s', ' ms', 1e3)}")
    print(f"    damping c         {pm('damping_per_s', ' 1/s')}")
    if res.details.get("position_term_used"):
        print(f"    position term p   {pm('position_term_per_s2', ' 1/s^2')}")
    where = "held-out part" if res.n_validation else "identification data"
    pf = ", ".join(f"{k}-step {v:.1f} %" for k, v in res.prediction_fit_pct.items())
    bf = ", ".join(f"{k}-step {v:.1f} %" for k, v in res.baseline_fit_pct.items())
    print(f"  prediction fit on the {where}: {pf}")
    print(f"  the same predictor without the beam angle (k = 0): {bf}")
    print(f"  prediction noise (innovation std) {1e3 * res.details['innovation_std_m']:.3g} mm")
    if args.write_spec:
        print(f"  spec overlay written to {out['spec_overlay']} (use --spec {out['spec_overlay']})")
    if args.out:
        print(f"  wrote {Path(args.out) / 'result.json'}")
    if res.warnings:
        print(f"  {len(res.warnings)} warning(s), also on stderr: do not trust this result as it is")
    return 0
