"""``ballbeam design``: the thesis' gain presets and free designs."""

from __future__ import annotations

import argparse
import json

from ._args import add_save_arg, add_spec_arg, parse_numbers


def add_parser(sub, name: str) -> argparse.ArgumentParser:
    p = sub.add_parser(
        name, help="compute controller and observer gains (thesis presets or free designs)",
        description="Compute gains on the spec's linear model. --preset reproduces a design of the thesis "
                    "(4.4.1 4.4.2 4.5.1 4.5.2 4.6 5.3.1 5.4.1 5.5.1); otherwise give --method and its "
                    "poles or weights. Convention: u = -K x - ki * integral(x - r).")
    p.add_argument("--preset", help="thesis section of a design, e.g. 4.6; a lever-arm spec (bb01): lqr (its "
                                    "physical model, the default there) or lqr-ee222 (EE222's simplified model) "
                                    "(default: none on the thesis' rig: give --preset or --method)")
    p.add_argument("--structure", choices=["state_feedback", "full_observer", "reduced_observer", "mpc",
                                            "feedback_linearisation", "sliding_mode"], default="state_feedback",
                   help="controller structure: full state feedback, a full- or reduced-order observer, MPC, "
                        "feedback linearisation or sliding mode")
    p.add_argument("--horizon", type=int, help="mpc: prediction horizon in MPC periods (default 15)")
    p.add_argument("--mpc-rate", type=float, help="mpc: rate of the MPC (Hz) in the 1 kHz loop (default 50)")
    p.add_argument("--eta", type=float, help="sliding_mode: switching gain (V) (default 3)")
    p.add_argument("--method", choices=["acker", "place", "lqr"], default=None,
                   help="gain design: Ackermann's formula or place for --poles, lqr for --Q and --R; needed "
                        "unless --preset is given (the mpc, feedback_linearisation and sliding_mode structures "
                        "take none) (default: none, the preset's)")
    p.add_argument("--poles", help="closed-loop poles, comma separated (integral pole last), e.g. -2,-2,-5,-1,-10 "
                                   "(default: none, needed by acker and place; feedback_linearisation: -2,-2.5,-3,-15, "
                                   "the error dynamics; sliding_mode: -1.5,-2,-2.5, the sliding motion)")
    p.add_argument("--Q", help="LQR state weights: diagonal entries, comma separated (default: none, needed by lqr; "
                               "mpc and feedback_linearisation's linear fallback: 10,1,10,1; a lever-arm spec: "
                               "q_x[,q_i], the weights on x^2 and on the integral of its error, 1800,2000)")
    p.add_argument("--R", type=float, help="LQR input weight (default: none, needed by lqr; mpc and "
                                           "feedback_linearisation: 0.05; a lever-arm spec: on u^2, 5, EE222's score)")
    p.add_argument("--no-integral", action="store_true", help="no integral action")
    p.add_argument("--observer", choices=["place", "diagonal", "lqe"],
                   help="observer gain method, needed by the observer structures: place or diagonal (reduced order "
                        "only: one pole per estimated state) for --observer-poles or --observer-scale, lqe for "
                        "--Qn and --Rn (default: none, state feedback has no observer)")
    p.add_argument("--observer-poles", help="observer poles, comma separated (default: none, give them or "
                                            "--observer-scale for place and diagonal)")
    p.add_argument("--observer-scale", type=float,
                   help="observer poles = this x the feedback poles (default: none, --observer-poles)")
    p.add_argument("--G", help="LQG process-noise input: B or A_ba (reduced order) (default: the identity, noise "
                               "on every estimated state)")
    p.add_argument("--Qn", type=float, help="LQG process noise intensity (default: none, needed by lqe)")
    p.add_argument("--Rn", help="LQG measurement noise covariance: diagonal entries for x and theta (default: none, "
                                "needed by lqe)")
    p.add_argument("--coupling", choices=["physical", "thesis"], default=None,
                   help="sign of the ball's torque on the beam (default: physical; a preset: the thesis' sign)")
    p.add_argument("--back-emf", choices=["KKe", "K2"], default=None,
                   help="electrical damping K*Ke/R or K^2/R (default: KKe; a preset: its own)")
    p.add_argument("--dt", type=float, help="also give the zero-order-hold discrete realisation at this sample time "
                                            "(s) (default: continuous time only; the mpc, feedback_linearisation and "
                                            "sliding_mode structures and a lever-arm spec: the spec's control period)")
    add_save_arg(p, "the design request as JSON, for --controller FILE", metavar="FILE.json")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_spec_arg(p)
    return p


def request_from_args(args):
    """The DesignSpec described by the arguments (a preset or a free design)."""
    from dataclasses import replace

    from ballbeam.control.linear import ModelVariant
    from ballbeam.control.presets import PRESETS, DesignError, DesignSpec

    if args.preset:
        if args.preset not in PRESETS:
            raise DesignError(f"unknown preset {args.preset!r}; presets: {', '.join(PRESETS)}")
        ds = PRESETS[args.preset]
        if args.coupling or args.back_emf:
            ds = replace(ds, variant=replace(ds.variant, coupling=args.coupling or ds.variant.coupling,
                                             back_emf=args.back_emf or ds.variant.back_emf))
        return args.preset, ds
    if args.method is None:
        raise DesignError("give --preset or --method (acker, place, lqr)")
    order = "reduced" if args.structure == "reduced_observer" else "standard"
    variant = ModelVariant(args.coupling or "physical", args.back_emf or "KKe", order)
    G = args.G
    ds = DesignSpec(
        structure=args.structure, variant=variant, method=args.method,
        poles=parse_numbers(args.poles, "--poles", complex_ok=True),
        Q=parse_numbers(args.Q, "--Q"), R=args.R, integral=not args.no_integral,
        observer_method=args.observer, observer_poles=parse_numbers(args.observer_poles, "--observer-poles", complex_ok=True),
        observer_scale=args.observer_scale, G=G, Qn=args.Qn, Rn=parse_numbers(args.Rn, "--Rn"),
        label="free design")
    return "custom", ds


_NONLINEAR = ("mpc", "feedback_linearisation", "sliding_mode")


def _confirm_save(path) -> None:
    """One line on stderr for --save with --json (stdout holds the JSON object)."""
    import sys
    print(f"design: saved to {path} (use --controller {path})", file=sys.stderr)


def _fmt(v) -> str:
    import numpy as np
    return np.array2string(np.asarray(v), precision=5, suppress_small=True, max_line_width=120)


def run(args) -> int:
    from ._validate import check_args
    check_args(args)
    from ballbeam.models.spec import load_spec

    if args.spec is not None and load_spec(args.spec).layout == "lever_arm":     # Quanser's BB01 (--spec bb01)
        from ._lever import run_design
        return run_design(args, load_spec(args.spec))
    if args.structure not in _NONLINEAR and not args.preset and args.method is None:
        from .cli import UserError       # before python-control is imported (seconds): the mistake is quick
        raise UserError("give --preset or --method (acker, place, lqr)")
    import numpy as np

    from ballbeam.control.presets import design
    if args.structure in _NONLINEAR:
        from ballbeam.control.nonlinear_design import design_command
        rc = design_command(args)
        if args.save and args.json:      # stdout is the JSON object: the confirmation goes to stderr
            _confirm_save(args.save)
        return rc
    spec = load_spec(args.spec)
    name, ds = request_from_args(args)
    d = design(spec, ds, name=name)
    out = d.to_json()
    from ballbeam.control.linear import controllability, observability
    ctr, obs = controllability(d.A, d.B), observability(d.A, d.C)
    out["controllability"] = ctr._asdict()
    out["observability"] = obs._asdict()
    if args.dt is not None:
        if not args.dt > 0:
            from ballbeam.control.presets import DesignError
            raise DesignError("--dt must be positive")
        from ballbeam.control import design as dz
        Aa, Ba = (dz.integral_augment(d.A, d.B, d.C[:1]) if d.ki is not None else (d.A, d.B))
        Ad, Bd = dz.discretize(Aa, Ba, args.dt)
        Kf = np.hstack([d.K, [[d.ki]]]) if d.ki is not None else d.K
        zp = np.linalg.eigvals(Ad - Bd @ Kf)
        out["discrete"] = {"dt_s": args.dt, "Ad": Ad.tolist(), "Bd": Bd.ravel().tolist(),
                           "poles_z": [[float(z.real), float(z.imag)] for z in zp]}
    if args.save:
        from dataclasses import asdict
        req = asdict(ds)
        for key in ("poles", "observer_poles"):
            if req[key] is not None:
                req[key] = [str(v) if isinstance(v, complex) else v for v in req[key]]
        from pathlib import Path
        Path(args.save).parent.mkdir(parents=True, exist_ok=True)   # checked creatable by check_args
        with open(args.save, "w", encoding="utf-8") as fh:
            json.dump(req, fh, indent=2)
    if args.json:
        print(json.dumps(out))
        if args.save:
            _confirm_save(args.save)
        return 0
    print(f"design {name}: {ds.label or ds.structure}")
    print(f"  model: coupling={d.variant.coupling}, back-EMF={d.variant.back_emf}, states={list(d.state_names)}")
    print(f"  controllability: rank {ctr.rank} (PBH {ctr.pbh_rank}), condition {ctr.condition:.3g}; "
          f"observability: rank {obs.rank} (PBH {obs.pbh_rank}), condition {obs.condition:.3g}")
    print(f"  K  = {_fmt(d.K.ravel())}   (u = -K x{' - ki xI' if d.ki is not None else ''})")
    if d.structure == "reduced_observer":
        print(f"  ka = {_fmt(d.K.ravel()[:2])}, kb = {_fmt(d.K.ravel()[2:])}")
    if d.ki is not None:
        print(f"  ki = {d.ki:.5g}")
    if d.L is not None:
        print("  L  =\n    " + _fmt(d.L).replace("\n", "\n    "))
    print(f"  closed-loop poles:  {_fmt(d.poles)}")
    if d.observer_poles is not None:
        print(f"  observer poles:     {_fmt(d.observer_poles)}")
    if args.dt is not None:
        print(f"  discrete poles (dt={args.dt} s): {_fmt(np.array([complex(*z) for z in out['discrete']['poles_z']]))}")
    if args.save:
        print(f"  saved to {args.save} (use --controller {args.save})")
    return 0
