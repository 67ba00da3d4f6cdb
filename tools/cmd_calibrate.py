"""``ballbeam calibrate``: calibration from measurements of the rig (Ch. 6)."""

from __future__ import annotations

import argparse

from ._args import add_save_arg, add_spec_arg


def add_parser(sub, name: str) -> argparse.ArgumentParser:
    p = sub.add_parser(name, help="calibrate from measurements: pendulum, position sensor, encoder, damping, dead zone",
                       description="Calibration tools of Ch. 6. Each prints its result; --json prints one object.")
    s = p.add_subparsers(dest="what", metavar="WHAT")
    s.required = True
    q = s.add_parser("pendulum", help="beam inertia from a pendulum test (Sec. 6.2.1)")
    q.add_argument("--period", type=float, help="period of one swing (s) (default: none, give it or --swings and "
                                                "--total-time)")
    q.add_argument("--swings", type=int, help="number of swings timed (with --total-time) (default: none, --period)")
    q.add_argument("--total-time", type=float, help="time of --swings swings (s) (default: none, --period)")
    q.add_argument("--pivot-to-com", type=float, required=True, help="pivot to centre of mass (m)")
    q.add_argument("--mass", type=float, required=True, help="mass of the body (kg)")
    q.add_argument("--gravity", type=float, default=9.81, help="m/s^2 (default 9.81)")
    q.add_argument("--json", action="store_true", help="print the result as one JSON object")
    q = s.add_parser("position-sensor", help="volts -> metres fit of the position sensor (Sec. 6.1.1)")
    q.add_argument("points", nargs="?", metavar="POINTS.csv",
                   help="the input: a CSV with columns voltage_V,position_m (default: none, the ideal divider of "
                        "--supply and --length)")
    q.add_argument("--supply", type=float, help="ideal divider instead: supply voltage (V) (default: none, POINTS.csv)")
    q.add_argument("--length", type=float, help="ideal divider: wire length (m) (default: none, POINTS.csv)")
    q.add_argument("--json", action="store_true", help="print the result as one JSON object")
    q = s.add_parser("encoder", help="radians per count (Sec. 6.1.2)")
    q.add_argument("--lines", type=int, default=1000, help="encoder lines per motor revolution")
    q.add_argument("--decoding", type=int, default=4, help="quadrature decoding: counts per line (1, 2 or 4)")
    q.add_argument("--gear-ratio", type=float, default=100.0, help="gearbox ratio, motor turns per beam turn")
    q.add_argument("--counts", type=float, help="counts measured over --angle instead (default: none, from --lines, "
                                                "--decoding and --gear-ratio)")
    q.add_argument("--angle", type=float, default=None, help="rotation of --counts (rad; default 2 pi)")
    q.add_argument("--json", action="store_true", help="print the result as one JSON object")
    q = s.add_parser("damping", help="motor damping (and Coulomb friction) from a run of the beam (Sec. 6.2.2)")
    q.add_argument("log", metavar="LOG.csv", help="the input: a run log with t, u, theta (x may be zeros)")
    q.add_argument("--coulomb", action="store_true", help="fit Coulomb friction too")
    add_spec_arg(q, extra="its J_bm, K, Ke and R")
    q.add_argument("--json", action="store_true", help="print the result as one JSON object")
    q = s.add_parser("deadzone", help="dead-zone lookup from a voltage sweep (Sec. 6.3, Table 6.2)")
    q.add_argument("sweep", metavar="SWEEP.csv",
                   help="the input: a CSV with columns voltage_V,speed_rad_s, or a run log (t,u,theta) of a stepped sweep")
    add_save_arg(q, "the lookup table (CSV: voltage_V,speed_rad_s,desired_voltage_V)", metavar="FILE.csv")
    add_spec_arg(q, extra="its K, Ke and R for the friction fit")
    q.add_argument("--json", action="store_true", help="print the result as one JSON object")
    return p


def _csv_columns(path, need):
    import numpy as np

    from ballbeam.models.files import InputFileError, read_text
    from ballbeam.tools.cli import UserError
    try:   # a regular file of at most an excitation's 256 MiB (a sweep table is a few hundred rows)
        lines = [ln for ln in read_text(path, "excitation").splitlines() if ln.strip() and not ln.startswith("#")]
    except InputFileError as exc:
        raise UserError(str(exc)) from None
    if not lines:
        raise UserError(f"{path}: empty")
    header = [h.strip() for h in lines[0].split(",")]
    if not all(n in header for n in need):
        return None
    try:
        rows = np.array([[float(c) for c in ln.split(",")] for ln in lines[1:]])
    except ValueError:
        raise UserError(f"{path}: non-numeric cells") from None
    return {n: rows[:, header.index(n)] for n in need}


def run(args) -> int:
    from ._validate import check_args
    check_args(args)
    import json
    import math

    from ballbeam.control import calibration as cal
    from ballbeam.tools.cli import UserError

    try:
        out = _run(args, cal, math)
    except cal.CalibrationError as exc:
        raise UserError(str(exc)) from None
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            if k != "table":
                print(f"{k}: {v:.6g}" if isinstance(v, float) else f"{k}: {v}")
    return 0


def _run(args, cal, math):
    from ballbeam.tools.cli import UserError
    if args.what == "pendulum":
        r = cal.pendulum_inertia(mass_kg=args.mass, pivot_to_com_m=args.pivot_to_com, period_s=args.period,
                                 swings=args.swings, total_time_s=args.total_time, gravity_m_s2=args.gravity)
        return {"inertia_centre_kg_m2": r.inertia_centre_kg_m2, "inertia_pivot_kg_m2": r.inertia_pivot_kg_m2,
                "period_s": r.period_s}
    if args.what == "position-sensor":
        if args.points:
            cols = _csv_columns(args.points, ("voltage_V", "position_m"))
            if cols is None:
                raise UserError(f"{args.points}: needs columns voltage_V,position_m")
            f = cal.position_sensor_fit(cols["voltage_V"], cols["position_m"])
            return {"gain_m_per_V": f.gain_m_per_V, "offset_m": f.offset_m, "residual_std_m": f.residual_std_m,
                    "max_error_m": f.max_error_m, "gain_stderr_m_per_V": f.gain_stderr_m_per_V,
                    "offset_stderr_m": f.offset_stderr_m}
        if args.supply is None or args.length is None:
            raise UserError("position-sensor: give POINTS.csv, or --supply and --length for the ideal divider")
        return {"gain_m_per_V": -args.length / args.supply, "offset_m": 0.5 * args.length}
    if args.what == "encoder":
        if args.counts is not None:
            f = cal.encoder_factor_from_turn(args.counts, 2 * math.pi if args.angle is None else args.angle)
        else:
            f = cal.encoder_factor(lines=args.lines, decoding=args.decoding, gear_ratio=args.gear_ratio)
        return {"rad_per_count": f, "counts_per_rev": 2 * math.pi / f}
    from ballbeam.models.runlog import read_log
    from ballbeam.models.spec import load_spec
    spec = load_spec(args.spec)
    m = spec.motor
    if args.what == "damping":
        _, d = read_log(args.log, require=("t", "u", "theta"))
        r = cal.damping_from_run(d["t"], d["u"], d["theta"], inertia_kg_m2=spec.inertia_total_kg_m2,
                                 torque_constant_N_m_per_A=m.torque_constant_N_m_per_A,
                                 back_emf_V_s_per_rad=m.back_emf_V_s_per_rad, resistance_ohm=m.resistance_ohm,
                                 coulomb=args.coulomb)
        out = {"damping_N_m_s_per_rad": r.damping_N_m_s_per_rad, "damping_stderr": r.damping_stderr}
        if r.coulomb_N_m is not None:
            out.update(coulomb_N_m=r.coulomb_N_m, coulomb_stderr=r.coulomb_stderr)
        return out
    cols = _csv_columns(args.sweep, ("voltage_V", "speed_rad_s"))
    if cols is None:
        _, d = read_log(args.sweep, require=("t", "u", "theta"))
        v, w = cal.sweep_speeds(d["t"], d["u"], d["theta"])
    else:
        v, w = cols["voltage_V"], cols["speed_rad_s"]
    r = cal.deadzone_from_sweep(v, w, K=m.torque_constant_N_m_per_A, Ke=m.back_emf_V_s_per_rad, R=m.resistance_ohm,
                                polarity=spec.motor_friction.polarity)
    if args.save:
        from pathlib import Path

        import numpy as np
        Path(args.save).parent.mkdir(parents=True, exist_ok=True)   # checked creatable by check_args
        np.savetxt(args.save, r.table, delimiter=",", header="voltage_V,speed_rad_s,desired_voltage_V",
                   comments="", fmt="%.6g")
    out = {"slope_V_per_rad_s": r.slope_V_per_rad_s, "positive_edge_V": r.compensator.positive_edge_V,
           "negative_edge_V": r.compensator.negative_edge_V, "viscous_N_m_s_per_rad": r.viscous_N_m_s_per_rad,
           "coulomb_N_m": r.coulomb_N_m, "rows": int(len(r.table)), "table": r.table.tolist()}
    if args.save:
        out["saved_to"] = str(args.save)
    return out
