"""Benchmark: the same robustness chunks as one two-thread batch, as two one-thread processes, and as Ray tasks.

Separates what Ray costs from what the layout costs: NSIM twins of 4.6 (``parameters``, seed 0,
DURATION s) run (1) as one chunk in one process on a two-thread ``mujoco.batch`` (the local
engine's layout), (2) as two half chunks in two plain processes of one thread each (Ray's layout
without Ray), (3) as the same two chunks through ``run_ray`` on a local Ray instance of 2 CPUs
(start-up not counted). Prints wall and CPU seconds of each.

    python benchmarks/bench_engine_layout.py [--nsim 200] [--duration 20] [--no-ray]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import time


def _chunk(args):
    start, stop, nthread, duration_s = args
    from ballbeam.models.spec import load_spec
    from ballbeam.twin.robustness.chunk import ChunkTask, run_chunk

    t0, c0 = time.perf_counter(), time.process_time()
    run_chunk(ChunkTask(spec=load_spec(), controller="4.6", family="parameters", seed=0, start=start, stop=stop,
                        duration_s=duration_s, nthread=nthread))
    return time.perf_counter() - t0, time.process_time() - c0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--nsim", type=int, default=200, help="twins in all")
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds a twin")
    ap.add_argument("--no-ray", action="store_true", help="skip the Ray run")
    args = ap.parse_args(argv)
    if args.nsim < 2 or not args.duration > 0:
        ap.error("--nsim must be at least 2 and --duration positive")
    n, d = args.nsim, args.duration
    half = n // 2
    ctx = mp.get_context("spawn")
    with ctx.Pool(1) as p:
        w, c = p.map(_chunk, [(0, n, 2, d)])[0]
    print(f"one process, a two-thread batch of {n}:  wall {w:.1f} s, CPU {c:.1f} s")
    with ctx.Pool(2) as p:
        r = p.map(_chunk, [(0, half, 1, d), (half, n, 1, d)])
    print(f"two processes, one thread each:       wall {max(x[0] for x in r):.1f} s "
          f"(halves {r[0][0]:.1f} s, {r[1][0]:.1f} s), CPU {sum(x[1] for x in r):.1f} s")
    if args.no_ray:
        return 0
    try:
        import ray
    except ImportError:
        print("ray: not installed (pip install '.[ray]')")
        return 0
    from ballbeam.models.spec import load_spec
    from ballbeam.twin.robustness.chunk import ChunkTask
    from ballbeam.twin.robustness.engines import run_ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        ray.get([ray.remote(lambda: 0).remote() for _ in range(2)])     # workers started before the clock
        spec = load_spec()
        tasks = [ChunkTask(spec=spec, controller="4.6", family="parameters", seed=0, start=a, stop=b, duration_s=d)
                 for a, b in ((0, half), (half, n))]
        out, tm = run_ray(tasks, 2)
        walls = [rows[0]["wall_time_s"] * len(rows) for rows in out]
        print(f"Ray, the same two chunks as tasks:    wall {tm['run_s']:.1f} s (chunks {walls[0]:.1f} s, {walls[1]:.1f} s)")
    finally:
        ray.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
