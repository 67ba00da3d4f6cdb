"""Augmented random search on a linear policy over the vector twin, to a 0.2 m step.

Learns the state-feedback gains ``(K, ki)`` from zero with :func:`ballbeam.gym.ars.ars` on
``gym.make_vec("ballbeam/BallBeam-v0", ...)`` (the full chain, friction, noise), saves them
as a design JSON, and runs that file the way ``ballbeam simulate --controller FILE`` does
(at 1 kHz, dead-zone compensation on) for a 20 s step to 0.2 m, printing its metrics.

    python examples/ars_linear.py --save ars_design.json [--iterations 30] [--directions 16]
    ballbeam simulate --controller ars_design.json
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--save", metavar="FILE", type=Path, required=True, help="design JSON to write (never overwritten)")
    ap.add_argument("--iterations", type=int, default=30, help="ARS iterations (examples/ars_design.json: 40)")
    ap.add_argument("--directions", type=int, default=16, help="perturbation pairs per iteration (2x sub-envs)")
    ap.add_argument("--top", type=int, default=4, help="best pairs kept per iteration")
    ap.add_argument("--step-size", type=float, default=0.02, help="ARS step size (relative to the gains' scales)")
    ap.add_argument("--exploration", type=float, default=0.03, help="ARS exploration noise (same scales)")
    ap.add_argument("--episode", type=float, default=10.0, help="training episode length (s)")
    ap.add_argument("--env-step", type=float, default=0.001,
                    help="env step (s); at 0.001 the policy is the runtime StateFeedback law at its own 1 kHz, "
                         "so the saved design runs in simulate exactly as it was trained")
    ap.add_argument("--seed", type=int, default=0, help="seed of the directions and the episodes")
    ap.add_argument("--tracking-cost", choices=["squared", "absolute"], default="absolute",
                    help="the reward's tracking term (absolute weighs a small steady oscillation more)")
    args = ap.parse_args(argv)
    if args.save.exists():
        print(f"error: {args.save} exists; not overwritten", file=sys.stderr)
        return 2
    if not (args.iterations > 0 and args.directions > 0 and 0 < args.top <= args.directions and args.episode > 0):
        print("error: iterations, directions, episode must be positive and 0 < top <= directions", file=sys.stderr)
        return 2

    import gymnasium as gym
    import numpy as np

    import ballbeam.gym as bg
    from ballbeam.gym.ars import ARSConfig, ars, save_design

    cfg = ARSConfig(n_directions=args.directions, top=args.top, step_size=args.step_size,
                    exploration=args.exploration, iterations=args.iterations, seed=args.seed)
    venv = gym.make_vec(bg.ENV_ID, num_envs=2 * args.directions, vectorization_mode="vector_entry_point",
                        duration_s=args.episode, reference_m=0.2, env_step_s=args.env_step,
                        tracking_cost=args.tracking_cost)
    t0 = time.perf_counter()

    def log(it, mean, best, p):
        print(f"iter {it:3d}  mean return {mean:8.2f}  best {best:8.2f}  K={np.round(p[:4], 2).tolist()} "
              f"ki={p[4]:.2f}  ({time.perf_counter() - t0:.0f} s)", flush=True)

    res = ars(venv, cfg, log=log)
    venv.close()
    spec = venv.unwrapped.rig_spec
    try:
        path = save_design(args.save, res.params, spec)
    except ValueError as exc:
        print(f"error: the learned gains cannot be saved as a design: {exc}", file=sys.stderr)
        return 1
    print(f"saved {path}")

    # run the saved file as `ballbeam simulate --controller FILE` does
    from ballbeam.gym import _backend as B
    from ballbeam.twin.scenario import Reference, Scenario
    from ballbeam.twin.sim import simulate

    ctrl, _ = B.make_controller(str(path), spec, B.inner_dt_s(spec), deadzone_comp=True)
    run = simulate(spec, ctrl, Scenario(duration_s=20.0, reference=Reference("step", 0.2)))
    m = run.metrics()
    keys = ("settling_time_5_s", "overshoot_percent", "steady_state_error_m", "rms_voltage_V", "left_beam")
    print("simulate --controller", path, ":", {k: m.get(k) for k in keys})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
