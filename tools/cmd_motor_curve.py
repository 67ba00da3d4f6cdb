"""``ballbeam motor-curve``: a plant's steady beam speed at each Table 6.2 voltage, beside the table."""

from __future__ import annotations

import argparse

from ._args import add_physics_dt_arg, add_progress_arg, add_save_arg, add_spec_arg


def add_parser(sub, name: str) -> argparse.ArgumentParser:
    p = sub.add_parser(
        name, help="the plant's motor curve (steady beam speed per voltage) beside Table 6.2",
        description="Hold each voltage of Table 6.2 on the motor of the chosen plant, from rest, with the beam free "
                    "to turn (the ball taken out), and print the steady speed beside the table's, in the rig's sign. "
                    "A row passes within max(10 %, 0.01 rad/s).")
    p.add_argument("--plant", choices=["twin", "nonlinear"], default="twin", help="the plant (default twin)")
    add_physics_dt_arg(p, "the plant")
    p.add_argument("--json", action="store_true",
                   help='print {"rows": [{"voltage_V", "speed_rad_s", "table_speed_rad_s", ...}], ...}')
    add_save_arg(p, "a PNG of the curve and each row's error", metavar="FILE.png")
    add_progress_arg(p)
    add_spec_arg(p)
    return p


def run(args) -> int:
    import json
    from pathlib import Path

    from ballbeam.models.spec import load_spec

    from ._validate import check_args, check_spec_rate, physics_dt
    from .cli import UserError

    if args.save is not None and Path(args.save).suffix.lower() != ".png":
        raise UserError(f"--save writes a PNG: give a .png file name, got {args.save!r}")
    check_args(args)        # the --save path writable and not clobbered, before anything runs
    spec = load_spec(args.spec)
    h = physics_dt(args.physics_dt, check_spec_rate(spec))

    from ballbeam.twin.motor_curve import motor_curve, plot_motor_curve

    from ._progress import progress_bar
    with progress_bar("motor-curve", unit="row", enabled=not args.no_progress) as bar:
        c = motor_curve(spec, args.plant, physics_dt_s=h, progress=bar)
    if args.save:
        Path(args.save).parent.mkdir(parents=True, exist_ok=True)   # checked creatable by check_args
        plot_motor_curve(c, args.save)
    obj = c.to_json()
    if args.json:
        print(json.dumps(obj))
        return 0
    print(f"motor curve of the {c.plant} ({c.physics_dt_s * 1e3:g} ms physics step) beside Table 6.2, rig's sign")
    print("  voltage V   plant rad/s   table rad/s   |error|/tolerance")
    for r, e in zip(obj["rows"], c.error_over_tolerance):
        print(f"  {r['voltage_V']:9.2f}   {r['speed_rad_s']:11.4f}   {r['table_speed_rad_s']:11.4f}   {e:8.2f}"
              f"{'' if e < 1 else '  OUT'}")
    print(f"largest error {obj['max_error_over_tolerance']:.2f} of its tolerance (max(10 %, 0.01 rad/s)); "
          f"{'every row within it' if obj['all_within_tolerance'] else 'some rows outside it'}")
    if args.save:
        print(f"plot: {args.save}")
    return 0
