"""Offscreen video of a run: the rig in its scene, posed from a run's time series, as H.264 MP4.

A video is made after the run, from its time series, never by slowing a simulation down. Three
modules, one concern each:

1. :mod:`ballbeam.twin.trajectory`: what the video shows (:class:`Trajectory`, from a twin run or
   a run log) and the frame times sampled from it at the video's rate (:func:`frame_times`);
2. :mod:`ballbeam.twin.gl`: the offscreen OpenGL context (EGL by default: no display needed);
   if none can be made, :class:`RenderError` says in one line which ``MUJOCO_GL`` to use;
3. here: :class:`OffscreenRenderer` poses the scene model (:func:`ballbeam.models.model.place_ball`,
   the reference marker by :func:`~ballbeam.models.model.set_reference_marker`), renders it with
   MuJoCo's own renderer and draws the readout (time, ball position, reference, beam angle,
   voltage) with ``mjr_overlay``; two trajectories are drawn side by side, each in its own half;
   with ``stereo`` each panel is a side-by-side stereo pair made by MuJoCo itself
   (``mjvScene.stereo = mjSTEREO_SIDEBYSIDE``, :data:`STEREO_IPD_M` between the eyes);
   :func:`render_video` pipes the frames to ffmpeg (the binary in imageio-ffmpeg's wheel), which
   writes H.264 in yuv420p (plays everywhere), reporting each frame to a ``progress(done, total)`` callable.

The pose is rebuilt from ``(x, theta)`` for every source (twin run or rig log) the same way:
ball resting in its contacts on the beam, rolling without slip. The ball's spin is not shown
(the steel ball is uniform, so it could not be seen).

Speed (:data:`QUALITY`): shadows, multisampling and reflections cost most with a software
renderer (Mesa llvmpipe at 1280x720: 35-52 fps with all three off, 6-10 fps with default
shadows; rig-facts). ``fast`` (the default) has them off; ``good`` and ``best`` turn them on.
"""

from __future__ import annotations

import math
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np

from .gl import check_gl, gl_backend, import_mujoco, open_context, reason
from .trajectory import RenderError, Trajectory, frame_times

__all__ = ["Poser", "RenderError", "Quality", "QUALITY", "Trajectory", "frame_times", "gl_backend", "import_mujoco", "check_gl",
           "OffscreenRenderer", "camera_id", "render_frames", "render_video", "RenderResult", "CAMERAS", "STEREO_IPD_M",
           "STEREO_NAME_TAGS", "stereo_name"]

#: Interpupillary distance of the stereo cameras (m): 63 mm, the mean adult IPD (N. A. Dodgson,
#: "Variation and extrema of human interpupillary distance", Proc. SPIE 5291, 2004). The scene is
#: modelled at true scale in metres and its cameras stand 0.3-1.3 m from the rig, where a person
#: would stand, so a human eye separation gives the depth a person beside the real rig would see
#: (ortho-stereo); MuJoCo's own default (``vis.global.ipd``, 0.068 m) is a little wider than average.
STEREO_IPD_M = 0.063

#: File-name tags that VR video players read as "side-by-side stereo, left eye on the left, full
#: width per eye" (README "Videos": Skybox, Rad TV, Commedia document them); ``stereo_name`` adds ``_LR``.
STEREO_NAME_TAGS = ("lr", "sbs", "3dh")

#: Cameras: the scene's ``three_quarter``, ``front`` and ``top``; ``follow``, a tracking camera that
#: keeps the ball in the middle of the frame, 0.35 m away and 30 deg above it (made here, see
#: :data:`FOLLOW`); and the rig model's own ``ball_track`` (fixed offset beside the ball, level
#: with it, so the channel's near wall hides most of the ball).
CAMERAS = ("three_quarter", "front", "top", "follow", "ball_track")

#: The narrowest aspect (width / height) whose horizontal field a panel of a side-by-side frame shows: the
#: default video's 1280x720. A half of a 1280x720 ``--compare`` frame is 640x720; its camera is widened to
#: show what the 16:9 frame shows; the halves of a 2560x720 frame are two 1280x720 views as they are.
PANEL_ASPECT = 16 / 9

#: The ``follow`` camera: distance (m), azimuth and elevation (deg, MuJoCo's free-camera angles).
FOLLOW = {"distance": 0.35, "azimuth": 120.0, "elevation": -30.0}



@dataclass(frozen=True)
class Quality:
    """Render settings that trade looks for speed.

    Attributes
    ----------
    shadows : bool
        Shadow mapping of the scene's shadow-casting light.
    shadowsize : int
        Shadow map size (pixels); larger is sharper and slower.
    samples : int
        Multisample anti-aliasing samples of the offscreen buffer (0: none).
    reflection : bool
        Reflections in the floor and the shiny materials (an extra render pass).
    """

    shadows: bool
    shadowsize: int
    samples: int
    reflection: bool


#: ``fast``: no shadows, MSAA or reflections (meets 20 s of 1280x720 at 30 fps in 60 s on the
#: 2-core machine); ``good``: 1024 px shadows and 2x MSAA; ``best``: the scene's own settings
#: (2048 px shadows, 4x MSAA, reflections).
QUALITY: dict[str, Quality] = {
    "fast": Quality(shadows=False, shadowsize=1024, samples=0, reflection=False),
    "good": Quality(shadows=True, shadowsize=1024, samples=2, reflection=False),
    "best": Quality(shadows=True, shadowsize=2048, samples=4, reflection=True),
}



class Poser:
    """Poses a model's data at a rig state: the ball at ``x_m`` on the beam at ``theta_rad`` (the measured angle:
    the beam's, or on a lever-arm model, joint ``servo``, the servo's, with the linkage closed) and the
    reference marker; the one posing of :class:`OffscreenRenderer` and the Gymnasium env's viewer."""

    def __init__(self, model):
        import mujoco
        from ballbeam.models import model as mm

        self._mj, self._mm, self.model = mujoco, mm, model
        self.lever = None
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "servo") >= 0:
            from ballbeam.models import lever_model as lm
            self.lever = (lm, lm.lever_indices(model))
            self._sink = lm.contact_sink_m(model, self.lever[1])
        else:
            self._sink = mm.contact_sink_m(model)

    def pose(self, data, x_m: float, theta_rad: float, reference_m: float, voltage_V: float) -> None:
        """Set ``data`` to the rig with the ball at ``x_m`` on the beam at ``theta_rad``, marker at the reference."""
        mm, mj = self._mm, self._mj
        if self.lever is not None:
            lm, ix = self.lever
            lm.place(self.model, data, ix, x_m, theta_rad, voltage=float(np.clip(voltage_V, -1e3, 1e3)),
                     sink_m=self._sink)
        else:
            mm.place_ball(self.model, data, x_m, theta_rad, voltage_V=float(np.clip(voltage_V, -1e3, 1e3)),
                          sink_m=self._sink)
        if math.isfinite(reference_m) and self.lever is not None:
            # the beam's frame is at its pivot (the +x end, its centre at centre_x_m): the marker 2 cm over the
            # ball's centre line
            body = mj.mj_name2id(self.model, mj.mjtObj.mjOBJ_BODY, "reference")
            rot = data.xmat[ix.beam_body].reshape(3, 3)
            z0 = float(self.model.body_pos[ix.ball_body][2]) - float(ix.pivot[1])
            data.mocap_pos[self.model.body_mocapid[body]] = data.xpos[ix.beam_body] + rot @ np.array(
                [reference_m + ix.centre_x_m, 0.0, z0 + 0.02])
        elif math.isfinite(reference_m):
            mm.set_reference_marker(self.model, data, reference_m)
        else:   # no reference: park the marker out of sight, under the floor
            body = mj.mj_name2id(self.model, mj.mjtObj.mjOBJ_BODY, "reference")
            data.mocap_pos[self.model.body_mocapid[body]] = (0.0, 0.0, -10.0)


class OffscreenRenderer:
    """MuJoCo's renderer in an offscreen context: poses the rig, renders, reads the pixels back.

    Parameters
    ----------
    model : mujoco.MjModel
        The rig in its scene (``load_model(spec, scene=True)``); its visual settings (offscreen
        buffer size, shadow map size, multisampling) are changed to fit ``width``, ``height`` and
        ``quality``.
    width, height : int
        Frame size (pixels); both even (H.264 in yuv420p).
    quality : str or Quality
        A key of :data:`QUALITY` or a :class:`Quality`.
    readout : bool
        Draw the readout (time, ball position, reference, beam angle, voltage, the label); in
        stereo, at the same place in both eyes (so it floats at the screen's depth).
    stereo_ipd_m : float, optional
        Side-by-side stereo by MuJoCo itself (``mjvScene.stereo = mjSTEREO_SIDEBYSIDE``): the left
        eye in the left half of the frame, the right eye in the right half, each with the aspect
        of its half (full-width side by side), eyes ``stereo_ipd_m`` apart (the model's
        ``vis.global.ipd`` and every camera's ``cam_ipd`` are set to it). One panel only.

    Raises
    ------
    RenderError
        No offscreen OpenGL (the message names the ``MUJOCO_GL`` to use), or a bad size.
    """

    def __init__(self, model, width: int, height: int, *, quality: str | Quality = "fast", readout: bool = True,
                 stereo_ipd_m: float | None = None):
        mujoco = import_mujoco()
        from ballbeam.models import model as mm

        if width < 2 or height < 2 or width % 2 or height % 2:
            raise RenderError(f"the frame size must be even and at least 2x2 (H.264, yuv420p), got {width}x{height}")
        if stereo_ipd_m is not None:
            if width % 4:
                raise RenderError(f"a side-by-side stereo frame's width must be a multiple of 4 (two even "
                                  f"halves), got {width}")
            if not (0 < stereo_ipd_m < 1):
                raise RenderError(f"the interpupillary distance must lie in (0, 1) m, got {stereo_ipd_m}")
            model.vis.global_.ipd = float(stereo_ipd_m)
            model.cam_ipd[:] = float(stereo_ipd_m)
        self.stereo = stereo_ipd_m is not None
        q = QUALITY[quality] if isinstance(quality, str) else quality
        self._mj, self._mm = mujoco, mm
        self.model, self.width, self.height, self.quality, self.readout = model, int(width), int(height), q, readout
        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), self.width)
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), self.height)
        model.vis.quality.shadowsize = int(q.shadowsize)
        model.vis.quality.offsamples = int(q.samples)
        # MuJoCo's fonts come in steps of 50 %; about 150 % at 720 lines
        scale = int(min(300, max(50, 50 * round(self.height / 720 * 150 / 50))))
        self._ctx, self._con = open_context(model, self.width, self.height, scale)
        self._scn = mujoco.MjvScene(model, maxgeom=1000)
        self._scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = q.shadows
        self._scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = q.reflection
        self._scn.stereo = mujoco.mjtStereo.mjSTEREO_SIDEBYSIDE if self.stereo else mujoco.mjtStereo.mjSTEREO_NONE
        self._opt = mujoco.MjvOption()
        self._cam = mujoco.MjvCamera()
        self._buf = np.empty((self.height, self.width, 3), dtype=np.uint8)
        self._datas: list = []
        self._poser = Poser(model)
        self._lever = self._poser.lever

    def _data(self, i: int):
        while len(self._datas) <= i:
            self._datas.append(self._mj.MjData(self.model))
        return self._datas[i]

    def camera_id(self, camera: str) -> int:
        """The id of a named camera of the model (-1 for ``follow``); RenderError naming the cameras there are."""
        return camera_id(self.model, camera)

    def _set_camera(self, camera: str) -> None:
        mj, cam = self._mj, self._cam
        cid = self.camera_id(camera)
        if cid >= 0:
            cam.type = mj.mjtCamera.mjCAMERA_FIXED
            cam.fixedcamid = cid
        else:
            cam.type = mj.mjtCamera.mjCAMERA_TRACKING
            cam.trackbodyid = (self._lever[1] if self._lever else self._mm.indices(self.model)).ball_body
            cam.distance, cam.azimuth, cam.elevation = FOLLOW["distance"], FOLLOW["azimuth"], FOLLOW["elevation"]

    def pose(self, data, x_m: float, theta_rad: float, reference_m: float, voltage_V: float) -> None:
        """Set ``data`` to the rig with the ball at ``x_m`` on the beam at ``theta_rad``, marker at the reference."""
        mj = self._mj
        self._poser.pose(data, x_m, theta_rad, reference_m, voltage_V)
        mj.mj_kinematics(self.model, data)
        mj.mj_camlight(self.model, data)

    def render(self, panels: Sequence[dict], camera: str = "three_quarter", labels: Sequence[str] = ()) -> np.ndarray:
        """One frame: ``panels`` (1 or more) side by side, each the rig at one sample.

        Parameters
        ----------
        panels : sequence of dict
            Each with ``t``, ``x``, ``theta``, ``reference``, ``u`` (scalars, SI units).
        camera : str
            A camera of the scene (:data:`CAMERAS`).
        labels : sequence of str
            A title per panel for the readout.

        Returns
        -------
        ndarray of uint8, shape (height, width, 3)
            The frame, top row first. The array is reused by the next call.
        """
        mj = self._mj
        self._ctx.make_current()
        self._set_camera(camera)
        n = len(panels)
        if self.stereo and n != 1:
            raise RenderError("side-by-side stereo shows one run, not several side by side")
        edges = [round(i * self.width / n) for i in range(n + 1)]
        with self._panel_field(camera, (edges[1] - edges[0]) / self.height if n > 1 else None):
            self._render_panels(panels, edges, labels)
        full = mj.MjrRect(0, 0, self.width, self.height)
        mj.mjr_readPixels(self._buf, None, full, self._con)
        self._buf[:] = self._buf[::-1]    # OpenGL's rows run bottom up
        return self._buf

    @contextmanager
    def _panel_field(self, camera: str, aspect: float | None):
        """Side by side (``aspect``: a panel's width over its height; None for one panel), a panel narrower
        than :data:`PANEL_ASPECT` gets the camera's vertical field of view widened so that it shows the
        horizontal field of a frame of that aspect (the whole beam, end to end, as a single 1280x720 video
        shows it), and put back afterwards. ``tan(fovy / 2)`` scales by ``PANEL_ASPECT / aspect``."""
        if aspect is None or aspect >= PANEL_ASPECT:
            yield
            return
        cid = self.camera_id(camera)
        vis = self.model.vis.global_
        old = float(self.model.cam_fovy[cid]) if cid >= 0 else float(vis.fovy)
        new = math.degrees(2 * math.atan(math.tan(math.radians(old) / 2) * PANEL_ASPECT / aspect))
        if cid >= 0:
            self.model.cam_fovy[cid] = new
        else:
            vis.fovy = new
        try:
            yield
        finally:
            if cid >= 0:
                self.model.cam_fovy[cid] = old
            else:
                vis.fovy = old

    def _render_panels(self, panels, edges, labels) -> None:
        mj = self._mj
        for i, p in enumerate(panels):
            d = self._data(i)
            self.pose(d, p["x"], p["theta"], p["reference"], p["u"])
            rect = mj.MjrRect(edges[i], 0, edges[i + 1] - edges[i], self.height)
            mj.mjv_updateScene(self.model, d, self._opt, None, self._cam, mj.mjtCatBit.mjCAT_ALL, self._scn)
            mj.mjr_render(rect, self._scn, self._con)
            if not self.readout:
                continue
            left, right = _readout(p, "servo angle" if self._lever is not None else "beam angle")
            half = rect.width // 2
            eyes = ([mj.MjrRect(rect.left, 0, half, self.height), mj.MjrRect(rect.left + half, 0, half, self.height)]
                    if self.stereo else [rect])
            for r in eyes:
                mj.mjr_overlay(mj.mjtFont.mjFONT_NORMAL, mj.mjtGridPos.mjGRID_TOPLEFT, r, left, right, self._con)
                if i < len(labels) and labels[i]:
                    mj.mjr_overlay(mj.mjtFont.mjFONT_NORMAL, mj.mjtGridPos.mjGRID_BOTTOMLEFT, r, labels[i], "",
                                   self._con)

    def close(self) -> None:
        """Free the OpenGL resources (also on garbage collection)."""
        if getattr(self, "_con", None) is not None:
            self._ctx.make_current()
            self._con.free()
            self._con = None
        if getattr(self, "_ctx", None) is not None:
            self._ctx.free()
            self._ctx = None

    def __enter__(self) -> "OffscreenRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass


def camera_id(model, camera: str) -> int:
    """The id of a named camera of ``model`` (-1 for ``follow``); RenderError naming the cameras there are."""
    mj = import_mujoco()
    if camera == "follow":
        return -1
    cid = mj.mj_name2id(model, mj.mjtObj.mjOBJ_CAMERA, camera)
    if cid < 0:
        names = [mj.mj_id2name(model, mj.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]
        raise RenderError(f"no camera {camera!r}; there are {', '.join(names + ['follow'])}")
    return cid


def _readout(p: dict, angle: str = "beam angle") -> tuple[str, str]:
    """The readout's two columns: names and values (SI units; the angle also in degrees)."""
    ref = p["reference"]
    names = f"time\nball x\nreference\n{angle}\nvoltage"
    values = (f"{p['t']:7.3f} s\n{p['x']:+.4f} m\n" + (f"{ref:+.4f} m" if math.isfinite(ref) else "none") +
              f"\n{p['theta']:+.4f} rad ({math.degrees(p['theta']):+.2f} deg)\n{p['u']:+6.2f} V")
    return names, values


# --- video ---------------------------------------------------------------------------------

@dataclass
class RenderResult:
    """What :func:`render_video` wrote and how long it took.

    Attributes
    ----------
    path : Path
    frames : int
    size : tuple of int
        (width, height) in pixels.
    fps : float
    duration_s : float
        frames / fps.
    wall_s : float
        Wall time of rendering and encoding (s), setup included.
    """

    path: Path
    frames: int
    size: tuple[int, int]
    fps: float
    duration_s: float
    wall_s: float


def render_frames(trajectories: Sequence[Trajectory], model, *, camera: str = "three_quarter",
                  size: tuple[int, int] = (1280, 720), fps: float = 30.0, quality: str | Quality = "fast",
                  readout: bool = True, duration_s: float | None = None,
                  stereo_ipd_m: float | None = None) -> Iterator[np.ndarray]:
    """The frames of a video of one trajectory, or of several side by side.

    Parameters
    ----------
    trajectories : sequence of Trajectory
        One per panel (panels split the width equally).
    model : mujoco.MjModel
        The scene model (``load_model(spec, scene=True)``).
    camera : str
        One of :data:`CAMERAS`.
    size : (int, int)
        Frame width and height (pixels, even); side by side, each panel gets an equal share of the width.
    fps : float
        Frames per second of video time; frame ``k`` shows the run at ``t0 + k / fps``.
    quality : str or Quality
        A key of :data:`QUALITY` or a :class:`Quality`.
    readout : bool
        Draw time, ball position, reference, beam angle and voltage (and the label) on each panel.
    duration_s : float, optional
        Video length (s); default the longest trajectory's. Shorter ones hold their last sample.
    stereo_ipd_m : float, optional
        Side-by-side stereo of one trajectory with the eyes this far apart (m), e.g.
        :data:`STEREO_IPD_M`; ``size`` is then the whole frame, both eyes.

    Yields
    ------
    ndarray of uint8, shape (height, width, 3)
        Each frame (the same array, overwritten: copy it to keep it).
    """
    if not trajectories:
        raise RenderError("nothing to render")
    w, h = (int(v) for v in size)
    dur = max(tr.duration_s for tr in trajectories) if duration_s is None else float(duration_s)
    times = frame_times(dur, fps)
    if stereo_ipd_m is not None and len(trajectories) != 1:
        raise RenderError("side-by-side stereo shows one run, not several side by side")
    camera_id(model, camera)             # a camera the model lacks: before the render context (~0.5 s)
    with OffscreenRenderer(model, w, h, quality=quality, readout=readout, stereo_ipd_m=stereo_ipd_m) as r:
        samples = [tr.at(times + tr.t[0]) for tr in trajectories]
        for s in samples:
            s["t"] = times
        labels = [tr.label for tr in trajectories]
        keys = ("t", "x", "theta", "reference", "u")
        for k in range(times.size):
            yield r.render([{key: float(s[key][k]) for key in keys} for s in samples], camera, labels)


def render_video(trajectories: Trajectory | Sequence[Trajectory], path: str | Path, *, model=None, spec=None,
                 camera: str = "three_quarter", size: tuple[int, int] = (1280, 720), fps: float = 30.0,
                 quality: str | Quality = "fast", readout: bool = True, progress=None,
                 crf: int = 20, duration_s: float | None = None, stereo_ipd_m: float | None = None) -> RenderResult:
    """Render trajectories to an H.264 MP4 (yuv420p) with imageio-ffmpeg's ffmpeg.

    Parameters
    ----------
    trajectories : Trajectory or sequence of Trajectory
        Two or more are drawn side by side.
    path : str or Path
        The MP4 to write (its folder is made). Nothing is left there if rendering fails.
    model : mujoco.MjModel, optional
        The scene model; default ``load_model(spec, scene=True)``.
    spec : RigSpec, optional
        The rig spec of the default model (default: the bundled spec).
    camera, size, fps, quality, readout
        As :func:`render_frames`. ``size`` is the whole frame (width, height) in pixels.
    progress : callable, optional
        ``progress(done, total)`` after every frame written (frames); the command line's is a bar on a
        terminal and a line every few seconds off one.
    crf : int
        x264's constant rate factor (0-51, lower is better and bigger; 20 looks clean).
    stereo_ipd_m : float, optional
        Side-by-side stereo (:func:`render_frames`), signalled two ways for VR players: the
        file name (see :func:`stereo_name`; the caller picks it) and the container's own tag:
        Matroska's ``StereoMode`` (``left_right``) for .mkv, or, for .mp4/.mov, the Spherical
        Video V2 ``st3d`` box with ``stereo_mode`` 2 (left-right), which ffmpeg's MP4 muxer
        writes (with ``-strict unofficial``) when remuxing the Matroska file. Not also the
        H.264 frame-packing SEI (x264 ``frame-packing=3``): with both the SEI and ``st3d``,
        ffmpeg 9's own decoder refuses the file (stereo side data twice: "File exists").

    Returns
    -------
    RenderResult

    Raises
    ------
    RenderError
        No offscreen OpenGL, a bad size, camera or frame rate, or ffmpeg failing.
    """
    import imageio_ffmpeg

    trs = [trajectories] if isinstance(trajectories, Trajectory) else list(trajectories)
    if model is None:
        from ballbeam.models.model import load_model
        model = load_model(spec, scene=True)
    w, h = (int(v) for v in size)
    dur = max(tr.duration_s for tr in trs) if duration_s is None else float(duration_s)
    n = frame_times(dur, fps).size
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    stereo = stereo_ipd_m is not None
    mkv_first = stereo and out.suffix.lower() != ".mkv"      # the MP4's st3d box comes from a Matroska remux
    tmp = out.with_name(out.stem + ".partial" + (".mkv" if mkv_first else out.suffix))
    t0 = time.perf_counter()
    frames = render_frames(trs, model, camera=camera, size=(w, h), fps=fps, quality=quality, readout=readout,
                           duration_s=dur, stereo_ipd_m=stereo_ipd_m)
    first = next(frames)    # the OpenGL context exists before ffmpeg starts or a file is made
    params = ["-crf", str(int(crf)), "-preset", "veryfast"]
    if stereo:
        params += ["-metadata:s:v", "stereo_mode=left_right"]
    if tmp.suffix.lower() in (".mp4", ".mov", ".m4v"):
        params += ["-movflags", "+faststart"]
    writer = imageio_ffmpeg.write_frames(
        str(tmp), (w, h), fps=float(fps), codec="libx264", pix_fmt_out="yuv420p", quality=None,
        macro_block_size=2, ffmpeg_log_level="error", output_params=params)
    report = progress if callable(progress) else (lambda done, total: None)      # None or False: no report
    count = 0
    try:
        writer.send(None)
        writer.send(first)
        count = 1
        report(count, n)
        for frame in frames:
            writer.send(frame)
            count += 1
            report(count, n)
        writer.close()
    except (OSError, RuntimeError) as exc:
        frames.close()
        try:
            writer.close()
        except Exception:
            pass
        tmp.unlink(missing_ok=True)
        if isinstance(exc, RenderError):
            raise
        raise RenderError(f"ffmpeg could not write {out} ({reason(exc)})") from None
    except BaseException:
        frames.close()
        writer.close()
        tmp.unlink(missing_ok=True)
        raise
    if mkv_first:
        tmp = _remux_with_st3d(tmp, out)
    tmp.replace(out)
    return RenderResult(path=out, frames=count, size=(w, h), fps=float(fps), duration_s=count / float(fps),
                        wall_s=time.perf_counter() - t0)


def _remux_with_st3d(mkv: Path, out: Path) -> Path:
    """Stream-copy a Matroska file tagged ``StereoMode=left_right`` into ``out``'s container.

    ffmpeg's Matroska demuxer turns the tag into stereo-3D stream side data, from which its MP4
    muxer writes the Spherical Video V2 ``st3d`` box (an "unofficial" box to ffmpeg, hence
    ``-strict unofficial``). Returns the remuxed partial file; the Matroska one is removed.
    """
    import subprocess

    import imageio_ffmpeg

    dst = out.with_name(out.stem + ".partial" + out.suffix)
    cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-nostdin", "-y", "-loglevel", "error", "-i", str(mkv), "-map", "0",
           "-c", "copy", "-strict", "unofficial", "-movflags", "+faststart", str(dst)]
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    except (OSError, subprocess.TimeoutExpired) as exc:
        r = None
        err = reason(exc)
    else:
        err = " ".join(r.stderr.split())[:200]
    mkv.unlink(missing_ok=True)
    if r is None or r.returncode != 0:
        dst.unlink(missing_ok=True)
        raise RenderError(f"ffmpeg could not write {out} ({err or 'remux failed'})")
    return dst


def stereo_name(path: str | Path) -> Path:
    """``path`` with ``_LR`` added before the suffix, unless its name already has a side-by-side tag
    (:data:`STEREO_NAME_TAGS`, as a word between ``_``, ``-``, ``.`` or spaces)."""
    import re

    p = Path(path)
    words = {w.lower() for w in re.split(r"[_\-. ]+", p.stem)}
    if words & set(STEREO_NAME_TAGS):
        return p
    return p.with_name(f"{p.stem}_LR{p.suffix}")
