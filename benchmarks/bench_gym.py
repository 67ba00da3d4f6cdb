"""Benchmark: env-steps per second of ballbeam/BallBeam-v0, one gym.make env against the vector env.

At the default env step (10 ms, ten 1 kHz inner ticks a step), a single env made with
``gym.make`` and a vector env of ``--num-envs`` made with
``gym.make_vec(..., vectorization_mode="vector_entry_point")`` step with random actions
(the same actions for both, drawn up front); the vector env's physics ticks per second are
set against the ``mujoco.rollout`` floor: the same model, ``--num-envs`` simulations, the same
number of physics steps with the controls given up front (no chain, no Python per tick), on
the same threads, measured in the same run. Target (issue 16): vector >= 4x single env-steps/s.

    python benchmarks/bench_gym.py [--num-envs 256] [--steps 300] [--workers 0] [--repeat 3] [--spec bb01]

``--spec bb01`` times the lever-arm rig (100 Hz: one inner tick of ten 1 ms physics steps an env step).

The machine may be shared: figures are best-of ``--repeat`` interleaved runs, and still noisy where other work runs.
"""

from __future__ import annotations

import argparse
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--num-envs", type=int, default=256, help="sub-envs of the vector env")
    ap.add_argument("--steps", type=int, default=300, help="env steps timed (each env)")
    ap.add_argument("--workers", type=int, default=0, help="batch and rollout threads (0: every CPU allowed)")
    ap.add_argument("--repeat", type=int, default=3, help="timings per figure; the best is printed")
    ap.add_argument("--spec", default=None, help="rig spec (a built-in name such as bb01, or a TOML); default: the thesis' rig")
    args = ap.parse_args(argv)
    if args.num_envs < 1 or args.steps < 1 or args.repeat < 1 or args.workers < 0:
        ap.error("--num-envs, --steps and --repeat must be positive, --workers non-negative")

    import gymnasium as gym
    import mujoco
    import numpy as np
    from mujoco import rollout

    import ballbeam.gym  # noqa: F401 - registers the envs
    from ballbeam.gym._backend import _cores

    n, steps = args.num_envs, args.steps
    rng = np.random.default_rng(0)
    env = gym.make("ballbeam/BallBeam-v0", spec=args.spec)
    acts = rng.uniform(-6.0, 6.0, (steps, n, 1)) / env.unwrapped.v_max     # +-6 V as actions (volts / v_max)
    m = env.unwrapped.ticks_per_step

    def single() -> float:
        env.reset(seed=0)
        t0 = time.perf_counter()
        for k in range(steps):
            _, _, term, trunc, _ = env.step(acts[k, 0])
            if term or trunc:
                env.reset()
        return time.perf_counter() - t0

    venv = gym.make_vec("ballbeam/BallBeam-v0", num_envs=n, vectorization_mode="vector_entry_point",
                        nthread=args.workers, spec=args.spec)

    def vector() -> float:
        venv.reset(seed=0)
        t0 = time.perf_counter()
        for k in range(steps):
            venv.step(acts[k])
        return time.perf_counter() - t0

    tw = venv.unwrapped.twin
    model = tw.model
    nthread = args.workers or _cores()
    data = [mujoco.MjData(model) for _ in range(nthread)]
    spec_full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    d0 = tw.start_data(0.0)            # the sub-envs' start: the ball at rest at the centre
    size = mujoco.mj_stateSize(model, spec_full)
    x0 = np.empty(size)
    mujoco.mj_getState(model, d0, x0, spec_full)
    state0 = np.tile(x0, (n, 1))
    ns = tw.nsub                       # physics steps a 1 kHz period (1 with the default 1 ms step)
    ctrl = rng.uniform(-6.0, 6.0, (n, steps * m * ns, model.nu))

    def floor() -> float:
        t0 = time.perf_counter()
        with rollout.Rollout(nthread=nthread) as r:
            r.rollout(model, data, state0, ctrl)
        return time.perf_counter() - t0

    t_single = t_vector = t_floor = float("inf")
    for _ in range(args.repeat):      # interleaved, so that a busy spell of the machine hits all three
        t_single = min(t_single, single())
        t_vector = min(t_vector, vector())
        t_floor = min(t_floor, floor())
    sps_single = steps / t_single
    sps_vector = n * steps / t_vector
    ticks_vector = n * steps * m * ns / t_vector
    ticks_floor = n * steps * m * ns / t_floor
    ticks_single = steps * m * ns / t_single
    print(f"{env.unwrapped.rig_spec.source}: env step {env.unwrapped.options.env_step_s * 1e3:g} ms "
          f"({m} inner ticks of {ns} physics steps), {steps} steps, "
          f"{nthread} threads, best of {args.repeat}")
    print(f"  gym.make, 1 env:          {sps_single:10.0f} env-steps/s  ({ticks_single:10.0f} physics ticks/s)")
    print(f"  make_vec, {n} envs: {sps_vector:10.0f} env-steps/s  ({ticks_vector:10.0f} physics ticks/s)")
    print(f"  vector / single:          {sps_vector / sps_single:10.2f} x   (target >= 4 x)")
    print(f"  mujoco.rollout floor:     {ticks_floor:10.0f} physics ticks/s; the vector env runs at "
          f"{100 * ticks_vector / ticks_floor:.0f} % of it")
    print(f"  floor / single env:       {ticks_floor / ticks_single:10.2f} x   (the most any vector env of this model "
          f"could gain here)")
    env.close()
    venv.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
