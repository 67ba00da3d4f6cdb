"""``ballbeam identify``: the plant's parameters from a run log (Ch. 5)."""

from __future__ import annotations

import argparse

from ._args import add_spec_arg, parse_numbers


def add_parser(sub, name: str) -> argparse.ArgumentParser:
    p = sub.add_parser(
        name, help="identify the plant from a run log (grey box, structured, black box)",
        description="Estimate A, B of the plant (states x, x', theta, theta'; input u) from a run log or any CSV "
                    "with columns t, u, x, theta (and e, the excitation, for closed-loop runs). Prints the "
                    "estimates with standard errors and the fit per output (Ch. 5's definition).")
    p.add_argument("log", metavar="LOG.csv", help="run log (ballbeam format) or CSV with t,u,x,theta[,e]")
    p.add_argument("--method", choices=["grey", "structured", "black"], default=None,
                   help="grey box (physical parameters), structured state space (free entries) or black box "
                        "(subspace start, prediction-error refinement) (default: grey; structured on a lever-arm "
                        "spec such as bb01, which has no grey box yet)")
    p.add_argument("--feedback", metavar="K1,K2,K3,K4",
                   help="state-feedback gain of the run, u = -K x + e (standard order); the fit is then a "
                        "closed-loop simulation from e")
    p.add_argument("--controller", metavar="PRESET_OR_FILE",
                   help="the controller the run used (a thesis preset such as 5.3.1 or 5.5.1, or a design JSON); "
                        "the fit is then a closed-loop simulation with it, filters and observers included")
    p.add_argument("--fix", action="append", default=[], metavar="NAME=VALUE",
                   help="grey box: hold a parameter (rolling_factor, J_bm_kg_m2, damping_N_m_s_per_rad, "
                        "K_over_R_N_m_per_V, coupling_length_m) at a value; repeatable "
                        "(coupling_length_m=0 is the thesis' 4-state structure; with --friction also "
                        "coulomb_positive_N_m, coulomb_negative_N_m, rolling_resistance_coefficient)")
    p.add_argument("--friction", action="store_true",
                   help="grey box: fit the motor's friction law (models/friction.py: viscous, in A[3,3], and a Coulomb "
                        "level per direction) and the ball's rolling resistance on the wires with the other "
                        "parameters, for a log of a rig with its friction on; --write-spec then writes the "
                        "motor_friction fields (instead of motor.damping_N_m_s_per_rad) and "
                        "ball.rolling_resistance_coefficient")
    p.add_argument("--deadzone-comp", choices=["on", "off"], default="off",
                   help="whether the run's controller had the Table 6.2 dead-zone compensation (for the closed-loop "
                        "fit with --controller; the logged u is the compensated voltage either way)")
    p.add_argument("--chain", choices=["auto", "spec", "none"], default="auto",
                   help="the signal chain between plant and controller (position sensor low-pass, command "
                        "path): spec (the spec's electronics), none, or auto (default: the elements a twin log's "
                        "meta says were on, the spec's for a rig log, none for a plain CSV)")
    p.add_argument("--ball-model", choices=["exact", "linear"], default=None,
                   help="the ball row's kinematics: exact (rf x'' = g sin theta + x theta'^2 - c theta'') or linear "
                        "(default: exact, linear on a lever-arm spec such as bb01)")
    p.add_argument("--noise", choices=["auto", "armax", "oe"], default="auto",
                   help="disturbance model: auto (output error for the ball, estimated for the beam; default), "
                        "armax (estimated for both) or oe (output error)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--out", metavar="DIR", help="write result.json and coherence.png here")
    p.add_argument("--write-spec", metavar="FILE",
                   help="write a rig spec overlay with the identified parameters (for ballbeam simulate --spec)")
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
    if args.method == "grey":
        raise IdentificationError(f"the grey box's parameters (rf, J_bm, K/R, b, c) are the thesis' direct-drive "
                                  f"beam's; a lever-arm spec ({spec.source}) is identified with --method structured "
                                  f"or black")
    for flag, given in (("--fix", bool(args.fix)), ("--friction", args.friction), ("--write-spec", args.write_spec)):
        if given:
            raise IdentificationError(f"{flag} needs the grey box's parameters, which are the thesis' direct-drive "
                                      f"beam's; a lever-arm spec ({spec.source}) is identified with --method "
                                      f"structured or black")


def _chain(mode, meta, spec):
    from ballbeam.control.identify import LoopChain
    return LoopChain.from_log(spec, meta, mode)


def _coherence_plot(path, data, dt_s):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from ballbeam.control.identify import coherence

    src = data.get("e") if data.get("e") is not None else data["u"]
    name = "e" if data.get("e") is not None else "u"
    fig, ax = plt.subplots(figsize=(7, 4))
    for col in ("x", "theta"):
        f, c = coherence(src, data[col], dt_s)
        ax.plot(f, c, label=f"{name} -> {col}")
    ax.set_xscale("log")
    ax.set_xlim(max(f[1], 0.1), 0.5 / dt_s)
    ax.set_ylim(0, 1.05)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("coherence")
    ax.set_title("coherence (Hann 1024, 75 % overlap, no detrending)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    del np


def run(args) -> int:
    from ._validate import check_args
    check_args(args)
    import json
    from pathlib import Path

    import numpy as np

    from ballbeam.control.identify import coherence, identify, overlay_text
    from ballbeam.models.runlog import read_log
    from ballbeam.models.spec import load_spec

    spec = load_spec(args.spec)
    if spec.layout == "lever_arm":
        _require_lever_args(args, spec)
    elif args.method is None:
        args.method = "grey"
    K = parse_numbers(args.feedback, "--feedback")
    if args.friction and args.method != "grey":
        from .cli import UserError
        raise UserError(f"--friction fits the grey box's friction law; --method {args.method} has none")
    fixed = _fixed(args.fix, args.friction)
    meta, data = read_log(args.log)
    e = data.get("e")
    ctrl = None
    if args.controller:
        from ballbeam.tools._args import controller_from_args
        dt = float(np.median(np.diff(data["t"]))) if len(data["t"]) > 1 else 1e-3
        ctrl, _ = controller_from_args(args, spec, dt, spec.motor_voltage_limit_V)
    chain = _chain(args.chain, meta, spec)
    res = identify(data["t"], data["u"], data["x"], data["theta"], e, method=args.method,
                   feedback=K, controller=ctrl, reference=data.get("reference") if e is not None else None,
                   spec=spec, fixed=fixed, noise=args.noise, chain=chain, ball_model=args.ball_model,
                   friction=args.friction)
    out = res.to_json()
    out["log"] = str(args.log)
    out["chain"] = None if chain is None else chain.describe()
    if args.write_spec:
        text = overlay_text(res, spec, log_name=Path(args.log).name)
        Path(args.write_spec).write_text(text, encoding="utf-8")
        out["spec_overlay"] = str(args.write_spec)
        out["spec_overlay_note"] = ("the overlay maps A[1,2], A[3,0], A[3,3], B[3] to spec fields"
                                    + (" (the viscous part and both Coulomb levels to motor_friction)" if args.friction
                                       else "") + "; the coupling length c (A[1,0], A[1,3], B[1]) has no spec field "
                                    "and is not written")
    if args.out:
        d = Path(args.out)
        d.mkdir(parents=True, exist_ok=True)
        (d / "result.json").write_text(json.dumps(out, indent=2), encoding="utf-8")
        _coherence_plot(d / "coherence.png", data, res.dt_s)
    if args.json:
        print(json.dumps(out))
        return 0
    src = e if e is not None else data["u"]
    print(f"identify {args.log}: {args.method} box, {res.n_samples} samples at {1 / res.dt_s:g} Hz "
          f"({res.elapsed_s:.2f} s)")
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
        print("  (coupling_length_m c: x'' = (g theta - c theta'')/rf; no spec field, not written to --write-spec)")
    print(f"  fit ({res.fit_kind}): x {res.fit_percent['x']:.1f} %, theta {res.fit_percent['theta']:.1f} %")
    if "beam_decoupled_fit_percent" in res.details:
        print(f"  beam block with the friction, driven by the logged u and x: theta {res.details['beam_decoupled_fit_percent']:.1f} %")
    for col in ("x", "theta"):
        f, c = coherence(src, data[col], res.dt_s)
        band = (f > 0) & (f <= 12.0)
        print(f"  coherence {'e' if e is not None else 'u'} -> {col}: mean {float(np.mean(c[band])):.3f} over 0-12 Hz")
    if args.write_spec:
        print(f"  spec overlay written to {args.write_spec}")
    if args.out:
        print(f"  wrote {Path(args.out) / 'result.json'} and {Path(args.out) / 'coherence.png'}")
    return 0
