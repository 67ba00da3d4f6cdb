"""Benchmark: the hardware bridge's 1 kHz loop on the virtual rig, in real time.

Runs the thesis' reduced-order LQR + LQG design (Sec. 4.6) - the same runtime controller
object the twin runs - or any controller ``rig run`` takes (``--controller mpc``) on the
virtual board for 60 s (or the seconds given), paced by the monotonic clock, logging every
sample, supervised as ``rig run`` is (the loop on a worker thread, the main thread waiting for
signals; ``--unsupervised`` runs it on the main thread without signal handling, to measure
what supervision costs), and prints the loop's timing. Targets on the project's 2-core
machine: p99 period jitter at most 200 us, no overruns, computation (read, checks,
controller, safety, write) p99 under 250 us per period (4.6), at most 500 us (mpc, issue 17).
The virtual board's plant steps and the MPC's QP solve run in the loop's idle time
(``idle``: hardware/loop.py); past the next tick they show as lateness and overruns.

Usage (run from outside the repository folder, e.g. /tmp)::

    python /path/to/benchmarks/bench_rig_loop.py [SECONDS] [--controller 4.6|mpc|...] [--plant twin|nonlinear]
        [--unsupervised] [--priority] [--json]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("seconds", nargs="?", type=float, default=60.0)
    ap.add_argument("--plant", default="twin", choices=["twin", "nonlinear", "linear"])
    ap.add_argument("--controller", default="4.6", help="a preset, a structure (mpc, ...) or a design file "
                                                          "(default 4.6)")
    ap.add_argument("--unsupervised", action="store_true",
                    help="no signal handling: the loop on the main thread, no supervisor (default supervised)")
    ap.add_argument("--priority", action="store_true", help="ask for a real-time priority (best effort)")
    ap.add_argument("--out", metavar="DIR", help="keep the run log here, as DIR/run.csv and DIR/run.meta.json "
                                                 "(default: a temporary folder)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)

    from ballbeam.control.construct import ControllerOptions, build_controller
    from ballbeam.hardware.loop import LoopOptions, run_scenario
    from ballbeam.models.runlog import read_log
    from ballbeam.twin.virtual import VirtualBoard
    from ballbeam.models.spec import load_spec
    from ballbeam.twin.scenario import Reference, Scenario

    spec = load_spec()
    dt = 1.0 / spec.sampling.control_rate_Hz
    ctrl, _ = build_controller(a.controller, spec, dt, ControllerOptions(spec.motor_voltage_limit_V))
    board = VirtualBoard(spec, dt, plant=a.plant)
    sc = Scenario(duration_s=a.seconds, reference=Reference(kind="square", amplitude=0.15, period_s=20.0))
    with tempfile.TemporaryDirectory() as tmp:
        log = (Path(a.out) if a.out else Path(tmp)) / "run.csv"
        r = run_scenario(board, ctrl, spec, sc, options=LoopOptions(log_path=log, priority=a.priority,
                                                                 handle_signals=not a.unsupervised))
        _, data = read_log(log)
        logged = len(data["t"])
    t = r.timing()
    out = {"controller": a.controller, "plant": a.plant, "supervised": not a.unsupervised, "seconds": a.seconds, "stop_reason": r.stop_reason, "logged_rows": logged, **t}
    if a.json:
        print(json.dumps(out))
    else:
        print(f"virtual rig ({a.plant}), {a.controller}, {'un' if a.unsupervised else ''}supervised, {a.seconds:g} s "
              f"at {1 / dt:g} Hz: {r.samples} samples, {logged} logged, stop: {r.stop_reason}")
        print(f"  period jitter p99 {t['period_jitter_p99_us']:8.1f} us  (max {t['period_jitter_max_us']:.1f} us)")
        print(f"  overruns          {t['overruns']:8d}  (deadline misses {t['deadline_misses']}, counted, not fatal, "
              f"on a virtual board)")
        print(f"  computation p50   {t['computation_p50_us']:8.1f} us  p99 {t['computation_p99_us']:.1f} us  "
              f"max {t['computation_max_us']:.1f} us")
        print(f"  whole cycle p99   {t['cycle_p99_us']:8.1f} us (with the log row)")
        print(f"  idle work p99     {t['idle_p99_us']:8.1f} us  max {t['idle_max_us']:.1f} us (plant steps, QP solve)")
        print(f"  lateness p99      {t['lateness_p99_us']:8.1f} us, mean period {t['period_mean_us']:.2f} us")
    ok = (r.completed and logged == r.planned_samples and t["period_jitter_p99_us"] <= 200 and t["overruns"] == 0
          and t["computation_p99_us"] < (500 if a.controller == "mpc" else 250))
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
