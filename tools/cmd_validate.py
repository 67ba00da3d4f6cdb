"""``ballbeam validate-linearisation``: the MuJoCo model's linearisation against the 4-state model."""

from __future__ import annotations

import argparse

from ._args import add_physics_dt_arg, add_progress_arg, add_save_arg, add_spec_arg


def add_parser(subparsers, name: str) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        name, help="linearise the MuJoCo model and sweep amplitudes against the linear model",
        description="Finite-difference linearisation of the MuJoCo model at the level equilibrium, set "
                    "against the analytic 4-state model (physical and thesis sign of the coupling), and "
                    "nonlinear responses for beam amplitudes 5-40 deg, open loop and closed loop.")
    add_spec_arg(p)
    p.add_argument("--preset", default="5.3.1", help="state-feedback preset of the closed-loop sweep (default 5.3.1)")
    add_physics_dt_arg(p, "the 'as run' linearisation")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_save_arg(p, "a PNG of the errors and responses", metavar="FILE.png")
    add_progress_arg(p)
    return p


def _fmt_matrix(M) -> str:
    return "\n".join("  [" + ", ".join(f"{v:10.4f}" for v in row) + "]" for row in M)


def run(args) -> int:
    from ._validate import check_args
    check_args(args)
    import json

    from ballbeam.control.presets import PRESETS
    from ballbeam.models.spec import load_spec
    from ballbeam.tools.cli import UserError
    from ballbeam.twin import validate

    spec = load_spec(args.spec)
    if spec.layout == "lever_arm":      # Quanser's BB01 (--spec bb01)
        if args.save:
            raise UserError(f"--save: the lever-arm report ({args.spec}) has no plot; drop --save")
        from ._lever import run_validate
        return run_validate(args, spec)
    if args.preset not in PRESETS or PRESETS[args.preset].structure != "state_feedback":
        sf = [k for k, v in PRESETS.items() if v.structure == "state_feedback"]
        raise UserError(f"--preset must be a state-feedback preset ({', '.join(sf)}), got {args.preset!r}")
    from ._validate import check_spec_rate, physics_dt
    h = physics_dt(args.physics_dt, check_spec_rate(spec))
    from ._progress import progress_bar
    with progress_bar("validate-linearisation", unit="part", enabled=not args.no_progress) as bar:
        rep = validate.report(spec, preset_name=args.preset, with_traces=bool(args.save), physics_dt_s=h,
                              progress=bar)
    if args.save:
        from pathlib import Path
        Path(args.save).parent.mkdir(parents=True, exist_ok=True)   # checked creatable by check_args
        validate.plot(rep, args.save)
    rep.pop("_traces", None)
    if args.json:
        print(json.dumps(rep))
        return 0
    print("MuJoCo model linearised at the level equilibrium (friction off), state [x, x_dot, theta, theta_dot]:")
    print("A_mujoco =\n" + _fmt_matrix(rep["A_mujoco"]))
    print("B_mujoco = " + ", ".join(f"{r[0]:.4f}" for r in rep["B_mujoco"]))
    print(f"largest entry error against the physically signed model: {100 * rep['max_relative_error']:.3f} %")
    print(f"largest entry error against the thesis' printed sign:    {100 * rep['max_relative_error_thesis']:.1f} %")
    c = rep["coupling_A30"]
    print(f"A[3,0]: MuJoCo {c['mujoco']:+.4f}, physical {c['physical']:+.4f}, thesis {c['thesis']:+.4f} "
          "-> the thesis' sign is the odd one")
    if rep["extra_entries"]:
        print("entries the analytic model lacks: " +
              ", ".join(f"{e['entry']} = {e['value']:+.4f}" for e in rep["extra_entries"]))
    ar = rep["as_run"]
    print(f"\nthe twin as run ({ar['physics_dt_s'] * 1e3:g} ms physics step, {ar['dt_s'] * 1e3:g} ms control period), "
          "continuous-time equivalent:")
    print("A_as_run =\n" + _fmt_matrix(rep["A_as_run"]))
    print("B_as_run = " + ", ".join(f"{r[0]:.4f}" for r in rep["B_as_run"]))
    print(f"largest error of a significant entry against the small-step limit: {100 * ar['max_significant_error']:.2f} %")
    print(f"\namplitude sweep ({rep['error_metric']}; closed loop: preset {rep['preset']}):")
    print("  A (deg)  open loop  closed loop  closed vs MuJoCo-linear")
    for r in rep["amplitudes"]:
        print(f"  {r['amplitude_deg']:7.1f}  {100 * r['open_loop_error']:8.2f} %  {100 * r['closed_loop_error']:9.2f} %"
              f"  {100 * r.get('closed_loop_error_vs_mujoco_linear', float('nan')):9.2f} %")
    def show(v):
        return "not within the sweep" if v is None else f"{v:g} deg"
    print(f"5 % passed: open loop at {show(rep['open_loop_passes_5pct_at_deg'])}, closed loop at "
          f"{show(rep['closed_loop_passes_5pct_at_deg'])} (against MuJoCo's own linearisation at "
          f"{show(rep['closed_loop_vs_mujoco_linear_passes_5pct_at_deg'])})")
    if args.save:
        print(f"plot: {args.save}")
    return 0
