"""``ballbeam compare``: the five Ch. 4 structures on the three plants, beside the thesis."""

from __future__ import annotations

import argparse
import json

from ._args import add_out_arg, add_physics_dt_arg, add_progress_arg, add_spec_arg


def add_parser(sub, name: str) -> argparse.ArgumentParser:
    p = sub.add_parser(
        name, help="the five Ch. 4 designs on the linear model, the nonlinear equations and the twin",
        description="Run the thesis' Ch. 4 designs (4.4.1 4.4.2 4.5.1 4.5.2 4.6) on the three plants and print "
                    "one table beside the thesis' reported simulation and experiment figures, and a summary of "
                    "what the nonlinearities change.")
    p.add_argument("--plants", default="linear,nonlinear,twin", help="comma-separated subset of the plants")
    p.add_argument("--designs", default="4.4.1,4.4.2,4.5.1,4.5.2,4.6", help="comma-separated subset of the designs")
    p.add_argument("--duration", type=float, default=20.0, help="run length (s)")
    p.add_argument("--seed", type=int, default=0, help="noise seed (same seed, same runs)")
    add_physics_dt_arg(p)
    add_out_arg(p, "compare.md, compare.json and one plot per design")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_progress_arg(p)
    add_spec_arg(p)
    return p


def run(args) -> int:
    from ._validate import check_args, check_spec_rate, physics_dt
    check_args(args)
    from ballbeam.models.spec import load_spec
    from ballbeam.twin.compare import CH4_DESIGNS, PLANTS, THESIS_RESULTS, compare, table_markdown
    from ballbeam.twin.scenario import ScenarioError

    from .cli import UserError

    plants = [p for p in args.plants.split(",") if p]
    designs = [d for d in args.designs.split(",") if d]
    bad = [p for p in plants if p not in PLANTS]
    if bad:
        raise UserError(f"unknown plant {bad[0]!r} (linear, nonlinear, twin)")
    bad = [d for d in designs if d not in CH4_DESIGNS]
    if bad:
        raise UserError(f"unknown Ch. 4 design {bad[0]!r} ({', '.join(CH4_DESIGNS)})")
    if not args.duration > 0:
        raise ScenarioError(f"duration must be positive, got {args.duration} s")
    spec = load_spec(args.spec)
    dt = check_spec_rate(spec, None, args.duration, copies=len(designs) * len(plants))
    h = physics_dt(args.physics_dt, dt)
    from ._progress import progress_bar
    with progress_bar("compare", unit="run", enabled=not args.no_progress) as bar:
        c = compare(spec, designs=designs, plants=plants, duration_s=args.duration, seed=args.seed, physics_dt_s=h,
                    progress=bar)
    md = table_markdown(c.rows)
    obj = {"rows": c.rows, "thesis": {k: {"structure": v[0], "simulation": v[1], "experiment": v[2]}
                                      for k, v in THESIS_RESULTS.items() if k in designs},
           "summary": c.summary}
    if args.out:
        from pathlib import Path

        from ballbeam.twin.plots import plot_runs
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "compare.md").write_text(md + "\n\n" + "\n".join(f"- {s}" for s in c.summary) + "\n")
        (out / "compare.json").write_text(json.dumps(obj, indent=1))
        for d in designs:
            runs = [(p, {**c.runs[(d, p)].data, "x": c.runs[(d, p)].data["x_true"],
                         "theta": c.runs[(d, p)].data["theta_true"]}) for p in plants]
            plot_runs(runs, out / f"compare_{d}.png", title=f"{d}: {THESIS_RESULTS[d][0]}")
    if args.json:
        print(json.dumps(obj))
        return 0
    print(md)
    print()
    for s in c.summary:
        print(f"- {s}")
    if args.out:
        print(f"\nwrote {args.out}/compare.md, compare.json and compare_<design>.png")
    return 0
