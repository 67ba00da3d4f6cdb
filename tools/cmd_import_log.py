"""``ballbeam import-log``: another lab's log (CSV or whitespace text) as a ballbeam run log."""

from __future__ import annotations

import argparse

from ._args import add_out_arg


def add_parser(sub, name: str) -> argparse.ArgumentParser:
    from ballbeam.models.foreign_log import FIELD_MEANING, UNIT_FACTORS

    fields = "; ".join(f"{k}: {v}" for k, v in FIELD_MEANING.items())
    p = sub.add_parser(
        name, help="import a foreign log (CSV or whitespace text) as a run log for identify",
        description="Read another rig's log (comma, semicolon or whitespace separated; a header row or none; "
                    "'#' comment lines anywhere), map its columns onto the run-log fields, scale them to SI, put the "
                    "samples on a uniform time grid and write DIR/run.csv and DIR/run.meta.json. The metadata says "
                    "source = imported, the original file, the mapping and the log's input (beam_angle, theta or u), "
                    "and that none of this project's rig chain (filters, calibrations) applies. A ballbeam run log "
                    "given with no --map, --scale, --dt or --resample-dt is copied unchanged. Fields: " + fields)
    p.add_argument("src", metavar="SRC", help="the input: the foreign log (or a ballbeam run log)")
    add_out_arg(p, "run.csv and run.meta.json", required=True)
    p.add_argument("--map", action="append", default=[], metavar="FIELD=COLUMN,...",
                   help="which column is which field: a header name, or col0, col1, ... for a file without a header; "
                        "repeatable (default: the columns named like the fields)")
    p.add_argument("--scale", action="append", default=[], metavar="FIELD=FACTOR,...",
                   help="multiply a field by FACTOR to get SI units: a number or one of "
                        + ", ".join(UNIT_FACTORS) + " (e.g. x=mm, beam_angle=deg); repeatable (default: none, the "
                        "fields as they are)")
    p.add_argument("--dt", type=float, default=None, metavar="S",
                   help="the sample step in seconds, for a log without a time column (default: none, the log's t)")
    p.add_argument("--resample-dt", type=float, default=None, metavar="S",
                   help="the uniform grid's step in seconds (linear interpolation); default: the log's own step when "
                        "its steps are even, else its mean step")
    p.add_argument("--max-gap", type=float, default=None, metavar="S",
                   help="refuse a log with a step longer than this (default: 5 x the grid step)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    return p


def _positive(name, v, hi=3600.0):
    from ._validate import number
    if v is not None:
        number(name, v, lo=0.0, lo_open=True, hi=hi, why="s")


def run(args) -> int:
    from ._validate import check_args
    check_args(args)
    import json
    from pathlib import Path

    from ballbeam.models.foreign_log import ImportOptions, import_log, parse_map, parse_scale

    _positive("--resample-dt", args.resample_dt)
    _positive("--max-gap", args.max_gap)
    opts = ImportOptions(mapping=parse_map(args.map), scale=parse_scale(args.scale), dt_s=args.dt,
                         resample_dt_s=args.resample_dt, max_gap_s=args.max_gap)
    res = import_log(args.src, Path(args.out) / "run.csv", opts, overwrite=bool(args.overwrite))   # it checks the path first
    imp = res.meta.get("imported", {})
    summary = {"log": str(res.path), "samples": res.n_samples, "dt_s": res.dt_s, "rate_Hz": 1.0 / res.dt_s
               if res.dt_s else None, "duration_s": res.duration_s, "largest_gap_s": res.largest_gap_s,
               "resampled": res.resampled, "identical_copy": res.identical_copy,
               "input": res.meta.get("input"), "source": res.meta.get("source"), "map": imp.get("map"),
               "scale": imp.get("scale")}
    if args.json:
        print(json.dumps(summary))
        return 0
    how = ("copied unchanged (a ballbeam run log)" if res.identical_copy else
           f"resampled onto a {res.dt_s:.6g} s grid (linear interpolation)" if res.resampled else
           f"kept on its even {res.dt_s:.6g} s steps")
    print(f"import-log {args.src} -> {res.path}: {res.n_samples} samples at {1.0 / res.dt_s:.4g} Hz, "
          f"{res.duration_s:.3f} s of log; {how}")
    if not res.identical_copy:
        print(f"  map: {', '.join(f'{k}={v}' for k, v in (imp.get('map') or {}).items())}"
              + (f"; scale: {', '.join(f'{k}={v:g}' for k, v in imp.get('scale', {}).items())}" if imp.get("scale")
                 else ""))
        print(f"  steps in the source: {imp.get('min_step_s', 0):.6g} to {imp.get('max_step_s', 0):.6g} s "
              f"(mean {imp.get('mean_step_s', 0):.6g} s), the largest gap {res.largest_gap_s:.6g} s")
    inp = res.meta.get("input")
    if inp is None:
        print("  no input column (beam_angle, theta or u): this log can be plotted and compared, not identified")
    else:
        print(f"  input: {inp}; no rig chain of this project applies (source = {res.meta.get('source')})"
              if not res.identical_copy else f"  metadata kept (source = {res.meta.get('source')})")
    return 0
