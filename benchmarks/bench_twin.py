"""Benchmark: a 20 s closed-loop twin run, and the same loop integrated by solve_ivp.

The closed loop: the thesis' reduced-order LQR + LQG (Sec. 4.6) with the Table 6.2 dead-zone
compensation, 1 kHz, the whole signal chain (converters, encoder, command limit and filter,
noise, friction, inductance): what ``ballbeam simulate`` runs by default. It is run
on the MuJoCo twin and, side by side in this process, on the nonlinear equations integrated
with scipy's solve_ivp between control samples (LSODA). Prints the loop wall times (best of
``--repeat``) and their ratio. Targets (issue 4): twin <= 0.2 s, ratio >= 8.

    python benchmarks/bench_twin.py [--repeat 5] [--physics-dt S]
"""

from __future__ import annotations

import argparse
import json
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--physics-dt", type=float, default=None, help="physics step (s); default the spec's sampling.physics_dt_s")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)

    from ballbeam.control.deadzone import DeadZoneCompensator
    from ballbeam.control.presets import preset
    from ballbeam.control.runtime import make_controller
    from ballbeam.models.spec import load_spec
    from ballbeam.twin.plants import IvpPlant
    from ballbeam.twin.scenario import Scenario
    from ballbeam.twin.sim import Chain, make_plant, simulate

    spec = load_spec()
    dt = 1e-3
    sc = Scenario(duration_s=args.duration)
    ctrl = make_controller(preset(spec, "4.6"), dt, spec.motor_voltage_limit_V,
                           deadzone=DeadZoneCompensator(polarity=spec.motor_friction.polarity))
    t0 = time.perf_counter()
    twin = make_plant("twin", spec, dt, Chain(physics_dt_s=args.physics_dt))
    setup = time.perf_counter() - t0
    loops = []
    for _ in range(args.repeat):
        r = simulate(spec, ctrl, sc, plant=twin, chain=Chain(physics_dt_s=args.physics_dt), seed=0)
        loops.append(r.wall_time_s)
    # the floor: a bare Python loop of mj_step at the twin's physics step over the same 20 s (ball on the
    # beam, a constant 1 V), best of --repeat
    import mujoco

    from ballbeam.models.model import load_model, place_ball
    h = twin.physics_dt_s
    m = load_model(spec, physics_dt_s=h)
    dd = mujoco.MjData(m)
    bare = []
    for _ in range(args.repeat):
        place_ball(m, dd, 0.0)
        dd.ctrl[0] = 1.0
        step = mujoco.mj_step
        nsteps = int(round(args.duration / h))
        t1 = time.perf_counter()
        for _ in range(nsteps):
            step(m, dd)
        bare.append(time.perf_counter() - t1)
    ivp = IvpPlant(spec, dt, friction=True)
    ri = simulate(spec, ctrl, sc, plant=ivp, chain=Chain(), seed=0)
    best = min(loops)
    out = {"duration_s": args.duration, "twin_loop_best_s": best, "twin_loop_median_s": sorted(loops)[len(loops) // 2],
           "twin_setup_s": setup, "solve_ivp_loop_s": ri.wall_time_s, "speedup": ri.wall_time_s / best,
           "real_time_factor": args.duration / best,
           "physics_dt_s": h, "bare_mj_step_loop_best_s": min(bare), "twin_over_bare": best / min(bare),
           "twin_final_x_m": float(r.data["x_true"][-1]), "ivp_final_x_m": float(ri.data["x_true"][-1])}
    if args.json:
        print(json.dumps(out))
    else:
        print(f"20 s closed loop, reduced-order observer, full chain, 1 kHz, physics step {h * 1e3:g} ms "
              f"({args.duration:g} s simulated)")
        print(f"  twin (MuJoCo) loop:   best {best:.3f} s, median {out['twin_loop_median_s']:.3f} s "
              f"({out['real_time_factor']:.0f}x real time); model setup {setup:.2f} s")
        print(f"  bare mj_step loop at the same {h * 1e3:g} ms physics step: best {min(bare):.3f} s; "
              f"twin / bare = {out['twin_over_bare']:.2f} (target <= 2)")
        print(f"  solve_ivp loop:       {ri.wall_time_s:.3f} s")
        print(f"  twin faster by        {out['speedup']:.1f}x")
        print(f"  final ball position:  twin {out['twin_final_x_m']:.4f} m, solve_ivp {out['ivp_final_x_m']:.4f} m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
