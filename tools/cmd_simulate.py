"""``ballbeam simulate``: run a controller on the twin (or the nonlinear or linear model)."""

from __future__ import annotations

import argparse
import json

from ._args import add_controller_args, add_out_arg, add_physics_dt_arg, add_spec_arg, parse_numbers

CHAIN_FLAGS = ("dac", "command_limit", "command_filter", "amplifier_limit", "friction", "inductance",
               "sensor_filter", "adc", "encoder", "noise")


def add_scenario_args(p: argparse.ArgumentParser) -> None:
    """Scenario and chain options, shared by simulate, render and rig run."""
    g = p.add_argument_group("scenario")
    g.add_argument("--reference", type=float, default=0.2, help="reference ball position (m), or the amplitude")
    g.add_argument("--reference-kind", choices=["step", "square", "ramp", "sine"], default="step",
                   help="shape of the reference: a step to --reference, a square wave or sine of amplitude "
                        "--reference and --period, or a ramp to --reference over --period")
    g.add_argument("--reference-offset", type=float, default=0.0, help="offset of square/sine, start of ramp (m)")
    g.add_argument("--period", type=float, default=10.0, help="period of square/sine, length of ramp (s)")
    g.add_argument("--step-time", type=float, default=0.0, help="time of the reference step (s)")
    g.add_argument("--duration", type=float, default=20.0, help="run length (s)")
    g.add_argument("--x0", type=float, default=0.0, help="initial ball position (m)")
    g.add_argument("--push", metavar="TIME,FORCE[,DURATION]",
                   help="push the ball along the beam: at TIME s with FORCE N for DURATION s (0.05 s when not given) "
                        "(default: no push)")
    g.add_argument("--excitation", metavar="FILE_OR_SPEC",
                   help="excitation added to the controller output (V): a CSV/text file of one value per "
                        "sample (or an 'e' column), or a generator spec such as thesis:5.3.1,rms=1 or "
                        "noise:rms=1,cutoff=12,order=8 (docs/identification.md) (default: none)")
    g.add_argument("--dt", type=float, default=None, help="control period (s); default 1/spec control rate (1 kHz)")
    add_physics_dt_arg(g)
    g.add_argument("--delay", type=float, default=0.0, help="computation delay (s), a multiple of the physics step")
    g.add_argument("--voltage-limit", type=float, default=None,
                   help="controller's voltage limit (V); default the motor's 24 V (thesis simulations: 4.5)")
    g.add_argument("--seed", type=int, default=0, help="noise seed (same seed, same run)")
    c = p.add_argument_group("signal chain (all on by default: the rig as built)")
    for name in CHAIN_FLAGS:
        c.add_argument(f"--no-{name.replace('_', '-')}", action="store_true", dest=f"no_{name}",
                       help=f"switch off: {name.replace('_', ' ')}")
    c.add_argument("--ideal", action="store_true", help="switch off the whole chain: the controller sees the true state")


def scenario_from_args(args, spec, dt_s: float):
    """(Scenario, Chain) from the parsed arguments; ScenarioError for bad values."""
    from ballbeam.twin.scenario import Push, Reference, Scenario, ScenarioError
    from ballbeam.twin.sim import IDEAL, Chain

    push = None
    if args.push:
        vals = parse_numbers(args.push, "--push")
        if len(vals) not in (2, 3):
            raise ScenarioError("--push takes TIME,FORCE[,DURATION]")
        push = Push(time_s=vals[0], force_N=vals[1], duration_s=vals[2] if len(vals) == 3 else 0.05)
    ref = Reference(kind=args.reference_kind, amplitude=args.reference, offset=args.reference_offset,
                    start_s=args.step_time, period_s=args.period)
    exc = None
    if args.excitation:
        exc = _excitation(args.excitation, int(round(args.duration / dt_s)) if args.duration > 0 else 0, dt_s, args.seed)
    sc = Scenario(duration_s=args.duration, reference=ref, x0_m=args.x0, push=push, excitation_V=exc)
    if args.ideal:
        chain = IDEAL
    else:
        chain = Chain(**{name: not getattr(args, f"no_{name}") for name in CHAIN_FLAGS})
    from dataclasses import replace
    if not (args.delay >= 0):
        raise ScenarioError(f"--delay must not be negative, got {args.delay}")
    chain = replace(chain, delay_s=args.delay)
    h = getattr(args, "physics_dt", None)
    if h is not None:
        from ._validate import physics_dt
        chain = replace(chain, physics_dt_s=physics_dt(h, dt_s))
    sc.validate(spec, dt_s)
    return sc, chain


def _excitation(text: str, n: int, dt_s: float, seed: int):
    from ballbeam.control.excitation import load_excitation
    from ballbeam.twin.scenario import ScenarioError

    try:
        return load_excitation(text, n, dt_s, seed)
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None


def add_parser(sub, name: str) -> argparse.ArgumentParser:
    p = sub.add_parser(
        name, help="run a controller on the twin, the nonlinear or the linear model",
        description="Run a closed-loop scenario. With no arguments: the thesis' best design (reduced-order "
                    "LQR + LQG, Sec. 4.6) on the MuJoCo twin, a 0.2 m step for 20 s, with the rig's signal chain.")
    add_controller_args(p)
    p.add_argument("--plant", choices=["twin", "nonlinear", "linear"], default="twin",
                   help="twin: the MuJoCo model with the rig's signal chain; nonlinear: the thesis' equations "
                        "(Sec. 3.3); linear: the linearised model (Sec. 3.4)")
    add_scenario_args(p)
    add_out_arg(p, "run.csv and run.meta.json (the run log) and run.png")
    p.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
    add_spec_arg(p)
    return p


def run(args) -> int:
    from ._validate import check_args, check_spec_rate
    check_args(args)
    from ballbeam.models.spec import load_spec
    from ballbeam.twin.sim import simulate

    from ._args import controller_from_args

    spec = load_spec(args.spec)
    dt = args.dt if args.dt is not None else 1.0 / spec.sampling.control_rate_Hz
    check_spec_rate(spec, dt, args.duration)
    sc, chain = scenario_from_args(args, spec, dt)
    vlim = args.voltage_limit if args.voltage_limit is not None else spec.motor_voltage_limit_V
    from ballbeam.twin.scenario import ScenarioError
    if not vlim > 0:
        raise ScenarioError(f"--voltage-limit must be positive, got {vlim}")
    friction = args.plant != "linear" and not (args.ideal or args.no_friction)
    ctrl, desc = controller_from_args(args, spec, dt, vlim, plant_has_friction=friction, reference=sc.reference)
    r = simulate(spec, ctrl, sc, plant=args.plant, chain=chain, seed=args.seed)
    r.meta["controller"] = desc
    m = r.metrics()
    if spec.layout == "lever_arm":       # Quanser's BB01: the EE222 benchmark's score as a metric of the run
        from ballbeam.twin.ee222 import ee222_metrics
        m.update(ee222_metrics(r))
    if args.out:
        from pathlib import Path

        from ballbeam.twin.plots import plot_run
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        r.write_log(out / "run.csv")
        plot_run(r.data, out / "run.png", title=f"{args.controller} on the {args.plant} "
                                                   f"(reference {args.reference} m)")
    name = desc["name"] if spec.layout == "lever_arm" else args.controller
    if args.json:
        print(json.dumps({"controller": name, "plant": args.plant, "physics_dt_s": r.meta["physics_dt_s"], **m}))
        return 0
    print(f"{name} on the {args.plant}: {sc.duration_s:g} s, reference {args.reference_kind} "
          f"{args.reference} m, seed {args.seed}, physics step {r.meta['physics_dt_s'] * 1e3:g} ms, "
          f"dead-zone compensation {'on' if desc['deadzone_comp'] else 'off'}")
    for k, v in m.items():
        if isinstance(v, float):
            print(f"  {k:24s} {v:10.4f}")
        else:
            print(f"  {k:24s} {v!s:>10}")
    if args.out:
        print(f"  wrote {args.out}/run.csv and {args.out}/run.png")
    return 0
