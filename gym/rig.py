"""``ballbeam/BallBeamRig-v0``: a board (the virtual rig or a Quanser card) as a Gymnasium env.

The same spaces, reward and options as ``ballbeam/BallBeam-v0``; every command goes through
the hardware loop's :class:`~ballbeam.hardware.safety.SafetyLayer` (board limit, low-pass,
soft start, stop limits) and every inner period is paced by the loop's clock (on a virtual
board, by default, as fast as it goes; ``realtime=True`` paces it too).

- ``reset`` opens the board (a virtual board anew each episode, with its ball at the
  episode's start), zeroes the encoder (the beam level; a BB01 at rest, as Quanser's code
  does), then holds the beam level through the safety layer's soft start (``ramp_s``) with
  the levelling law that ``rig run`` uses (:class:`ballbeam.hardware.levelling.Leveller`: the
  setpoint moving to level at a limited rate, the PID cascade's beam-angle gain, the hold's
  voltage), and waits for the ball to settle (its mean sensed position over ``settle_hold_s``
  windows moving slower than ``settle_speed_m_s``). On a real rig it first asks the user to
  place the ball (``place_ball(x0_m)``, by default a prompt on the terminal), with the ball
  limit off until then (the ball is not on the beam: every other limit holds).
- ``step`` holds the action for ``env_step_s``, period by period: write through the safety
  layer, wait for the tick, read, calibrate, check. A safety stop terminates the episode
  (``info["stop"]`` is the loop's stop reason) and leaves 0 V on the motor.
- ``close`` writes 0 V and closes the board, whatever fails (also on garbage collection).

The policy must answer within the loop's deadline (``deadline_s``, 20 ms) on a paced board,
after ``reset`` too: the motor holds the last output meanwhile, and a late sample stops the
run (on a real board the watchdog zeroes the output after ``watchdog_timeout_s`` anyway).
While the user places the ball on the thesis' rig the motor is at 0 V with the watchdog off (its
balanced beam stays where it is); on a lever-arm rig (a BB01), whose beam falls back to rest at 0 V,
the beam is held level meanwhile, the watchdog reloaded every period, and ``place_ball`` runs on a
thread of its own (:func:`ballbeam.hardware.levelling.holds_while_placing`).

Stopping is the bridge's one way (:mod:`ballbeam.gym._rig`, :class:`ballbeam.hardware.stopping.Supervisor`):
every board call runs on the supervisor's board thread; every stop signal (SIGINT, SIGTERM, SIGHUP,
SIGQUIT, SIGUSR1, SIGUSR2, SIGALRM, SIGPIPE) ends the program at 0 V with the board closed,
through ``SystemExit(128 + signal)``; a call that hangs inside ``step`` cannot hold it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from . import _backend as B
from .episode import draw_episode, reference_at, reward, termination_cost
from .options import EnvOptions, options_from_kwargs
from .spaces import action_space, action_volts, observation_space
from ballbeam.hardware.levelling import (LevelOptions, Leveller, Placing, ask_on_terminal, hold_until_level,
                                         hold_while_placing, holds_while_placing)
from ballbeam.hardware.loop_types import LoopOptions

try:
    import gymnasium as gym
except ModuleNotFoundError as exc:  # pragma: no cover
    raise ModuleNotFoundError("ballbeam.gym needs gymnasium: pip install 'ballbeam[gym]'") from exc

__all__ = ["BallBeamRigEnv", "RigOptions"]

#: Stop reasons of the safety layer that end an episode as the task's failure (the rest are faults).
_TASK_STOPS = ("ball_limit", "beam_limit")


@dataclass(frozen=True)
class RigOptions:
    """How the rig env drives its board: the env's own fields, and the run's :class:`LoopOptions`.

    board : "virtual" or a Quanser card type ("q4", "q8_usb", ...)
    card_id : the Quanser card's identifier
    level_s : how long reset holds the beam level at least (s; at least the loop's ``ramp_s``)
    level_tolerance_rad : the beam counts as level within this
    settle_speed_m_s, settle_hold_s : the ball has settled when its mean sensed position moves less than this
        speed over one window of that length
    settle_timeout_s : reset gives up waiting (and says so in ``info["settled"]``) after this
    loop : the run's options (:class:`~ballbeam.hardware.loop_types.LoopOptions`, the one options class of
        a rig run): ``ramp_s`` (the soft start at every reset), ``realtime`` (default: True on a Quanser
        card, False on the virtual board), ``deadline_s``, ``watchdog_timeout_s`` (armed at the first
        reset, reloaded every period; 0: off, on a real board that or more than 0.1 s needs
        ``accept_spec_limits``), ``accept_spec_limits``, ``log_path`` and ``overwrite_log`` (a run log of
        every period from the first reset to ``close``, as ``rig run`` writes its DIR/run.csv), ``handle_signals``
        (the supervisor of :mod:`ballbeam.hardware.stopping`), ... Their names are keyword arguments of
        the env as the env's own fields are (``gym.make(..., ramp_s=0.0)``).
    """

    board: str = "virtual"
    card_id: str = "0"
    level_s: float = 1.5
    level_tolerance_rad: float = math.radians(1.0)
    settle_speed_m_s: float = 0.005
    settle_hold_s: float = 0.3
    settle_timeout_s: float = 10.0
    loop: LoopOptions | None = None


def _prompt_place_ball(x0_m: float) -> bool:
    """The default ``place_ball``: a prompt on the terminal; False on end of file (the person gave up)."""
    return ask_on_terminal(f"place the ball at {x0_m * 100:+.1f} cm from the centre (beam level) and press Enter ")


class BallBeamRigEnv(gym.Env):
    """A board through the 1 kHz loop's safety layer (see the module docstring).

    Parameters
    ----------
    board : str
        ``"virtual"`` or a Quanser card type; shorthand for ``rig=RigOptions(board=...)``.
    render_mode : None or "rgb_array"
        Frames of the measured motion in the scene of ``ballbeam render``.
    options : EnvOptions, optional
    rig : RigOptions, optional
    place_ball : callable, optional
        Called with the start position before each episode on a real board (default: a prompt).
    **kwargs
        :class:`EnvOptions`, :class:`RigOptions` or :class:`~ballbeam.hardware.loop_types.LoopOptions`
        field overrides.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}

    def __init__(self, board: str | None = None, render_mode: str | None = None, options: EnvOptions | None = None,
                 rig: RigOptions | None = None, place_ball: Callable[[float], None] | None = None, **kwargs):
        from dataclasses import fields, replace

        rig_names = {f.name for f in fields(RigOptions)} - {"loop"}
        loop_names = {f.name for f in fields(LoopOptions)}
        rkw = {k: kwargs.pop(k) for k in list(kwargs) if k in rig_names}
        lkw = {k: kwargs.pop(k) for k in list(kwargs) if k in loop_names}
        if board is not None:
            rkw["board"] = board
        ro = replace(rig if rig is not None else RigOptions(), **rkw)
        lo = ro.loop if ro.loop is not None else LoopOptions(realtime=ro.board != "virtual")
        ro = replace(ro, loop=replace(lo, **lkw))
        o = options_from_kwargs(options, kwargs)
        if o.randomisation.active:    # the board (real or virtual) is driven as it is: nothing would draw them
            raise ValueError("randomisation is the twin env's (ballbeam/BallBeam-v0); the rig env drives its "
                             "board as it is")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r}: None or 'rgb_array'")
        spec = B.load_spec(o.spec)
        dt = B.inner_dt_s(spec)
        o = o.for_travel(spec.limits.ball_travel_m)   # the default references for this rig
        o.validate(spec.limits.ball_travel_m, dt)
        if not (ro.level_s >= ro.loop.ramp_s >= 0):
            raise ValueError("level_s must be at least ramp_s, and ramp_s non-negative")
        self.options, self.rig_options, self.rig_spec, self.inner_dt_s = o, ro, spec, dt
        self.ticks_per_step, self.max_steps = o.steps(dt)
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "render_fps": round(1.0 / o.env_step_s)}
        self.v_max = float(spec.motor_voltage_limit_V)
        self.action_space = action_space()
        self.observation_space = observation_space(spec, dt)
        self.travel_m = float(spec.limits.ball_travel_m)
        self.place_ball = place_ball if place_ball is not None else _prompt_place_ball
        meta = {**dict(ro.loop.meta or {}), "gym": {"env": "ballbeam/BallBeamRig-v0"}}
        self.link = B.RigLink(spec, dt, board=ro.board, card_id=ro.card_id, options=replace(ro.loop, meta=meta))
        self.leveller = Leveller(spec, dt, LevelOptions(tolerance_rad=ro.level_tolerance_rad, hold_s=ro.settle_hold_s))
        self.hold_while_placing = ro.board != "virtual" and holds_while_placing(spec)
        self._renderer = None
        self.steps = 0
        self.sample_index = 0
        self.reference_m = 0.0
        self._last = (0.0, 0.0, 0.0, 0.0)
        self._board_V = 0.0
        self._truth = None

    # --- reset: open, level, settle ---------------------------------------------------------
    def _hold_level(self, min_s: float, settle: bool) -> bool:
        """Hold the beam level (:func:`ballbeam.hardware.levelling.hold_until_level`, from the last
        observation) for at least ``min_s``; with ``settle`` until the ball is still too: the means of its
        sensed position over two consecutive ``settle_hold_s`` windows differ by less than
        ``settle_speed_m_s`` times the window (a mean, as the sensed rate is noisy). True when level (and
        settled) before the timeout."""
        ro, link = self.rig_options, self.link
        dt = self.inner_dt_s
        n_min = int(round(min_s / dt))
        n_hold = max(1, int(round(ro.settle_hold_s / dt)))
        st = {"block": [], "prev": None, "still": not settle}

        def read():
            obs = self._last = link.observe()
            if link.tripped:
                return None
            if settle:
                st["block"].append(obs[0])
                if len(st["block"]) == n_hold:
                    mean = sum(st["block"]) / n_hold
                    prev = st["prev"]
                    st["still"] = prev is not None and abs(mean - prev) <= ro.settle_speed_m_s * ro.settle_hold_s
                    st["prev"], st["block"] = mean, []
            return obs[2]

        first = self._last[2]
        r = hold_until_level(self.leveller, read, self._write_level, min_periods=n_min + 1,
                             max_periods=n_min + int(round(ro.settle_timeout_s / dt)) + 1,
                             until=lambda: st["still"], first=first if math.isfinite(first) else 0.0)
        return r == "level"

    def _write_level(self, u: float) -> None:
        self._board_V = self.link.send(u, math.nan)

    def _hold_while_placing(self, x0_m: float) -> Placing:
        """On the board thread: hold the beam level while ``place_ball`` runs on a thread of its own."""
        link = self.link

        def read():
            obs = self._last = link.observe()
            return None if link.tripped else obs[2]

        placing = Placing(lambda: self.place_ball(x0_m))
        hold_while_placing(self.leveller, read, self._write_level, placing, first=self._last[2])
        return placing

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        o, ro, link = self.options, self.rig_options, self.link
        ep = self.episode = draw_episode(self.np_random, o)
        virtual = ro.board == "virtual"
        fresh = virtual or link.board is None
        if fresh:
            link.open(seed=ep.chain_seed, x0_m=ep.x0_m, friction=o.friction, inductance=o.inductance, noise=o.noise)

        hold = self.hold_while_placing

        def level_beam():
            # the encoder zeroed when the board is fresh (the beam level at open on the virtual board, levelled
            # by hand on the thesis' rig, Sec. 6.1.2; a BB01 at rest); later it keeps its zero and only the soft
            # start restarts. The ball is not on a real rig's beam yet: no ball limit until it is placed
            link.start(zero_encoder=fresh)
            link.safety.ball_limit = virtual
            self.leveller.reset()
            self._last = link.observe()
            lev = self._hold_level(ro.level_s, settle=False)
            # the thesis' rig at 0 V with the watchdog off: the person may take any time; a BB01 held level
            errs = [] if (virtual or hold or link.tripped) else link.pause()
            return lev, errs

        level, errors = link.call(level_beam)
        if link.tripped:
            raise RuntimeError(f"the rig stopped while levelling: {link.tripped} ({link.safety.detail})")
        if errors:
            raise RuntimeError(f"the rig could not be paused for the ball: {'; '.join(errors)}")
        placed, error = True, None
        if hold:
            placing = link.call(lambda: self._hold_while_placing(ep.x0_m))
            error = placing.error
            placed = placing.state is True or link.tripped is not None   # a trip is reported below
        elif not virtual:
            placed = self.place_ball(ep.x0_m) is not False   # on this thread: no board call meanwhile
        if error is not None or not placed:
            link.stop()                                      # 0 V now, not the watchdog's expiry
            if error is not None:
                raise error
            raise RuntimeError("the ball was not placed (standard input closed): the rig is at 0 V")

        def settle():
            if not virtual and not hold:
                link.start(zero_encoder=False)
                self._last = link.observe()
            link.safety.ball_limit = True
            ok = self._hold_level(ro.settle_hold_s, settle=True)
            self._truth = link.truth()
            return ok

        settled = link.call(settle)
        if link.tripped:
            raise RuntimeError(f"the rig stopped while levelling: {link.tripped} ({link.safety.detail})")
        self.steps = 0
        self.sample_index = 0
        self.reference_m = float(reference_at(o, ep.target_m, 0.0))
        info = self._info()
        info.update(level=level, settled=settled)
        return np.array(self._last, dtype=np.float64), info

    # --- step -------------------------------------------------------------------------------
    def step(self, action):
        a = float(action_volts(action, self.v_max).reshape(-1)[0])
        o, link = self.options, self.link
        ref = self.reference_m

        def periods():
            obs = self._last
            for _ in range(self.ticks_per_step):
                self._board_V = link.send(a, ref)
                obs = link.observe()
                if link.tripped:
                    break
            self._truth = link.truth()
            return obs

        try:
            obs = link.call(periods)
        except SystemExit:
            raise                              # a stop signal's way out: the board is at 0 V and closed
        except BaseException:
            try:
                link.stop()
            except Exception:  # noqa: BLE001 - the error in flight is the one to report
                pass
            raise
        stop = link.tripped
        if stop is not None and not all(math.isfinite(v) for v in obs):
            obs = self._last                   # a failed read: keep the last good observation
        self._last = obs
        self.steps += 1
        self.sample_index += self.ticks_per_step
        t = self.sample_index * self.inner_dt_s
        self.reference_m = float(reference_at(o, self.episode.target_m, t))
        r = float(reward(o, obs[0], self.reference_m, a, self.v_max))
        terminated = stop is not None
        if terminated:
            r += float(termination_cost(o, self.travel_m, (self.max_steps - self.steps) * o.env_step_s))
        truncated = (not terminated) and self.steps >= self.max_steps
        info = self._info()
        if terminated:
            info["stop"] = stop
            info["stop_detail"] = link.safety.detail
            info["fault"] = stop not in _TASK_STOPS
        obs_out = np.clip(np.array(obs, dtype=np.float64), self.observation_space.low, self.observation_space.high)
        return obs_out, r, terminated, truncated, info

    def _info(self) -> dict:
        truth = self._truth
        xt, tht = truth if truth is not None else (math.nan, math.nan)
        return {"t_s": self.sample_index * self.inner_dt_s, "x_true_m": float(xt), "theta_true_rad": float(tht),
                "board_V": float(self._board_V), "motor_V": float(self.link.motor_V(self._board_V)),
                "reference_m": self.reference_m, "late_max_s": self.link.late_max_s}

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            w, h = self.options.render_size
            self._renderer = B.Renderer(self.rig_spec, int(w), int(h), self.options.camera)
        x, _, th, _ = self._last
        return self._renderer.frame(self.sample_index * self.inner_dt_s, x, th, self.reference_m,
                                    self.link.motor_V(self._board_V))

    def close(self):
        errors = self.link.close()       # 0 V and close, whatever fails, on the board thread
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()
        if errors:
            gym.logger.warn(f"closing the board: {'; '.join(errors)}")

    def __del__(self):
        try:
            self.link.close()            # an env never closed leaves no board open and no handler behind
        except Exception:  # noqa: BLE001
            pass
