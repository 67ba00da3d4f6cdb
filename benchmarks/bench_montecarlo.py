"""Benchmark: 1000 perturbed twins for 20 s each under one vectorised controller (mujoco.batch).

Prints the wall time of the batch loop, the fraction that settle and the spread of the
metrics, and the loop's rate as a fraction of the open-loop ``mujoco.rollout`` floor at the same
physics step on the same threads (``bench_robustness.floor_rate``, the ball at rest under 0 V).
Targets: at most 2 minutes on the 2-core development machine (issue 4); at the default physics
step, at least the fraction of its floor that the 1 ms run had (issue 14).

    python benchmarks/bench_montecarlo.py [--nsim 1000] [--duration 20] [--controller 4.6] [--physics-dt S]
"""

from __future__ import annotations

import argparse
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nsim", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--controller", default="4.6")
    ap.add_argument("--workers", type=int, default=0, help="batch threads (default 0: all cores)")
    ap.add_argument("--physics-dt", type=float, default=None,
                    help="physics step (s) (default: the spec's sampling.physics_dt_s)")
    args = ap.parse_args(argv)

    from bench_robustness import floor_rate

    from ballbeam.control.presets import preset
    from ballbeam.models import model as mm
    from ballbeam.models.mjcf import physics_dt_s_for
    from ballbeam.models.spec import load_spec
    from ballbeam.twin.batch_loop import cores
    from ballbeam.twin.montecarlo import monte_carlo

    spec = load_spec()
    h = physics_dt_s_for(spec, args.physics_dt)
    threads = args.workers or cores()
    steps = args.nsim * round(args.duration / h)
    rate, rate_cpu = floor_rate(mm.load_model(spec, physics_dt_s=h), threads)
    floor_s, floor_cpu = steps / rate, steps / rate_cpu
    t0, c0 = time.perf_counter(), time.process_time()
    res = monte_carlo(spec, preset(spec, args.controller), nsim=args.nsim, duration_s=args.duration,
                      nthread=threads, physics_dt_s=h)
    total, cpu = time.perf_counter() - t0, time.process_time() - c0
    s = res.summary()
    print(f"{args.nsim} twins x {args.duration:g} s, {args.controller}, {h * 1e3:g} ms physics, {threads} threads: "
          f"batch loop {res.wall_time_s:.1f} s, total {total:.1f} s "
          f"({args.nsim * args.duration / res.wall_time_s:.0f} simulated s per s)")
    print(f"  floor (mujoco.rollout open loop, at rest, same step and threads): {floor_s:.1f} s; the loop runs at "
          f"{100 * floor_s / res.wall_time_s:.0f} % of the floor's rate; in CPU time (all threads, the steadier measure "
          f"on a loaded machine) floor {floor_cpu:.1f} s against the run's {cpu:.1f} s: {100 * floor_cpu / cpu:.0f} %")
    print(f"  settle to 5 %: {100 * s['fraction_settled']:.1f} %, reach an end stop: {100 * s['fraction_left_beam']:.1f} %")
    for k in ("settling_time_5_s", "overshoot_percent", "steady_state_error_m", "tilt_range_deg", "rms_voltage_V"):
        if k in s:
            v = s[k]
            print(f"  {k:22s} median {v['median']:8.4f}  5-95 % [{v['p5']:8.4f}, {v['p95']:8.4f}]")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
