"""Benchmark: robustness-study throughput, local engine and Ray, against the open-loop floor.

One controller, one family (``parameters``, today's Monte Carlo), NSIM x DURATION s, on
WORKERS cores, all in one run:

1. the floor: open-loop ``mujoco.rollout`` of the same model at the same physics step (default:
   the spec's ``sampling.physics_dt_s``, 0.25 ms) on WORKERS threads (a sample of the steps,
   scaled to NSIM x DURATION), at rest and replaying 20 closed-loop twins' voltages;
2. ``local``: the study's chunk loop on ``mujoco.batch`` with WORKERS threads;
3. ``ray``: the same chunks as Ray tasks on a local instance of WORKERS CPUs; Ray's start-up
   is reported apart from the run, and the scheduler overhead is the run's wall time less
   the chunks' own compute divided by the workers;
4. the per-task cost: many one-simulation, 10 ms tasks on Ray (model load, batch set-up,
   scheduling), from which the chunk size that keeps the overhead under 5 % follows.

    python benchmarks/bench_robustness.py [--nsim 1000] [--duration 20] [--workers 2] [--controller 4.6] [--physics-dt S]

The targets (issue 15): local >= 80 % of the floor's rate; ray within 10 % of local. Figures
on a shared machine are noisy.
"""

from __future__ import annotations

import argparse
import math
import time


def floor_rate(model, nthread: int, nsim: int = 500, nstep: int = 400, controls=None) -> tuple[float, float]:
    """Open-loop physics steps per second of ``mujoco.rollout`` on ``nthread`` threads: the ball at
    rest on a level beam under zero volts, or ``controls`` ((nsim, nstep) motor volts) replayed.
    Per second of wall time and per second of this process' CPU time (all its threads): on a
    loaded machine the second is the steadier measure of the work."""
    import mujoco
    import numpy as np
    from mujoco import rollout

    from ballbeam.models import model as mm

    d = mujoco.MjData(model)
    mm.place_ball(model, d, 0.0, 0.0)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    s0 = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, d, s0, spec)
    init = np.tile(s0, (nsim, 1))
    if controls is not None:
        nsim, nstep = controls.shape
        init = np.tile(s0, (nsim, 1))
        ctrl = np.zeros((nsim, nstep, model.nu))
        ctrl[:, :, 0] = controls      # the rig has one actuator, the motor
    else:
        ctrl = np.zeros((nsim, nstep, model.nu))
    datas = [mujoco.MjData(model) for _ in range(nthread)]
    with rollout.Rollout(nthread=nthread) as r:
        r.rollout(model, datas, init, ctrl)            # warm-up
        t0, c0 = time.perf_counter(), time.process_time()
        r.rollout(model, datas, init, ctrl)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return nsim * nstep / wall, nsim * nstep / cpu


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nsim", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--controller", default="4.6")
    ap.add_argument("--chunk-size", type=int, default=None, help="Ray chunk (default nsim / workers)")
    ap.add_argument("--no-ray", action="store_true")
    ap.add_argument("--physics-dt", type=float, default=None,
                    help="physics step (s) of the floor and the study (default: the spec's sampling.physics_dt_s)")
    args = ap.parse_args(argv)

    from ballbeam.models import model as mm
    from ballbeam.models.mjcf import physics_dt_s_for
    from ballbeam.models.spec import load_spec
    from ballbeam.twin.robustness.study import StudyOptions, run_study

    spec = load_spec()
    h = physics_dt_s_for(spec, args.physics_dt)
    model = mm.load_model(spec, physics_dt_s=h)
    nsub = round(1.0 / spec.sampling.control_rate_Hz / h)
    steps = args.nsim * round(args.duration / h)
    rate, rate_cpu = floor_rate(model, args.workers)
    floor_s, floor_cpu = steps / rate, steps / rate_cpu
    print(f"floor: mujoco.rollout open loop, {args.workers} threads, h = {h * 1e3:g} ms: {rate / 1e3:.0f}k steps/s "
          f"-> {floor_s:.1f} s for {args.nsim} x {args.duration:g} s (ball at rest, 0 V)")
    # a second floor with the physics as busy as the closed loop's: 20 twins' motor voltages of a
    # closed-loop run replayed open loop on the nominal model
    import numpy as np

    from ballbeam.twin.robustness.chunk import ChunkTask, run_chunk
    rec: list = []
    run_chunk(ChunkTask(spec=spec, controller=args.controller, family="parameters", seed=0, start=0, stop=20,
                        duration_s=args.duration, physics_dt_s=h), controls_out=rec)
    rate_busy, rate_busy_cpu = floor_rate(model, args.workers, controls=np.repeat(np.stack(rec, axis=1), nsub, axis=1))
    floor_busy_s, floor_busy_cpu = steps / rate_busy, steps / rate_busy_cpu
    print(f"floor, replaying closed-loop voltages: {rate_busy / 1e3:.0f}k steps/s -> {floor_busy_s:.1f} s")
    print(f"floors in CPU seconds (all threads): at rest {floor_cpu:.1f} s, replayed {floor_busy_cpu:.1f} s")

    base = dict(controllers=(args.controller,), families=("parameters",), nsim=args.nsim, duration_s=args.duration,
                physics_dt_s=h)
    c0 = time.process_time()
    loc = run_study(spec, StudyOptions(engine="local", workers=args.workers, **base))
    lcpu = time.process_time() - c0
    lt = loc.timing["run_s"]
    print(f"local: {lt:.1f} s ({steps / lt / 1e3:.0f}k steps/s, {100 * floor_s / lt:.0f} % of the floor's rate, "
          f"{100 * floor_busy_s / lt:.0f} % of the replay floor's; target >= 80 %), one chunk of {loc.chunk_size}, "
          f"{args.workers} threads")
    print(f"       {lcpu:.1f} CPU s: {100 * floor_cpu / lcpu:.0f} % of the at-rest floor's CPU rate, "
          f"{100 * floor_busy_cpu / lcpu:.0f} % of the replay floor's")
    if args.no_ray:
        return 0
    try:
        import ray
    except ImportError:
        print("ray: not installed (pip install '.[ray]')")
        return 0
    t0 = time.perf_counter()
    ray.init(num_cpus=args.workers, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        ray.get([ray.remote(lambda: 0).remote() for _ in range(args.workers)])   # start the workers
        startup = time.perf_counter() - t0   # ray.init and the first task on every worker
        ro = run_study(spec, StudyOptions(engine="ray", workers=args.workers, chunk_size=args.chunk_size, **base))
        rt = ro.timing["run_s"]
        compute = sum(r["wall_time_s"] for r in ro.rows)          # the chunks' own seconds, all workers
        overhead = rt - compute / args.workers
        print(f"ray:   {rt:.1f} s ({100 * (rt / lt - 1):+.1f} % against local; target within 10 %), "
              f"{ro.ntasks} tasks of {ro.chunk_size}; Ray's start-up apart: {startup:.1f} s (init + workers)")
        print(f"       scheduler overhead {overhead:.2f} s ({100 * overhead / rt:.1f} % of the run): wall less "
              f"chunk compute / workers")
        # per-task cost: one-simulation tasks of 10 ms
        nt = 20 * args.workers
        tiny = run_study(spec, StudyOptions(engine="ray", workers=args.workers, chunk_size=1, controllers=(args.controller,),
                                            families=("parameters",), nsim=nt, duration_s=0.01, physics_dt_s=h))
        per_task = tiny.timing["run_s"] * args.workers / nt
        per_sim_s = compute / args.nsim
        chunk5 = math.ceil(per_task / (0.05 * per_sim_s))
        print(f"       per-task cost {1e3 * per_task:.0f} ms (set-up + scheduling), per simulation "
              f"{1e3 * per_sim_s:.0f} ms of one core: chunks of >= {chunk5} keep the overhead under 5 %")
    finally:
        ray.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
