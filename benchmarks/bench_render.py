"""Benchmark: a 20 s twin run rendered offscreen to a 1280x720, 30 fps H.264 MP4.

The thesis' reduced-order LQR + LQG (Sec. 4.6, dead-zone compensation on) on the twin with the
whole signal chain, a 0.2 m step; then 600 frames through MuJoCo's renderer (EGL) and
imageio-ffmpeg's x264. Prints the wall time split into the simulation (controller design,
model, 20 s loop) and the rendering with encoding, and the frame rate of the latter.
Target (issue 5): at most 60 s in all on the 2-core development machine.

    python benchmarks/bench_render.py [--quality fast|good|best] [--size 1280x720] [--fps 30] [--save FILE]
    python benchmarks/bench_render.py --stereo      # side-by-side stereo, 2560x720 (two 1280x720 eyes)
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--size", default=None, help="default 1280x720, with --stereo 2560x720")
    ap.add_argument("--stereo", action="store_true", help="side-by-side stereo (render --stereo)")
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--quality", default="fast", choices=["fast", "good", "best"])
    ap.add_argument("--camera", default="three_quarter")
    ap.add_argument("--save", metavar="FILE", default=None, help="keep the video here (default: a temporary file)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "egl")

    from ballbeam.control.deadzone import DeadZoneCompensator
    from ballbeam.control.presets import preset
    from ballbeam.control.runtime import make_controller
    from ballbeam.models.model import load_model
    from ballbeam.models.spec import load_spec
    from ballbeam.twin.render import STEREO_IPD_M, Trajectory, render_video
    from ballbeam.twin.scenario import Scenario
    from ballbeam.twin.sim import simulate

    w, h = (int(v) for v in (args.size or ("2560x720" if args.stereo else "1280x720")).split("x"))
    t0 = time.perf_counter()
    spec = load_spec()
    ctrl = make_controller(preset(spec, "4.6"), 1e-3, spec.motor_voltage_limit_V, deadzone=DeadZoneCompensator())
    run = simulate(spec, ctrl, Scenario(duration_s=args.duration), plant="twin")
    sim_s = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.save) if args.save else Path(tmp) / ("bench_LR.mp4" if args.stereo else "bench.mp4")
        t1 = time.perf_counter()
        res = render_video(Trajectory.from_run(run, label="4.6 on the twin"), out, model=load_model(spec, scene=True),
                           camera=args.camera, size=(w, h), fps=args.fps, quality=args.quality, progress=False,
                           stereo_ipd_m=STEREO_IPD_M if args.stereo else None)
        render_s = time.perf_counter() - t1
        size_B = out.stat().st_size
    total = sim_s + render_s
    o = {"duration_s": args.duration, "size": [w, h], "fps": args.fps, "quality": args.quality, "frames": res.frames,
         "simulation_s": sim_s, "sim_loop_s": run.wall_time_s, "render_encode_s": render_s,
         "render_fps": res.frames / render_s, "total_s": total, "file_bytes": size_B,
         "mujoco_gl": os.environ.get("MUJOCO_GL"), "stereo": args.stereo}
    if args.json:
        print(json.dumps(o))
    else:
        print(f"{args.duration:g} s twin run -> {w}x{h} {args.fps:g} fps MP4, {args.quality} quality, "
              f"{res.frames} frames{', side-by-side stereo' if args.stereo else ''} (MUJOCO_GL={o['mujoco_gl']})")
        print(f"  simulation:            {sim_s:6.2f} s (of which the 1 kHz loop {run.wall_time_s:.2f} s)")
        print(f"  rendering + encoding:  {render_s:6.2f} s ({o['render_fps']:.1f} frames/s)")
        print(f"  total:                 {total:6.2f} s (target <= 60 s); file {size_B / 1e6:.1f} MB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
