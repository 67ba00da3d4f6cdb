"""The vector form of ``ballbeam/BallBeam-v0``: ``num_envs`` twins in one ``mujoco.batch.Batch``.

``gym.make_vec("ballbeam/BallBeam-v0", num_envs=N, vectorization_mode="vector_entry_point")``.
The physics of all sub-envs advances in one multithreaded batch call per env step, the chain
in numpy over the sub-envs (:class:`ballbeam.gym._backend.BatchTwin`). Sub-env ``i`` of
``reset(seed=s)`` is the single env of ``reset(seed=s + i)`` (Gymnasium's convention for its
own vector envs): it draws the same episode, noise included, and steps through the same
arithmetic, so the two give the same trajectories (tests/test_gym_vector.py), on the thesis' rig
and on a lever-arm spec (``spec="bb01"``: theta the servo's angle, ``info["alpha_true_rad"]`` the
beam's; tests/test_gym_lever_vector.py).

Autoreset is Gymnasium's default ``NEXT_STEP``: the step after a sub-env's episode ends
resets it (its action is ignored, reward 0) and returns its first observation.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces as gspaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import _backend as B
from .episode import draw_episode, reference_at, reward, termination_cost
from .options import EnvOptions, check_batch_memory, options_from_kwargs
from .spaces import action_space, action_volts, observation_space

__all__ = ["BallBeamVectorEnv"]


class BallBeamVectorEnv(VectorEnv):
    """``num_envs`` twins stepped together; options as :class:`~ballbeam.gym.env.BallBeamEnv`.

    Parameters
    ----------
    num_envs : int
    options : EnvOptions, optional
    nthread : int
        Threads of the batch (0: every CPU this process may use).
    **kwargs
        :class:`~ballbeam.gym.options.EnvOptions` overrides.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, options: EnvOptions | None = None, *, nthread: int = 0,
                 render_mode: str | None = None, max_episode_steps: int | None = None, **kwargs):
        if render_mode is not None:
            raise ValueError("the vector env does not render; render a single env")
        if max_episode_steps is not None:
            raise ValueError("the episode length is the option duration_s")
        o = options_from_kwargs(options, kwargs)
        spec = B.load_spec(o.spec)
        dt = B.inner_dt_s(spec)
        o = o.for_travel(spec.limits.ball_travel_m)   # the default references for this rig
        o.validate(spec.limits.ball_travel_m, dt)
        self.num_envs = n = int(num_envs)
        if n < 1:
            raise ValueError("num_envs must be at least 1")
        self.options, self.rig_spec, self.inner_dt_s = o, spec, dt
        self.ticks_per_step, self.max_steps = o.steps(dt)
        check_batch_memory(n, self.max_steps * self.ticks_per_step + 1)   # before anything is allocated
        self.v_max = float(spec.motor_voltage_limit_V)      # the action's scale: volts = action * v_max
        self.single_action_space = action_space()
        self.single_observation_space = observation_space(spec, dt)
        self.action_space = batch_space(self.single_action_space, n)
        self.observation_space = batch_space(self.single_observation_space, n)
        self.render_mode = None
        self.twin = B.BatchTwin(spec, dt, n, self.max_steps * self.ticks_per_step + 1, friction=o.friction,
                                inductance=o.inductance, noise=o.noise, nthread=nthread)
        self.physics_dt_s = self.twin.physics_dt_s
        self.resolution = B.nominal_resolution(spec)
        self.theta_limit_rad = float(spec.measured_angle_limit_rad)   # the beam's, or a lever-arm servo's
        self.travel_m = float(spec.limits.ball_travel_m)
        self._rngs = [seeding.np_random(None)[0] for _ in range(n)]
        self.targets = np.zeros(n)
        self.steps = np.zeros(n, dtype=np.int64)
        self.sample_index = np.zeros(n, dtype=np.int64)
        self.reference_m = np.zeros(n)
        self._autoreset = np.zeros(n, dtype=bool)
        self._last_action = np.zeros(n)

    def _reset_ids(self, ids: np.ndarray) -> None:
        o = self.options
        eps = [draw_episode(self._rngs[i], o, self.physics_dt_s, self.resolution) for i in ids]
        self.twin.reset(ids, eps)
        self.targets[ids] = [e.target_m for e in eps]
        self.steps[ids] = 0
        self.sample_index[ids] = 0
        self.reference_m[ids] = reference_at(o, self.targets[ids], np.zeros(len(ids)))
        self._last_action[ids] = 0.0

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        n = self.num_envs
        if seed is not None:
            seeds = list(seed) if isinstance(seed, (list, tuple, np.ndarray)) else [int(seed) + i for i in range(n)]
            if len(seeds) != n:
                raise ValueError(f"{len(seeds)} seeds for {n} envs")
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
        ids = np.arange(n)
        self._reset_ids(ids)
        self._autoreset[:] = False
        return self.twin.obs.copy(), self._infos()

    def step(self, actions):
        o = self.options
        a = action_volts(actions, self.v_max).reshape(self.num_envs, -1)[:, 0]    # volts
        resetting = np.flatnonzero(self._autoreset)
        active = np.flatnonzero(~self._autoreset)
        if resetting.size:
            self._reset_ids(resetting)
        tw = self.twin
        tw.step(active, a[active], self.ticks_per_step)
        self.steps[active] += 1
        self.sample_index[active] += self.ticks_per_step
        self._last_action[active] = a[active]
        t = self.sample_index * self.inner_dt_s
        self.reference_m[active] = reference_at(o, self.targets[active], t[active])
        rew = np.zeros(self.num_envs)
        rew[active] = reward(o, tw.obs[active, 0], self.reference_m[active], a[active], self.v_max)
        beam = tw.max_abs_theta > self.theta_limit_rad
        terminated = np.zeros(self.num_envs, dtype=bool)
        terminated[active] = (tw.at_stop | beam)[active]
        left = (self.max_steps - self.steps) * o.env_step_s
        rew[terminated] += termination_cost(o, self.travel_m, left[terminated])
        truncated = np.zeros(self.num_envs, dtype=bool)
        truncated[active] = (~terminated & (self.steps >= self.max_steps))[active]
        self._autoreset = terminated | truncated
        infos = self._infos()
        return tw.obs.copy(), rew, terminated, truncated, infos

    def _infos(self) -> dict:
        tw = self.twin
        info = {"t_s": self.sample_index * self.inner_dt_s, "x_true_m": tw.x_true.copy(),
                "theta_true_rad": tw.th_true.copy(), "board_V": tw.board_V.copy(), "motor_V": tw.motor_V.copy(),
                "reference_m": self.reference_m.copy()}
        if tw.alpha_true is not None:      # a lever arm: theta is the servo's angle, alpha the beam's
            info["alpha_true_rad"] = tw.alpha_true.copy()
        return info

    def close_extras(self, **kwargs):
        self.twin = None
