"""``ballbeam montecarlo``: robustness of a design over many perturbed twins (mujoco.batch)."""

from __future__ import annotations

import argparse
import json

from ._args import add_out_arg, add_physics_dt_arg, add_progress_arg, add_spec_arg, add_workers_arg
from ._progress import progress_bar


def add_parser(sub, name: str) -> argparse.ArgumentParser:
    p = sub.add_parser(
        name, help="run many twins with perturbed parameters under one design (mujoco.batch)",
        description="Monte-Carlo robustness: NSIM twins, each with its own ball mass, beam and motor inertia, "
                    "damping, friction and position-sensor gain, under one vectorised controller; prints the "
                    "fraction that settle and the spread of the metrics.")
    p.add_argument("--controller", default=None,
                   help="a thesis preset (default 4.6) or a linear design JSON (state feedback or observer, e.g. "
                        "examples/ars_design.json); a lever-arm spec (bb01): lqr (its default), lqr-ee222 or "
                        "its design JSON of 'ballbeam design --spec bb01 --save'")
    p.add_argument("--nsim", type=int, default=100,
                   help="number of perturbed twins (default 100: about 1.5 min on the 2-core development machine "
                        "at the default 0.25 ms physics step and 20 s, about 1.7 CPU-s a twin; --nsim 1000: about "
                        "15 min; --physics-dt 0.001 about halves it)")
    p.add_argument("--duration", type=float, default=20.0, help="run length (s)")
    p.add_argument("--reference", type=float, default=None,
                   help="reference step (m) (default 0.2; on a lever-arm spec 0.1, about half its 0.19 m travel)")
    p.add_argument("--spread", type=float, default=1.0, help="scale all relative standard deviations by this")
    p.add_argument("--seed", type=int, default=0, help="seed of the parameter draws and the noise")
    add_physics_dt_arg(p, "the twins", extra="--physics-dt 0.001 about halves the time")
    p.add_argument("--deadzone-comp", choices=["on", "off"], default=None,
                   help="compensate the motor's dead zone with the Table 6.2 lookup (Sec. 6.3) (default on; "
                        "a lever-arm spec's LQR has none, and refuses the option)")
    p.add_argument("--engine", choices=["local", "ray"], default="local",
                   help="local: one mujoco.batch here; ray: Ray tasks of batched chunks with per-simulation seeds "
                        "(the runs of `ballbeam robustness --families parameters`, not the local engine's draws)")
    add_workers_arg(p)
    p.add_argument("--address", default=None,
                   help="with --engine ray: join this Ray cluster (e.g. HEAD:6379 or 'auto') (default: start a local one)")
    add_out_arg(p, "runs.csv (one row per twin: its parameters and metrics) and summary.json (the --json object)")
    p.add_argument("--json", action="store_true",
                   help="print the summary as one JSON object: the perturbation, the fractions settled and off the "
                        "beam, and per metric the median, 5 and 95 %% points, maximum and bad extreme (worst)")
    add_progress_arg(p)
    add_spec_arg(p)
    return p


def run(args) -> int:
    from ._validate import check_args, check_spec_rate, physics_dt
    check_args(args)
    if args.address is not None and args.engine != "ray":   # an option that would do nothing: refused
        from ._errors import UserError
        raise UserError("--address joins a Ray cluster: it needs --engine ray")
    from dataclasses import asdict, fields

    from ballbeam.control.presets import PRESETS, DesignError
    from ballbeam.models.spec import load_spec
    from ballbeam.twin.montecarlo import Perturbation, monte_carlo
    from ballbeam.twin.scenario import Reference, Scenario, ScenarioError

    spec = load_spec(args.spec)
    lever = spec.layout == "lever_arm"
    if args.controller is None:
        from ballbeam.control.construct import default_controller
        args.controller = default_controller(spec)
    if lever:
        from ballbeam.control.construct import ControllerOptions, build_controller

        from .cli import UserError
        if args.deadzone_comp is not None:
            raise UserError(f"--deadzone-comp: a lever-arm spec ({args.spec}) has no dead-zone compensation to set")
        build_controller(args.controller, spec, 1.0 / spec.sampling.control_rate_Hz,
                         ControllerOptions(voltage_limit_V=spec.motor_voltage_limit_V))   # DesignError: one line
    else:
        from ballbeam.twin.robustness.chunk import linear_design
        design = linear_design(spec, args.controller)     # a preset or a linear design file (e.g. ARS's)
        if design is None:
            raise DesignError(f"--controller {args.controller!r}: montecarlo runs one vectorised linear design: "
                              f"a preset ({', '.join(PRESETS)}) or a state-feedback or observer design file "
                              f"(`ballbeam robustness` runs the others)")
    deadzone = args.deadzone_comp != "off"
    if args.reference is None:
        from ballbeam.twin.robustness.study import default_reference_m
        args.reference = default_reference_m(spec)
    if not 1 <= args.nsim <= 100000:
        raise ScenarioError(f"--nsim must lie in 1..100000, got {args.nsim}")
    if not args.spread >= 0:
        raise ScenarioError("--spread must not be negative")
    check_spec_rate(spec, None, args.duration, copies=args.nsim, bytes_per_sample=24)   # x, theta, u per twin
    dt = 1.0 / spec.sampling.control_rate_Hz
    Scenario(duration_s=args.duration, reference=Reference(amplitude=args.reference)).validate(spec, dt)
    h = physics_dt(args.physics_dt, dt)
    pert = Perturbation(**{f.name: getattr(Perturbation(), f.name) * args.spread for f in fields(Perturbation)})
    if args.engine == "ray":
        _check_ray(args)
    import sys
    print(f"montecarlo: running {args.nsim} twins x {args.duration:g} s under {args.controller} "
          f"({args.engine} engine) ...", file=sys.stderr, flush=True)
    if args.engine == "ray":
        res = _run_ray(args, spec, pert, h)
    else:
        with progress_bar(f"{args.nsim} twins", unit="step", enabled=not args.no_progress) as bar:
            res = monte_carlo(spec, args.controller if lever else design, nsim=args.nsim, duration_s=args.duration,
                              reference_m=args.reference, perturbation=pert, seed=args.seed, nthread=args.workers,
                              deadzone_comp=deadzone, physics_dt_s=h, progress=bar)
    out = {"controller": args.controller, "perturbation": asdict(pert), **res.summary()}
    for k, v in out.items():
        if isinstance(v, dict) and "median" in v and k in res.metrics:
            v["worst"] = worst(k, res.metrics[k])
    if args.out:
        _write_out(args.out, res, out)
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"{args.nsim} twins, {args.controller}, {args.duration:g} s, reference {args.reference} m: "
          f"{1e3 * out['physics_dt_s']:g} ms physics: {100 * out['fraction_settled']:.1f} % settle to 5 %, {100 * out['fraction_left_beam']:.1f} % reach an end stop "
          f"({res.wall_time_s:.1f} s wall)")
    for k, v in out.items():
        if k in ("step_count", "steps_settled_5"):
            continue      # one step per twin; fraction_settled above says how many settle
        if isinstance(v, dict) and "worst" in v and v["worst"] is not None:
            from ballbeam.control.metrics import WORST
            label = {"max": "max", "min": "min", "abs": "max |.|", "count": "max"}[WORST.get(k, "max")]
            print(f"  {k:22s} median {v['median']:9.4f}   5-95 % [{v['p5']:9.4f}, {v['p95']:9.4f}]   "
                  f"{label:>7s} {v['worst']:9.4f}")
    if args.out:
        print(f"  wrote {args.out}/runs.csv and {args.out}/summary.json")
    return 0


def _write_out(folder, res, summary: dict) -> None:
    """``DIR/runs.csv`` (one row per twin: ``sim``, its parameters, its metrics; an undefined metric is an
    empty cell) and ``DIR/summary.json`` (the ``--json`` object)."""
    import csv
    import math
    from pathlib import Path

    d = Path(folder)
    d.mkdir(parents=True, exist_ok=True)      # checked creatable by check_args
    cols = list(res.parameters) + list(res.metrics)
    with open(d / "runs.csv", "w", encoding="utf-8", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["sim", *cols])
        for i in range(res.nsim):
            row = [i]
            for k in cols:
                v = float((res.parameters.get(k) if k in res.parameters else res.metrics[k])[i])
                row.append(repr(v) if math.isfinite(v) else "")
            w.writerow(row)
    (d / "summary.json").write_text(json.dumps(summary, indent=1) + "\n", encoding="utf-8")


def _check_ray(args) -> None:
    """What --engine ray needs, checked before any work: compensation on, Ray installed, the address."""
    from ballbeam.twin.robustness.engines import EngineError, check_ray

    from .cli import UserError

    if args.deadzone_comp == "off":
        raise UserError("--engine ray runs with dead-zone compensation on; drop --deadzone-comp off")
    try:
        check_ray(args.address)
    except EngineError as exc:
        raise UserError(str(exc)) from None


def _run_ray(args, spec, pert, physics_dt_s):
    """The perturbed twins as Ray tasks (the robustness study's ``parameters`` family)."""
    from ballbeam.twin.batch_loop import cores as _cores
    from ballbeam.twin.robustness.engines import EngineError
    from ballbeam.twin.robustness.study import StudyOptions, as_monte_carlo, run_study

    from .cli import UserError

    try:
        so = StudyOptions(controllers=(args.controller,), families=("parameters",), nsim=args.nsim,
                          duration_s=args.duration, seed=args.seed, reference_m=args.reference, engine="ray",
                          workers=args.workers or _cores(), address=args.address, perturbation=pert,
                          physics_dt_s=physics_dt_s)
        with progress_bar(f"{args.nsim} twins", unit="sim", enabled=not args.no_progress) as bar:
            return as_monte_carlo(run_study(spec, so, progress=bar), args.duration)
    except EngineError as exc:
        raise UserError(str(exc)) from None


def worst(name: str, values) -> float | None:
    """The bad extreme of a metric over the runs where it is defined (:data:`~ballbeam.control.metrics.WORST`):
    the minimum of ``tilt_min_deg``, the largest magnitude of ``steady_state_error_m``, else the maximum."""
    import numpy as np

    from ballbeam.control.metrics import WORST

    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if not v.size:
        return None
    how = WORST.get(name, "max")
    if how == "min":
        return float(v.min())
    if how == "abs":
        return float(v[np.argmax(np.abs(v))])
    return float(v.max())
