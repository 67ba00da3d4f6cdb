"""``ballbeam/BallBeam-v0``: the MuJoCo twin with the rig's full signal chain as a Gymnasium env.

One ``step(action)`` holds the action (the controller's output, motor volts) for
``env_step_s`` while the 1 kHz inner loop runs the chain and the plant exactly as
``ballbeam simulate`` does: the command limit and low-pass, the 12-bit output, the
amplifier, the motor with its dead zone, the ball on its wires, the position sensor's
filter and 14-bit input, the encoder. The observation is what the controllers see.
"""

from __future__ import annotations

import math

import numpy as np

from . import _backend as B
from ._render import render_modes
from .episode import draw_episode, reference_at, reward, termination_cost
from .options import EnvOptions, options_from_kwargs
from .spaces import action_space, action_volts, observation_space

try:
    import gymnasium as gym
except ModuleNotFoundError as exc:  # pragma: no cover - the hint is the point
    raise ModuleNotFoundError("ballbeam.gym needs gymnasium: pip install 'ballbeam[gym]'") from exc

__all__ = ["BallBeamEnv"]


class BallBeamEnv(gym.Env):
    """The twin as an environment (see :mod:`ballbeam.gym` for spaces, reward and options).

    Parameters
    ----------
    render_mode : None, "rgb_array" or "human"
    options : EnvOptions, optional
    **kwargs
        Overrides of :class:`~ballbeam.gym.options.EnvOptions` fields (what ``gym.make`` passes).
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 100}

    def __init__(self, render_mode: str | None = None, options: EnvOptions | None = None, **kwargs):
        o = options_from_kwargs(options, kwargs)
        spec = B.load_spec(o.spec)
        dt = B.inner_dt_s(spec)
        o = o.for_travel(spec.limits.ball_travel_m)   # the default references for this rig
        o.validate(spec.limits.ball_travel_m, dt)
        if render_mode not in (None, "rgb_array", "human"):
            raise ValueError(f"render_mode={render_mode!r}: None, 'rgb_array' or 'human'")
        self.options, self.rig_spec, self.inner_dt_s = o, spec, dt
        self.ticks_per_step, self.max_steps = o.steps(dt)
        self.render_mode = render_mode
        # "human" only where a display can be opened (the class declares what the env can do anywhere)
        self.metadata = {**type(self).metadata, "render_modes": render_modes(type(self).metadata["render_modes"]),
                         "render_fps": round(1.0 / o.env_step_s)}
        self.v_max = float(spec.motor_voltage_limit_V)      # the action's scale: volts = action * v_max
        self.action_space = action_space()
        self.observation_space = observation_space(spec, dt)
        self.twin = B.ScalarTwin(spec, dt, friction=o.friction, inductance=o.inductance, noise=o.noise)
        self.physics_dt_s = self.twin.physics_dt_s
        self.resolution = B.nominal_resolution(spec)
        self.theta_limit_rad = float(spec.measured_angle_limit_rad)   # the beam's, or a lever-arm servo's
        self.travel_m = float(spec.limits.ball_travel_m)
        self._renderer = None
        self._viewer = None
        self.episode = None
        self.steps = 0
        self.sample_index = 0
        self.reference_m = 0.0

    # --- Gymnasium API ----------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        o = self.options
        ep = self.episode = draw_episode(self.np_random, o, self.physics_dt_s, self.resolution)
        obs = self.twin.reset(ep, self.max_steps * self.ticks_per_step + 1)
        self.steps = 0
        self.sample_index = 0
        self._action = 0.0
        self.reference_m = float(reference_at(o, ep.target_m, 0.0))
        self._obs = np.array(obs, dtype=np.float64)
        if self.render_mode == "human":
            self.render()
        return self._obs.copy(), self._info()

    def step(self, action):
        a = float(action_volts(action, self.v_max).reshape(-1)[0])          # volts
        o, tw = self.options, self.twin
        beam = False
        lim = self.theta_limit_rad
        obs = None
        for _ in range(self.ticks_per_step):
            obs = tw.tick(a)
            if abs(tw.truth()[1]) > lim:
                beam = True
        self.steps += 1
        self.sample_index += self.ticks_per_step
        self._action = a
        t = self.sample_index * self.inner_dt_s
        self.reference_m = float(reference_at(o, self.episode.target_m, t))
        self._obs = np.array(obs, dtype=np.float64)
        r = float(reward(o, obs[0], self.reference_m, a, self.v_max))
        terminated = bool(tw.at_stop or beam)
        if terminated:
            r += float(termination_cost(o, self.travel_m, (self.max_steps - self.steps) * o.env_step_s))
        truncated = (not terminated) and self.steps >= self.max_steps
        info = self._info()
        if terminated:
            info["stop"] = "end_stop" if tw.at_stop else "beam_limit"
        if self.render_mode == "human":
            self.render()
        return self._obs.copy(), r, terminated, truncated, info

    def _info(self) -> dict:
        xt, tht = self.twin.truth()
        info = {"t_s": self.sample_index * self.inner_dt_s, "x_true_m": float(xt), "theta_true_rad": float(tht),
                "board_V": float(self.twin.board_V), "motor_V": float(self.twin.motor_V),
                "reference_m": self.reference_m}
        alpha = self.twin.alpha()
        if alpha is not None:               # a lever arm: theta is the servo's angle, alpha the beam's
            info["alpha_true_rad"] = alpha
        return info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() without a render_mode: make the env with render_mode='rgb_array'")
            return None
        xt, tht = self.twin.truth()
        t = self.sample_index * self.inner_dt_s
        if self.render_mode == "rgb_array":
            if self._renderer is None:
                w, h = self.options.render_size
                self._renderer = B.Renderer(self.rig_spec, int(w), int(h), self.options.camera)
            return self._renderer.frame(t, xt, tht, self.reference_m, self.twin.motor_V)
        if self._viewer is None:
            self._viewer = B.HumanViewer(self.rig_spec)
        self._viewer.show(t, xt, tht, self.reference_m if math.isfinite(self.reference_m) else 0.0, self.twin.motor_V)
        return None

    def close(self):
        for name in ("_renderer", "_viewer"):
            r = getattr(self, name, None)
            if r is not None:
                r.close()
                setattr(self, name, None)
        super().close()
