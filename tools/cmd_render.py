"""``ballbeam render``: a video of a twin run (or of a recorded run log), rendered offscreen.

Simulates the scenario first (the same options as ``simulate``), then renders frames sampled
from the run at ``--fps`` (independent of the 1 ms physics step) with MuJoCo's renderer in an
EGL context (no display needed) and writes an H.264 MP4 with imageio-ffmpeg's ffmpeg.
``--log`` renders a recorded run log (an input) instead (a rig's: its measured motion); ``--compare``
renders a second controller on the same scenario beside the first.
"""

from __future__ import annotations

import argparse
import os
import sys

from ._args import add_controller_args, add_progress_arg, add_save_arg, add_spec_arg, default_out_path
from .cmd_simulate import add_scenario_args


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 1280x720, got {text!r}") from None
    if w < 2 or h < 2 or w % 2 or h % 2:
        raise argparse.ArgumentTypeError(f"width and height must be even and at least 2 (H.264), got {text!r}")
    return w, h


def add_parser(sub, name: str) -> argparse.ArgumentParser:
    p = sub.add_parser(
        name, help="render a twin run (or a run log) to an MP4 video, offscreen",
        description="Simulate a scenario on the twin (options as for 'simulate') and render it offscreen "
                    "(MuJoCo + EGL, no display) to an H.264 MP4 with a readout of time, ball position, "
                    "reference, beam angle and voltage. --log renders a recorded run log instead.")
    add_controller_args(p)
    add_scenario_args(p)
    v = p.add_argument_group("video")
    add_save_arg(v, "the video", metavar="FILE.mp4",
                 default_text="a new out/render-<UTC time>.mp4; with --stereo a name without a side-by-side tag "
                              "(LR, SBS, 3Dh) gets _LR added, which VR players look for")
    v.add_argument("--camera", default="three_quarter",
                   choices=["three_quarter", "front", "top", "follow", "ball_track"],
                   help="camera (default three_quarter; follow: keeps the ball in the middle)")
    v.add_argument("--size", type=_size, default=None, metavar="WxH",
                   help="frame size in pixels, even numbers (default 1280x720; with --compare each run gets half "
                        "the width, a half narrower than 16:9 with its camera's field widened to show what a 16:9 frame "
                        "shows, the whole beam: 2560x720 gives two 1280x720 views; with --stereo default 2560x720, two 1280x720 eyes, and "
                        "the width a multiple of 4)")
    v.add_argument("--fps", type=float, default=30.0, help="video frame rate (default 30)")
    v.add_argument("--quality", choices=["fast", "good", "best"], default="fast",
                   help="fast: no shadows, MSAA or reflections (default; software EGL renders 1280x720 at "
                        "about 30 fps); good: 1024 px shadows, 2x MSAA; best: 2048 px shadows, 4x MSAA, reflections")
    v.add_argument("--no-readout", action="store_true", help="no text on the frames")
    v.add_argument("--stereo", action="store_true",
                   help="side-by-side stereo for VR headsets (MuJoCo's mjSTEREO_SIDEBYSIDE): left eye on the left, "
                        "each eye full width; tagged in the file name (_LR) and the container (MP4 st3d box, "
                        "Matroska StereoMode)")
    v.add_argument("--ipd", type=float, default=None, metavar="M",
                   help="with --stereo: distance between the eyes (default 0.063 m, the mean adult "
                        "interpupillary distance; the scene is at true scale)")
    add_progress_arg(v)
    v.add_argument("--log", action="append", metavar="RUN.csv",
                   help="an input: render this run log (a rig's or the twin's) instead of simulating; twice: side by "
                        "side (default: none, simulate the scenario)")
    v.add_argument("--compare", metavar="PRESET_OR_FILE",
                   help="a second controller on the same scenario, rendered beside the first (default: none)")
    add_spec_arg(p)
    return p


def run(args) -> int:
    # MuJoCo picks its OpenGL backend when it is first imported: EGL unless the user chose one
    os.environ.setdefault("MUJOCO_GL", "egl")
    import time

    from ballbeam.twin.render import RenderError, Trajectory, check_gl, render_video

    from ._validate import check_args
    from .cli import UserError

    check_args(args)   # numbers and the output path, before MuJoCo is touched
    if not (args.fps > 0):
        raise UserError(f"--fps must be positive, got {args.fps}")
    if args.log and args.compare:
        raise UserError("--compare simulates a scenario; it cannot be combined with --log")
    if args.log and len(args.log) > 2:
        raise UserError("--log takes one run log, or two to show side by side")
    from ballbeam.twin.render import STEREO_IPD_M, stereo_name

    from ._progress import progress_bar

    if args.ipd is not None and not args.stereo:
        raise UserError("--ipd is for --stereo")
    if args.stereo:
        if args.compare or (args.log and len(args.log) > 1):
            raise UserError("--stereo shows one run; it cannot be combined with --compare or two --log")
        ipd = STEREO_IPD_M if args.ipd is None else args.ipd
        if not 0 < ipd < 1:
            raise UserError(f"--ipd must lie in (0, 1) m, got {ipd}")
        size = args.size or (2560, 720)
        if size[0] % 4:
            raise UserError(f"--stereo needs a width that is a multiple of 4 (two even eyes), got {size[0]}")
        output = stereo_name(args.save or default_out_path("render", ".mp4"))
        if args.save and str(output) != args.save:
            print(f"note: writing {output} (the _LR tag tells VR players it is side-by-side stereo)",
                  file=sys.stderr)
    else:
        ipd, size, output = None, args.size or (1280, 720), args.save or default_out_path("render", ".mp4")
    w, h = size
    from ._validate import check_output_file
    check_output_file(output, "--save", overwrite=args.overwrite)   # the name actually written (stereo, default)
    try:
        check_gl()   # before anything else imports mujoco, and before simulating
        from ballbeam.models.model import load_model
        from ballbeam.models.spec import load_spec
        spec = load_spec(args.spec)
        model = load_model(spec, scene=True)
        t0 = time.perf_counter()
        if args.log:
            trs = [Trajectory.from_log(p) for p in args.log]
        else:
            trs = _simulate(args, spec)
        sim_s = time.perf_counter() - t0
        if not args.save:
            print(f"render: no --save given: writing {output}", file=sys.stderr, flush=True)
        with progress_bar(f"render {os.path.basename(str(output))}", unit="frame",
                          enabled=not args.no_progress) as bar:
            res = render_video(trs, output, model=model, camera=args.camera, size=(w, h), fps=args.fps,
                               quality=args.quality, readout=not args.no_readout, progress=bar, stereo_ipd_m=ipd)
    except RenderError as exc:
        raise UserError(str(exc)) from None
    what = "log" if args.log else "simulation"
    stereo = f", side-by-side stereo, eyes {1000 * ipd:g} mm apart" if ipd is not None else ""
    print(f"wrote {res.path}: {res.frames} frames, {res.size[0]}x{res.size[1]}, {res.fps:g} fps, "
          f"{res.duration_s:g} s ({what} {sim_s:.2f} s, rendering and encoding {res.wall_s:.1f} s, "
          f"{args.quality} quality{stereo})")
    return 0


def _simulate(args, spec):
    from ballbeam.twin.render import Trajectory
    from ballbeam.twin.scenario import ScenarioError
    from ballbeam.twin.sim import simulate

    from ._args import controller_from_args, resolve_controller
    from .cmd_simulate import scenario_from_args

    resolve_controller(args, spec)
    dt = args.dt if args.dt is not None else 1.0 / spec.sampling.control_rate_Hz
    sc, chain = scenario_from_args(args, spec, dt)
    vlim = args.voltage_limit if args.voltage_limit is not None else spec.motor_voltage_limit_V
    if not vlim > 0:
        raise ScenarioError(f"--voltage-limit must be positive, got {vlim}")
    friction = not (args.ideal or args.no_friction)
    trs = []
    for name in [args.controller] + ([args.compare] if args.compare else []):
        a = argparse.Namespace(**{**vars(args), "controller": name})
        ctrl, desc = controller_from_args(a, spec, dt, vlim, plant_has_friction=friction, reference=sc.reference)
        r = simulate(spec, ctrl, sc, plant="twin", chain=chain, seed=args.seed)
        r.meta["controller"] = desc
        trs.append(Trajectory.from_run(r, label=f"{desc.get('name', name) if spec.layout == 'lever_arm' else name} on the twin"))
    return trs
