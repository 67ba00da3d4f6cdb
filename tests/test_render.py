"""Offscreen video (issue 5): frame count, size and duration of the MP4, motion, rig logs, no-EGL error.

The videos are decoded back with imageio-ffmpeg's ffmpeg. Tests that render need an offscreen
OpenGL context (EGL by default; Mesa's llvmpipe does it without a GPU) and are skipped with the
reason when there is none. The sizes are small (160x120 and less) and the frame rates low, so
that the module runs in well under 30 s on the 2-core machine.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from ballbeam.twin import render as R  # noqa: E402


def _gl_problem() -> str:
    try:
        R.check_gl()
    except R.RenderError as exc:
        return str(exc)
    return ""


_GL = _gl_problem()


def _decode(path: Path):
    """(ffmpeg's metadata, frames as an (n, h, w, 3) uint8 array) of a video."""
    import imageio_ffmpeg

    gen = imageio_ffmpeg.read_frames(str(path))
    meta = next(gen)
    w, h = meta["size"]
    frames = np.array([np.frombuffer(f, np.uint8).reshape(h, w, 3) for f in gen])
    return meta, frames


@pytest.fixture(scope="module")
def scene_model(spec):
    from ballbeam.models.model import load_model
    return load_model(spec, scene=True)


@pytest.fixture(scope="module")
def ideal_run(spec):
    """20 s of the Sec. 4.6 design on the twin with the ideal chain: a clean step, then rest. At the MJCF's
    1 ms physics step, not the plants' 0.25 ms (a quarter of the MuJoCo steps; the video sees the same
    rolling and still frames)."""
    from dataclasses import replace

    from ballbeam.control.presets import preset
    from ballbeam.control.runtime import make_controller
    from ballbeam.twin.scenario import Scenario
    from ballbeam.twin.sim import IDEAL, simulate

    ctrl = make_controller(preset(spec, "4.6"), 1e-3, spec.motor_voltage_limit_V)
    return simulate(spec, ctrl, Scenario(duration_s=20.0), plant="twin", chain=replace(IDEAL, physics_dt_s=1e-3))


# --- no OpenGL needed ------------------------------------------------------------------------

def test_frame_times_follow_the_video_rate_not_the_physics_step():
    t = R.frame_times(20.0, 30.0)
    assert t.size == 600
    np.testing.assert_allclose(np.diff(t), 1 / 30.0, rtol=0, atol=1e-12)
    assert R.frame_times(20.0, 7.5).size == 150
    with pytest.raises(R.RenderError):
        R.frame_times(0.01, 10.0)
    with pytest.raises(R.RenderError):
        R.frame_times(1.0, 0.0)


def test_trajectory_interpolates_pose_and_holds_commands():
    tr = R.Trajectory(t=[0.0, 1.0, 2.0], x=[0.0, 0.1, 0.3], theta=[0.0, 0.02, 0.0], reference=[0.0, 0.2, 0.2],
                      u=[1.0, 2.0, 3.0])
    assert tr.duration_s == pytest.approx(3.0)           # 3 samples of 1 s
    s = tr.at(np.array([0.5, 1.5, 2.5]))
    np.testing.assert_allclose(s["x"], [0.05, 0.2, 0.3])
    np.testing.assert_allclose(s["theta"], [0.01, 0.01, 0.0])
    np.testing.assert_allclose(s["reference"], [0.0, 0.2, 0.2])   # zero-order hold, as the rig's DAC
    np.testing.assert_allclose(s["u"], [1.0, 2.0, 3.0])


def test_rig_log_shows_the_measured_motion(tmp_path):
    from ballbeam.models.runlog import write_log

    t = np.arange(0, 2.0, 1e-3)
    data = {"t": t, "reference": np.full_like(t, 0.1), "u": np.sin(t), "x": 0.2 * np.sin(t), "theta": 0.01 * t}
    p = write_log(tmp_path / "rig.csv", data, {"source": "rig", "controller": "4.6"})
    tr = R.Trajectory.from_log(p)
    assert tr.duration_s == pytest.approx(2.0)
    np.testing.assert_allclose(tr.x, data["x"])
    np.testing.assert_allclose(tr.theta, data["theta"])
    assert "rig" in tr.label and "4.6" in tr.label


def test_size_option_wants_even_numbers():
    import argparse

    from ballbeam.tools.cmd_render import _size

    assert _size("1280x720") == (1280, 720)
    for bad in ("161x120", "160x121", "160", "axb"):
        with pytest.raises(argparse.ArgumentTypeError):
            _size(bad)


@pytest.mark.parametrize("env", [
    {"MUJOCO_GL": "egl", "__EGL_VENDOR_LIBRARY_FILENAMES": "/nonexistent/egl_vendor.json"},
    {"MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "osmesa"},
    {"MUJOCO_GL": "nonsense"},
], ids=["no-egl-driver", "egl-blocked", "bad-MUJOCO_GL"])
def test_without_egl_one_line_names_mujoco_gl(tmp_path, env):
    """Issue 5: with no EGL, one clear line saying which MUJOCO_GL to use, not a traceback."""
    out = tmp_path / "run.mp4"
    code = "import sys; from ballbeam.tools.cli import main; sys.exit(main(sys.argv[1:]))"
    r = subprocess.run([sys.executable, "-c", code, "render", "--duration", "1", "--save", str(out), "--no-progress"],
                       env={**os.environ, **env}, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, r.stderr
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr
    assert "MUJOCO_GL=egl" in lines[0] and "MUJOCO_GL=osmesa" in lines[0]
    assert not out.exists() and not list(tmp_path.glob("*.mp4"))


# --- rendering -------------------------------------------------------------------------------

@pytest.mark.egl
@pytest.mark.skipif(bool(_GL), reason=f"no offscreen OpenGL: {_GL}")
def test_cli_renders_a_run_with_requested_frames_size_and_duration(tmp_path):
    """`ballbeam render` simulates and writes a playable MP4 of the requested frame count, size, frame rate and
    duration (a 2 s run: the 20 s of issue 5's done-criterion is the render of the test below)."""
    from ballbeam.tools.cli import main

    out = tmp_path / "run.mp4"
    fps, size = 5.0, (160, 120)          # a frame costs ~30 ms whatever its size: few and small
    assert main(["render", "--duration", "2", "--save", str(out), "--size", "160x120", "--fps", "5", "--no-progress"]) == 0
    meta, frames = _decode(out)
    assert meta["codec"] == "h264" and meta["pix_fmt"].startswith("yuv420p")
    assert tuple(meta["size"]) == size
    assert frames.shape == (10, 120, 160, 3)               # 2 s x 5 fps
    assert meta["fps"] == pytest.approx(fps)
    assert meta["duration"] == pytest.approx(2.0, abs=0.5 / fps)
    assert frames.shape[0] / meta["fps"] == pytest.approx(2.0)
    assert frames.std() > 10                                 # a picture, not a blank frame
    assert not list(tmp_path.glob("*.partial.*"))


@pytest.mark.egl
@pytest.mark.skipif(bool(_GL), reason=f"no offscreen OpenGL: {_GL}")
def test_consecutive_frames_differ_where_the_ball_moves(tmp_path, ideal_run, scene_model):
    """Issue 5's done-criterion, a 20 s run rendered to a playable MP4 of the requested frame count, size and
    duration; and its frames show the motion: 2 fps, 14 pairs of frames with the ball rolling, 12 with the rig
    still (the ball creeps until 13 s)."""
    fps = 2.0
    tr = R.Trajectory.from_run(ideal_run)
    res = R.render_video(tr, tmp_path / "run.mp4", model=scene_model, size=(160, 120), fps=fps, readout=False,
                         progress=False)
    assert res.frames == 40 and res.duration_s == pytest.approx(20.0)
    meta, frames = _decode(res.path)
    assert meta["codec"] == "h264" and meta["pix_fmt"].startswith("yuv420p") and tuple(meta["size"]) == (160, 120)
    assert meta["fps"] == pytest.approx(fps) and meta["duration"] == pytest.approx(20.0, abs=0.5 / fps)
    assert frames.shape == (40, 120, 160, 3)
    assert not list(tmp_path.glob("*.partial.*"))
    s = tr.at(R.frame_times(tr.duration_s, fps))
    dx = np.abs(np.diff(s["x"]))
    dth = np.abs(np.diff(s["theta"]))
    # pixels whose colour changes by more than 40 of 255 between frames: picture, not x264's noise
    changed = (np.abs(np.diff(frames.astype(np.int16), axis=0)).max(axis=3) > 40).reshape(len(frames) - 1, -1).sum(axis=1)
    moving = dx > 3e-3                              # the ball rolls 3 mm or more (about half a pixel here)
    still = (dx < 2e-5) & (dth < 1e-5)              # the ball within 20 um, the beam within 10 urad
    assert moving.sum() >= 10 and still.sum() >= 10, (moving.sum(), still.sum())
    assert (changed[moving] > 0).all(), changed[moving]
    assert (changed[still] == 0).all(), changed[still]


@pytest.mark.egl
@pytest.mark.skipif(bool(_GL), reason=f"no offscreen OpenGL: {_GL}")
def test_side_by_side_halves_are_the_single_renders_with_the_whole_frames_field(scene_model):
    """Each half of a two-run frame is the single render of its run at the half's size, the camera's
    vertical field widened so that the half (96x96) shows the horizontal field of a 16:9 frame:
    tan(fovy' / 2) = (16/9) tan(fovy / 2); halves of 16:9 (a 2560x720 frame's) are the single renders as
    they are."""
    import copy
    import math

    import mujoco
    a = R.Trajectory(t=[0.0, 1.0], x=0.2, theta=-0.05, reference=0.1, u=0.0)
    b = R.Trajectory(t=[0.0, 1.0], x=-0.2, theta=0.05, reference=-0.1, u=0.0)

    def first(model, trs, size):
        gen = R.render_frames(trs, model, size=size, fps=2.0, readout=False)
        f = next(gen).copy()
        gen.close()
        return f.astype(np.int16)

    wide = copy.deepcopy(scene_model)
    cid = mujoco.mj_name2id(wide, mujoco.mjtObj.mjOBJ_CAMERA, "three_quarter")
    fovy = float(scene_model.cam_fovy[cid])
    wide.cam_fovy[cid] = math.degrees(2 * math.atan(16 / 9 * math.tan(math.radians(fovy) / 2)))
    both = first(scene_model, [a, b], (192, 96))
    with R.OffscreenRenderer(wide, 96, 96, readout=False) as r:      # the two single renders in one context
        fa, fb = (r.render([{k: float(v[0]) for k, v in tr.at(np.zeros(1)).items()}]).astype(np.int16)
                  for tr in (a, b))
    assert np.abs(both[:, :96] - fa).max() <= 2
    assert np.abs(both[:, 96:] - fb).max() <= 2
    assert np.abs(fa - fb).mean() > 1                  # and the two runs do look different
    both = first(scene_model, [a, b], (256, 72))       # two 128x72 halves, 16:9: no widening
    assert np.abs(both[:, :128] - first(scene_model, [a], (128, 72))).max() <= 2
    assert float(scene_model.cam_fovy[cid]) == fovy    # the model's own field is put back


def _segments(r: "R.OffscreenRenderer", panels, camera):
    """(object type, object id) of every pixel of a frame, by MuJoCo's segmentation rendering (each
    scene geom drawn in the colour of its index + 1; -1 for the background)."""
    import mujoco
    flags = r._scn.flags
    flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = 1
    try:
        img = r.render(panels, camera).astype(np.int64)
    finally:
        flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = 0
    seg = img[..., 0] + (img[..., 1] << 8) + (img[..., 2] << 16) - 1
    geoms = r._scn.geoms[:r._scn.ngeom]
    table = np.array([(g.objtype, g.objid) for g in geoms] + [(-1, -1)])
    return table[np.where((seg >= 0) & (seg < len(geoms)), seg, -1)]


def test_no_helper_geometry_is_in_the_scene(spec):
    """The rolling-resistance tendon (anchor 1 m from the pivot, past the beam's -x end) and the
    helper sites are in no rendered scene: mjv_updateScene with the default options, as the video,
    the Gymnasium frames and the viewer use them, adds none of them; shown on purpose, it would."""
    import mujoco

    from ballbeam.models.model import load_model
    from ballbeam.models.spec import load_spec

    for s in (spec, load_spec("bb01")):
        m = load_model(s, scene=True)
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        scn, opt, cam = mujoco.MjvScene(m, maxgeom=2000), mujoco.MjvOption(), mujoco.MjvCamera()
        mujoco.mjv_updateScene(m, d, opt, None, cam, mujoco.mjtCatBit.mjCAT_ALL, scn)
        kinds = {g.objtype for g in scn.geoms[:scn.ngeom]}
        assert kinds <= {mujoco.mjtObj.mjOBJ_GEOM}, (s.source, kinds)
        if m.ntendon:                     # the positive control: the tendon's group shown
            opt.tendongroup[:] = 1
            mujoco.mjv_updateScene(m, d, opt, None, cam, mujoco.mjtCatBit.mjCAT_ALL, scn)
            assert mujoco.mjtObj.mjOBJ_TENDON in {g.objtype for g in scn.geoms[:scn.ngeom]}


@pytest.mark.egl
@pytest.mark.skipif(bool(_GL), reason=f"no offscreen OpenGL: {_GL}")
def test_every_camera_draws_only_the_rig_and_the_whole_beam(scene_model):
    """Every pixel of a frame from every camera is a geom of the rig or its scene (no tendon line, no
    site), and the beam is not cut off, in a whole frame or in either half of a two-run frame (no beam
    pixel on a panel's left or right edge). The check can fail: with the tendon's group shown, its line
    beyond the beam's end is found."""
    import mujoco

    import copy

    from ballbeam.models.model import indices

    m = copy.deepcopy(scene_model)                   # its tendon's group is changed below
    beam_geoms = set(np.flatnonzero(m.geom_bodyid == indices(m).beam_body).tolist())
    p = {"t": 0.0, "x": 0.0, "theta": 0.02, "reference": 0.1, "u": 0.0}
    W, H = 320, 180
    with R.OffscreenRenderer(m, W, H, readout=False) as r:
        for cam in R.CAMERAS:
            seg = _segments(r, [p], cam)
            kinds = set(np.unique(seg[..., 0]).tolist())
            assert kinds <= {-1, int(mujoco.mjtObj.mjOBJ_GEOM)}, (cam, kinds)
        for cam in ("three_quarter", "front", "top"):     # the cameras that show the whole rig
            for n in (1, 2):
                seg = _segments(r, [p] * n, cam)
                beam = (seg[..., 0] == mujoco.mjtObj.mjOBJ_GEOM) & np.isin(seg[..., 1], list(beam_geoms))
                edges = [round(i * W / n) for i in range(n + 1)]
                for a, b in zip(edges[:-1], edges[1:]):
                    half = beam[:, a:b]
                    assert half.sum() > 50, (cam, n)
                    assert not half[:, :2].any() and not half[:, -2:].any(), (cam, n, "the beam is cut off")
        m.tendon_group[:] = 0                            # shown on purpose: the check sees it
        seg = _segments(r, [p], "front")
        assert np.count_nonzero(seg[..., 0] == mujoco.mjtObj.mjOBJ_TENDON) > 20


@pytest.mark.egl
@pytest.mark.skipif(bool(_GL), reason=f"no offscreen OpenGL: {_GL}")
def test_readout_is_drawn_and_every_camera_renders(scene_model):
    # every camera with and without the readout from one renderer (a render context costs ~0.5 s to
    # make, a frame ~30 ms); render_frames' frame of a camera is the renderer's. The first frame after
    # a change of camera differs from the next ones by 1-2 in a few % of the pixels (llvmpipe), so
    # each camera draws once before its two frames are kept
    tr = R.Trajectory(t=[0.0, 1.0], x=0.1, theta=0.02, reference=0.2, u=1.5, label="test")
    p = {"t": 0.0, "x": 0.1, "theta": 0.02, "reference": 0.2, "u": 1.5}
    frames = {}
    with R.OffscreenRenderer(scene_model, 320, 240) as r:
        for cam in R.CAMERAS:
            r.readout = False
            r.render([p], cam, [tr.label])
            for readout in (False, True):
                r.readout = readout
                frames[cam, readout] = r.render([p], cam, [tr.label]).astype(np.int16)
    for cam in R.CAMERAS:
        assert frames[cam, False].std() > 5, cam
    gen = R.render_frames([tr], scene_model, camera="front", size=(320, 240), fps=2.0, readout=True)
    first = next(gen).astype(np.int16)
    gen.close()
    assert np.abs(first - frames["front", True]).max() <= 2     # a frame rendered again differs by 1 at most
    assert np.abs(first - frames["three_quarter", True]).mean() > 1
    plain, text = frames["three_quarter", False], frames["three_quarter", True]
    changed = np.abs(text - plain).max(axis=2) > 0
    h, w = changed.shape
    assert changed[: h // 2, : w // 2].mean() > 0.05           # readout top left, label bottom left
    assert not changed[2 * h // 3:, w // 3:].any()             # the lower right untouched
    with pytest.raises(R.RenderError, match="no camera"):
        next(R.render_frames([tr], scene_model, camera="nope", size=(32, 32), fps=2.0))


@pytest.mark.egl
@pytest.mark.skipif(bool(_GL), reason=f"no offscreen OpenGL: {_GL}")
def test_cli_renders_a_rig_log(tmp_path):
    from ballbeam.models.runlog import write_log
    from ballbeam.tools.cli import main

    t = np.arange(0, 2.0, 1e-3)
    write_log(tmp_path / "rig.csv", {"t": t, "reference": np.full_like(t, 0.1), "u": np.zeros_like(t),
                                     "x": -0.25 + 0.25 * t, "theta": np.zeros_like(t)}, {"source": "rig"})
    out = tmp_path / "rig.mp4"
    assert main(["render", "--log", str(tmp_path / "rig.csv"), "--save", str(out), "--size", "96x64", "--fps", "5",
                 "--camera", "top", "--no-progress", "--no-readout"]) == 0
    _, frames = _decode(out)
    assert frames.shape == (10, 64, 96, 3)
    # the ball rolls 0.25 m/s: every pair of frames differs
    d = np.abs(np.diff(frames.astype(np.int16), axis=0)).reshape(9, -1).max(axis=1)
    assert (d > 30).all()


# --- side-by-side stereo (issue 18) ------------------------------------------------------------

def test_stereo_names_carry_a_side_by_side_tag():
    assert R.stereo_name("out/run.mp4").name == "run_LR.mp4"
    for kept in ("run_LR.mp4", "run-sbs.mp4", "run.3Dh.mkv", "my run LR.mp4"):
        assert R.stereo_name(kept).name == kept
    assert R.stereo_name("colour.mp4").name == "colour_LR.mp4"      # "lr" inside a word is no tag


def _st3d_stereo_mode(path: Path) -> int | None:
    """The ``stereo_mode`` byte of the MP4's Spherical Video V2 ``st3d`` box (FullBox: size, type,
    version + flags, then stereo_mode: 0 mono, 1 top-bottom, 2 left-right), or None if absent."""
    data = path.read_bytes()
    i = data.find(b"st3d")
    if i < 4:
        return None
    size = int.from_bytes(data[i - 4:i], "big")
    assert size == 13, size
    return data[i + 8]


def _best_shift(left: np.ndarray, right: np.ndarray, max_shift: int) -> tuple[int, dict]:
    """The horizontal shift s (pixels) at which left[:, x + s] best matches right[:, x], and the error per s."""
    w = left.shape[1]
    m = max_shift
    err = {s: float(np.abs(left[:, m + s:w - m + s] - right[:, m:w - m]).mean()) for s in range(-m, m + 1)}
    return min(err, key=err.get), err


STEREO_SIZE = (640, 240)


@pytest.fixture(scope="module")
def stereo_views(scene_model):
    """{(camera, eye distance m): the frame} of a side-by-side stereo render of the rig (ball at 0.1 m, beam at
    0.02 rad), the eyes STEREO_IPD_M and 0.1 mm apart: one renderer per distance draws both cameras (a render
    context costs ~0.5 s; the MP4 a stereo render writes is the CLI test's below)."""
    p = {"t": 0.0, "x": 0.1, "theta": 0.02, "reference": 0.2, "u": 0.0}
    out = {}
    for ipd in (R.STEREO_IPD_M, 1e-4):
        with R.OffscreenRenderer(scene_model, *STEREO_SIZE, readout=False, stereo_ipd_m=ipd) as r:
            for cam in ("front", "three_quarter"):
                out[cam, ipd] = r.render([p], cam).astype(float)
    return out


@pytest.mark.egl
@pytest.mark.skipif(bool(_GL), reason=f"no offscreen OpenGL: {_GL}")
@pytest.mark.parametrize("camera", ["front", "three_quarter"])
def test_stereo_halves_are_two_views_apart_by_the_parallax_of_the_eyes(scene_model, stereo_views, camera):
    """A stereo frame is two views side by side: each a picture, differing by the parallax of eyes
    STEREO_IPD_M apart (the left eye sees the rig further right, by f ipd / depth pixels), and
    near-identical after that shift; with the eyes together the halves are the same."""
    import mujoco

    from ballbeam.models import model as mm

    w, h = STEREO_SIZE
    f = stereo_views[camera, R.STEREO_IPD_M]
    left, right = f[:, : w // 2], f[:, w // 2:]
    assert left.std() > 10 and right.std() > 10                      # each half is a picture
    shift, err = _best_shift(left, right, 40)
    assert err[0] > 3 * err[shift], err                              # the views differ by a shift ...
    # ... of about f * ipd / Z, Z the depth of the beam's pivot from the camera
    d = mujoco.MjData(scene_model)
    mm.place_ball(scene_model, d, 0.1, 0.02)
    mujoco.mj_kinematics(scene_model, d)
    mujoco.mj_camlight(scene_model, d)
    cid = mujoco.mj_name2id(scene_model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    beam = mm.indices(scene_model).beam_body
    depth = -float((d.xpos[beam] - d.cam_xpos[cid]) @ d.cam_xmat[cid].reshape(3, 3)[:, 2])
    f_px = (h / 2) / np.tan(np.radians(scene_model.cam_fovy[cid]) / 2)
    expected = f_px * R.STEREO_IPD_M / depth
    assert shift == pytest.approx(expected, abs=2.5), (shift, expected, depth)   # 1.4-1.7 px low measured
    # eyes 0.1 mm apart: the halves are the same picture
    mono = stereo_views[camera, 1e-4]
    assert np.abs(mono[:, : w // 2] - mono[:, w // 2:]).mean() < 0.05 * err[0]


@pytest.mark.egl
@pytest.mark.skipif(bool(_GL), reason=f"no offscreen OpenGL: {_GL}")
def test_cli_stereo_tags_the_name_and_refuses_two_runs(tmp_path):
    from ballbeam.tools.cli import main

    assert main(["render", "--stereo", "--duration", "1", "--save", str(tmp_path / "vid.mp4"), "--size", "160x60",
                 "--fps", "4", "--no-progress"]) == 0
    out = tmp_path / "vid_LR.mp4"
    meta, frames = _decode(out)
    assert tuple(meta["size"]) == (160, 60) and frames.shape[0] == 4
    assert _st3d_stereo_mode(out) == 2
    assert main(["render", "--stereo", "--compare", "4.4.1", "--duration", "1", "--save", str(tmp_path / "b.mp4")]) == 2
    assert main(["render", "--stereo", "--size", "162x60", "--duration", "1", "--save", str(tmp_path / "c.mp4")]) == 2
    assert main(["render", "--ipd", "0.06", "--duration", "1", "--save", str(tmp_path / "d.mp4")]) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["vid_LR.mp4"]


def test_osmesa_without_libosmesa_is_one_line(tmp_path):
    """MUJOCO_GL=osmesa where libOSMesa is missing: the one-line error, exit 2, no "Exception ignored" traceback."""
    import ctypes.util

    if ctypes.util.find_library("OSMesa"):
        pytest.skip("libOSMesa is installed here: OSMesa can make a context")
    code = "import sys; from ballbeam.tools.cli import main; sys.exit(main(sys.argv[1:]))"
    r = subprocess.run([sys.executable, "-c", code, "render", "--duration", "1", "--save", str(tmp_path / "run.mp4"),
                        "--no-progress"], env={**os.environ, "MUJOCO_GL": "osmesa"}, cwd=tmp_path,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "MUJOCO_GL=osmesa" in lines[0] and "Exception ignored" not in r.stderr
    assert not list(tmp_path.iterdir())
