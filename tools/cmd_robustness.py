"""``ballbeam robustness``: controllers x families of perturbation, on the local batch or on Ray."""

from __future__ import annotations

import argparse
import json

from ._args import add_out_arg, add_physics_dt_arg, add_progress_arg, add_spec_arg, add_workers_arg


def add_parser(sub, name: str) -> argparse.ArgumentParser:
    p = sub.add_parser(
        name, help="robustness study: controllers x perturbation families, scored on one test (local or Ray)",
        description="Runs NSIM perturbed twins per controller and family (parameters, noise, delay, quantisation, "
                    "friction, all), writes runs.csv (one row per simulation), leaderboard.md and box plots "
                    "into --out. Each simulation draws from its own seed, so the rows do not depend on the engine. "
                    "--spec bb01 runs Quanser's lever-arm BB01 twins (its own controllers, step and 1 ms physics).")
    p.add_argument("--controllers", default=None,
                   help="comma list: presets, pid, mpc, feedback-linearisation, sliding-mode, design JSON files; "
                        "a lever-arm spec (bb01): lqr, lqr-ee222, its design JSON files "
                        "(default 4.4.2,4.6,pid; on a lever-arm spec lqr,lqr-ee222)")
    p.add_argument("--families", default=None,
                   help="comma list of parameters, noise, delay, quantisation, friction, all (default: every one)")
    p.add_argument("--nsim", type=int, default=100, help="simulations per controller and family")
    p.add_argument("--duration", type=float, default=20.0, help="run length (s)")
    p.add_argument("--reference", type=float, default=None,
                   help="reference step (m) (default 0.2; on a lever-arm spec 0.1, about half its 0.19 m travel)")
    p.add_argument("--seed", type=int, default=0, help="study seed: each simulation draws from SeedSequence(seed, (family, sim))")
    p.add_argument("--engine", choices=["local", "ray"], default="local",
                   help="local: mujoco.batch threads here; ray: Ray tasks, one batched chunk each")
    add_workers_arg(p)
    p.add_argument("--address", default=None,
                   help="with --engine ray: join this Ray cluster (e.g. HEAD:6379 or 'auto') (default: start a local one)")
    p.add_argument("--chunk-size", type=int, default=None,
                   help="simulations per chunk (default: all of a controller and family locally, nsim/workers on Ray)")
    add_physics_dt_arg(p, "the twins", extra="with the delay family it must divide 1 ms")
    add_out_arg(p, "runs.csv, leaderboard.md and the plots", required=True)
    p.add_argument("--overwrite", action="store_true", help="write into a non-empty --out (default: refuse)")
    p.add_argument("--no-plots", action="store_true", help="skip the box plots")
    p.add_argument("--json", action="store_true", help="print one JSON object (wall_time_s, engine, leaderboard)")
    add_progress_arg(p)
    add_spec_arg(p)
    return p


def run(args) -> int:
    from pathlib import Path

    from ._validate import check_args, check_spec_rate, integer, physics_dt
    from .cli import UserError

    check_args(args)
    from ballbeam.control.construct import ControllerOptions, build_controller
    from ballbeam.models.spec import load_spec
    from ballbeam.twin.robustness.families import DELAY_STEP_S, FAMILIES, family_note
    from ballbeam.twin.robustness.study import default_controllers, default_reference_m
    from ballbeam.twin.scenario import Reference, Scenario

    spec = load_spec(args.spec)
    text = ",".join(default_controllers(spec)) if args.controllers is None else args.controllers
    controllers = tuple(c.strip() for c in text.split(",") if c.strip())
    reference = default_reference_m(spec) if args.reference is None else args.reference
    families = FAMILIES if args.families is None else tuple(f.strip() for f in args.families.split(",") if f.strip())
    if not controllers:
        raise UserError("--controllers: give at least one controller")
    if len(set(controllers)) != len(controllers) or len(set(families)) != len(families):
        raise UserError("--controllers and --families must not repeat a name")
    bad = [f for f in families if f not in FAMILIES]
    if bad or not families:
        raise UserError(f"--families: unknown {', '.join(bad) or '(none given)'}; families: {', '.join(FAMILIES)}")
    integer("--nsim", args.nsim, lo=1, hi=100000, why="simulations per controller and family")
    if args.address and args.engine != "ray":
        raise UserError("--address joins a Ray cluster: it needs --engine ray")
    out = Path(args.out)
    if out.exists() and out.is_dir() and any(out.iterdir()) and not args.overwrite:
        raise UserError(f"--out {out}: is not empty; give a new folder or --overwrite")
    dt = check_spec_rate(spec, None, args.duration, copies=min(args.nsim, 100000), bytes_per_sample=2.4)
    Scenario(duration_s=args.duration, reference=Reference(amplitude=reference)).validate(spec, dt)
    h = physics_dt(args.physics_dt, dt)
    if {"delay", "all"} & set(families):
        from ballbeam.models.mjcf import physics_dt_s_for
        from ballbeam.twin.batch_loop import split_delay
        try:
            split_delay(DELAY_STEP_S, dt, physics_dt_s_for(spec, h))
        except ValueError:
            raise UserError(f"--physics-dt {h:g}: the delay family draws whole milliseconds; give a physics step "
                            "that divides 1 ms") from None
    opts = ControllerOptions(voltage_limit_V=spec.motor_voltage_limit_V, deadzone_comp="on")
    for c in controllers:       # each name builds here, before any work (DesignError: one line)
        build_controller(c, spec, dt, opts)
    if args.engine == "ray":
        from ballbeam.twin.robustness.engines import EngineError, check_ray
        try:
            check_ray(args.address)
        except EngineError as exc:
            raise UserError(str(exc)) from None

    from ballbeam.twin.batch_loop import cores as _cores
    from ballbeam.twin.robustness import StudyOptions, run_study, write_runs_csv
    from ballbeam.twin.robustness.engines import EngineError
    from ballbeam.twin.robustness.leaderboard import leaderboard, leaderboard_markdown
    from ballbeam.twin.robustness.plots import box_plots

    from ._progress import progress_bar

    workers = args.workers or _cores()
    so = StudyOptions(controllers=controllers, families=families, nsim=args.nsim, duration_s=args.duration,
                      seed=args.seed, reference_m=reference, engine=args.engine, workers=workers,
                      address=args.address, chunk_size=args.chunk_size, physics_dt_s=h)
    try:
        with progress_bar(f"{len(controllers) * len(families) * args.nsim} twins", unit="sim",
                          enabled=not args.no_progress) as bar:
            res = run_study(spec, so, progress=bar)
    except EngineError as exc:
        raise UserError(str(exc)) from None
    out.mkdir(parents=True, exist_ok=True)
    write_runs_csv(out / "runs.csv", res.rows)
    notes = [n for n in (family_note(spec, f) for f in families) if n]
    board = leaderboard(res.rows, controllers, families, physics_dt_s=res.physics_dt_s, notes=notes)
    (out / "leaderboard.md").write_text(leaderboard_markdown(board), encoding="utf-8")
    plots = [] if args.no_plots else [str(p) for p in box_plots(res.rows, controllers, families, out)]
    if args.json:
        print(json.dumps({"wall_time_s": res.wall_time_s, "engine": res.engine, "workers": workers,
                          "chunk_size": res.chunk_size, "tasks": res.ntasks, "timing": res.timing,
                          "nsim": args.nsim, "seed": args.seed, "physics_dt_s": res.physics_dt_s, "leaderboard": board,
                          "runs_csv": str(out / "runs.csv"), "plots": plots}))
        return 0
    print(f"{len(res.rows)} twins on {res.engine} ({workers} workers, chunks of {res.chunk_size}, "
          f"{1e3 * res.physics_dt_s:g} ms physics): "
          f"{res.wall_time_s:.1f} s wall; wrote {out / 'runs.csv'}, {out / 'leaderboard.md'}"
          + (f" and {len(plots)} plots" if plots else ""))
    print(leaderboard_markdown(board), end="")
    return 0
