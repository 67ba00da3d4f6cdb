"""Rendering for the environments: ``rgb_array`` frames and the ``human`` viewer."""

from __future__ import annotations

import numpy as np

__all__ = ["Renderer", "HumanViewer", "display_available", "render_modes"]


def display_available() -> bool:
    """Whether a window can be opened: on Linux a DISPLAY or WAYLAND_DISPLAY; elsewhere assumed."""
    import os
    import sys
    return not sys.platform.startswith("linux") or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def render_modes(declared) -> list[str]:
    """The render modes this machine can serve of those a class declares: ``"human"`` only with a display,
    so that ``gymnasium.utils.env_checker.check_env``, which renders every mode an env declares, passes
    on a headless machine (``render_mode="human"`` there is still one-line RuntimeError at the first render)."""
    return [m for m in declared if m != "human" or display_available()]


class Renderer:
    """Frames of the rig in the scene of ``ballbeam render`` (the same model, cameras and readout)."""

    def __init__(self, spec, width: int, height: int, camera: str):
        import os
        os.environ.setdefault("MUJOCO_GL", "egl")
        from ballbeam.models.model import load_model
        from ballbeam.twin.render import OffscreenRenderer

        self._r = OffscreenRenderer(load_model(spec, scene=True), width, height)
        self._r.camera_id(camera)     # RenderError naming the cameras for a bad one
        self.camera = camera

    def frame(self, t_s: float, x_m: float, theta_rad: float, reference_m: float, motor_V: float) -> np.ndarray:
        p = {"t": t_s, "x": x_m, "theta": theta_rad, "reference": reference_m, "u": motor_V}
        return self._r.render([p], self.camera).copy()

    def close(self) -> None:
        self._r.close()


class HumanViewer:
    """MuJoCo's passive viewer on the scene model, posed at every call and paced to the simulated time.

    The viewer renders on its own thread: the pose is written under its lock (MuJoCo's
    documented rule for ``launch_passive``). Without a display it is one-line RuntimeError
    at the first render. Closing the window stops the updates; the env goes on.
    """

    def __init__(self, spec):
        if not display_available():
            raise RuntimeError("render_mode='human' needs a display (DISPLAY or WAYLAND_DISPLAY); "
                               "use render_mode='rgb_array' for frames")
        import mujoco
        import mujoco.viewer
        from ballbeam.models import model as mm
        from ballbeam.twin.render import Poser

        self._mj = mujoco
        self.model = mm.load_model(spec, scene=True)
        self.data = mujoco.MjData(self.model)
        self._poser = Poser(self.model)     # the thesis' beam, or a lever-arm rig's linkage
        self._v = mujoco.viewer.launch_passive(self.model, self.data)
        self._anchor = None

    def show(self, t_s: float, x_m: float, theta_rad: float, reference_m: float, motor_V: float) -> None:
        import time

        v = self._v
        if not v.is_running():      # the user closed the window
            return
        with v.lock():
            self._poser.pose(self.data, x_m, theta_rad, reference_m, motor_V)
            self._mj.mj_kinematics(self.model, self.data)
        now = time.perf_counter()
        if self._anchor is None or t_s == 0.0:
            self._anchor = now - t_s
        wait = self._anchor + t_s - now
        if wait > 0:                # real time: the simulated time never runs ahead of the wall clock
            time.sleep(wait)
        v.sync()

    def close(self) -> None:
        self._v.close()
