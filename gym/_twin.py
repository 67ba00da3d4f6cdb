"""The twins behind the Gymnasium environments: one (:class:`ScalarTwin`) and a batch (:class:`BatchTwin`).

Both step the closed-loop period of :func:`ballbeam.control.closed_loop.period` with the agent's
action in the controller's place: the chain's own steps (:func:`ballbeam.models.chain.chain_steps`:
``condition``, ``actuate``, then the plant, then ``sense`` and ``calibrate``; floats for one env through
:class:`~ballbeam.control.closed_loop.ChainedPlant`, numpy over the sub-envs for the batch), on the
chain's :class:`~ballbeam.models.chain.ChainConstants`, with each sub-env's noise as its
:class:`~ballbeam.models.chain.SignalChain` draws it, the plant of ``twin.sim.make_plant`` and
``models.model.ball_x_m``.

Computation delay (``Randomisation.delay_s``): ``D`` physics steps between a sample and the
output it computes, ``D = q n + r`` with ``n`` physics steps a period: ``q`` whole periods in
a delay line of the motor volts, and ``r`` physics steps of the plant's own hold of the last
input (``MujocoPlant.delay_steps``). The batch writes the same per-physics-step inputs.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from ballbeam.twin.batch_loop import DelayLine
from ballbeam.twin.batch_loop import cores as _cores

from ._chain_draws import nominal_resolution
from ._layout import MODEL_FIELDS, Layout, ModelDraws
from .episode import Episode

__all__ = ["ScalarTwin", "BatchTwin", "RateFilter", "noise_spec", "RATE_CUTOFF_HZ"]

#: The corner of the filtered differences the state-feedback controllers use (Hz): the default of
#: ``control.runtime.StateFeedback`` and of ``build_controller``'s designs.
RATE_CUTOFF_HZ = 50.0


def noise_spec(spec, scale: float):
    """The spec with its three noise levels times ``scale`` (the spec itself for 1)."""
    if scale == 1.0:
        return spec
    nz = spec.noise
    return spec.with_values({"noise.position_std_m": nz.position_std_m * scale,
                             "noise.angle_std_rad": nz.angle_std_rad * scale,
                             "noise.input_std_V": nz.input_std_V * scale})


class RateFilter:
    """The observation's rates: the state-feedback controllers' filtered differences
    (``control.runtime.StateFeedback``: ``v = a v + (1 - a)/dt (y - y_prev)``, ``a = exp(-2 pi fc dt)``),
    on floats (one env) or numpy arrays (the vector env) alike; the first sample gives 0."""

    def __init__(self, dt_s: float, cutoff_Hz: float = RATE_CUTOFF_HZ):
        self.a = math.exp(-2.0 * math.pi * cutoff_Hz * dt_s)
        self.b = (1.0 - self.a) / dt_s

    def start(self, x, th):
        """The state after the first sample: (vx, vth, x, th), rates 0."""
        return x - x, th - th, x, th

    def step(self, state, x, th):
        vx, vth, px, pth = state
        a, b = self.a, self.b
        return a * vx + b * (x - px), a * vth + b * (th - pth), x, th


def _twin_plant(spec, dt_s: float, chain):
    from ballbeam.twin.sim import make_plant
    return make_plant("twin", spec, dt_s, chain)


class ScalarTwin:
    """The twin with the full chain, one inner tick at a time, in :func:`ballbeam.twin.sim.simulate`'s
    order (sense -> calibrate -> [action] -> condition -> actuate -> advance): the chain's steps of
    :class:`~ballbeam.control.closed_loop.ChainedPlant`.

    ``reset`` returns the sensed ``(x, x_dot, theta, theta_dot)`` of sample 0; ``tick(u_cmd)``
    applies one motor-volt command for one period and returns those of the next sample.
    """

    def __init__(self, spec, dt_s: float, *, friction: bool = True, inductance: bool = True, noise: bool = True):
        from ballbeam.models.chain import Chain, ChainConstants

        self.spec, self.dt_s = spec, float(dt_s)
        self.chain = Chain(friction=friction, inductance=inductance, noise=noise)
        self.plant = _twin_plant(spec, self.dt_s, self.chain)
        self.constants = ChainConstants.from_spec(spec, self.dt_s, self.chain)
        self.amp = self.constants.amplifier_gain
        self.rates = RateFilter(self.dt_s)
        self.layout = Layout(spec, self.plant)
        self.draws = ModelDraws(self.plant.model, self.plant.ix, spec, friction)
        self._modified = False
        self._torque = 0.0
        self.rig = None
        self.delay_steps = 0
        self.board_V = self.motor_V = 0.0

    @property
    def model(self):
        return self.plant.model

    @property
    def physics_dt_s(self) -> float:
        """The plant's physics step (s): the spec's ``sampling.physics_dt_s``."""
        return float(self.plant.physics_dt_s)

    @property
    def substeps(self) -> int:
        return int(self.plant.n)

    def _apply(self, factors: dict | None) -> None:
        import mujoco
        m = self.plant.model
        self._torque = self.draws.friction(factors)[1]
        if factors is None and not self._modified:
            return
        for f, i, v in self.draws.fields(factors):
            getattr(m, f)[i] = v
        mujoco.mj_setConst(m, self.plant.data)
        self._modified = factors is not None

    def reset(self, ep: Episode, n_samples: int) -> tuple[float, float, float, float]:
        """Start the episode ``ep`` (its draws: :func:`~ballbeam.gym.episode.draw_episode`) with noise
        for ``n_samples`` samples."""
        from ballbeam.control.closed_loop import ChainedPlant
        from ballbeam.models.chain import ChainConstants

        self._apply(ep.factors)
        c = self.constants if ep.noise_scale == 1.0 else \
            ChainConstants.from_spec(noise_spec(self.spec, ep.noise_scale), self.dt_s, self.chain)
        if ep.resolution is not None:
            c = c.with_resolution(self.spec, *ep.resolution)
        # the plant's sensor at the drawn gain, the calibration at the nominal one
        self.rig = ChainedPlant(self.spec, self.plant, self.dt_s, seed=ep.chain_seed, noise_samples=n_samples,
                                constants=c, sensor_gain_factor=ep.sensor_gain)
        steps = self.rig.sc.steps
        self._calibrate, self._condition = steps.calibrate, steps.condition
        q, r = divmod(int(ep.delay_steps), self.substeps)
        self.delay_steps = int(ep.delay_steps)
        self.plant.delay_steps = r        # the plant holds its last input for r physics steps
        self._line = deque([0.0] * q) if q else None
        self.rig.reset(ep.x0_m, 0.0)              # the plant's reset clears the applied forces: the drawn
        self.plant.data.qfrc_applied[self.draws.hinge_dof] = self._torque   # friction's constant part after it
        self.board_V = self.motor_V = 0.0
        x, th = self._measure()
        self._rs = self.rates.start(x, th)
        return x, self._rs[0], th, self._rs[1]

    def _measure(self) -> tuple[float, float]:
        counts, v_ai = self.rig.sense()
        return self._calibrate(counts, v_ai)

    def tick(self, u_cmd_V: float) -> tuple[float, float, float, float]:
        rig = self.rig
        b, u = rig.actuate(self._condition(u_cmd_V / self.amp))
        self.board_V, self.motor_V = b, u
        line = self._line
        if line is not None:        # q whole periods of computation delay
            line.append(u)
            u = line.popleft()
        rig.advance(u)
        x, th = self._measure()
        self._rs = rs = self.rates.step(self._rs, x, th)
        return x, rs[0], th, rs[1]

    def truth(self) -> tuple[float, float]:
        """(ball position m, measured angle rad: the beam's, or a lever arm's servo angle)."""
        return self.plant.observe()

    def alpha(self) -> float | None:
        """A lever arm's beam angle (rad) now; None on the thesis' rig (its beam angle is theta)."""
        return float(self.plant.extras()[0]) if self.layout.lever else None

    @property
    def at_stop(self) -> bool:
        return bool(self.plant.left_beam)


class BatchTwin:
    """``nsim`` twins in one ``mujoco.batch.Batch`` with the chain's steps on numpy arrays
    (:func:`~ballbeam.models.chain.chain_steps`), an env step at a time.

    The command path of a held action does not depend on the sensors, so one env step is: the
    chain's ``condition`` and ``actuate`` over its ``m`` ticks (numpy over the envs, a loop over
    the ticks), one ``Batch.rollout`` of ``m n`` physics steps (``n`` a period) recording
    ``qpos``, then the chain's ``sense`` and ``calibrate`` over the states at the ends of the
    periods. The constants are the scalar twin's; each sub-env's noise is what ``SignalChain``
    draws for its seed, so a sim and a :class:`ScalarTwin` with the same seed agree bit for bit.
    """

    def __init__(self, spec, dt_s: float, nsim: int, n_samples: int, *, friction: bool = True,
                 inductance: bool = True, noise: bool = True, nthread: int = 0):
        import mujoco
        import mujoco.batch as mbatch
        from ballbeam.models.chain import Chain, ChainConstants

        self._mj = mujoco
        self.spec, self.dt_s, self.nsim, self.n_samples = spec, float(dt_s), int(nsim), int(n_samples)
        self.chain = Chain(friction=friction, inductance=inductance, noise=noise)
        # the scalar twin's plant: its model, indices, stops, and its reset places each sub-env's ball
        self._plant = plant = _twin_plant(spec, self.dt_s, self.chain)
        self.model, self.ix, self.nsub = plant.model, plant.ix, int(plant.n)
        self.stop_x_m = plant.stop_x_m
        self.layout = Layout(spec, plant)
        self.draws = ModelDraws(self.model, self.ix, spec, friction)
        self.constants = ChainConstants.from_spec(spec, self.dt_s, self.chain)
        self.rates = RateFilter(self.dt_s)
        self.batch = mbatch.Batch(self.model, nsim=self.nsim, nthread=nthread or _cores())
        self._qpos, self._qvel = self.batch.bind("qpos"), self.batch.bind("qvel")
        self._act, self._ctrl = self.batch.bind("act"), self.batch.bind("ctrl")
        self._qfrc = self.batch.bind("qfrc_applied")
        self._ctrl_spec = int(mujoco.mjtState.mjSTATE_CTRL)
        self._expanded = False
        n, S = self.nsim, self.n_samples
        self.pos_n, self.ang_n, self.in_n = np.zeros((n, S)), np.zeros((n, S)), np.zeros((n, S))
        self.k = np.zeros(n, dtype=np.int64)
        self.v_sen, self.cmd_state = np.zeros(n), np.zeros(n)
        self.vx, self.vth = np.zeros(n), np.zeros(n)
        self.prev_x, self.prev_th = np.zeros(n), np.zeros(n)
        self.x_true, self.th_true = np.zeros(n), np.zeros(n)
        self.alpha_true = np.zeros(n) if self.layout.lever else None   # a lever arm's beam angle
        # the chain's draws: the position sensor's gain factor, (DAC bits, ADC bits, counts/rev)
        self.sensor_gain = np.ones(n)
        self._res0 = np.array(nominal_resolution(spec), dtype=np.int64)
        self.resolution = np.tile(self._res0, (n, 1))
        self._coarse = False
        self.board_V, self.motor_V = np.zeros(n), np.zeros(n)
        self.obs = np.zeros((n, 4))
        self.at_stop = np.zeros(n, dtype=bool)
        self.max_abs_theta = np.zeros(n)
        # computation delay: q whole periods (the batched loop's delay line of motor volts), r physics steps
        self.delay_q, self.delay_r = np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64)
        self._line = DelayLine(self.delay_q)
        self._w_last = np.zeros(n)          # the plant's last input (motor volts + noise), for the r-step hold

    def start_data(self, x0_m: float = 0.0):
        """The scalar plant's MjData at rest with the ball at ``x0_m`` on the nominal model (what a sub-env's
        reset copies into the batch; for a benchmark's floor of the same start)."""
        self._plant.reset(float(x0_m), 0.0)
        return self._plant.data

    def _constants(self, ids: np.ndarray, c):
        """``c`` at the resolutions of the sims ``ids`` (``c`` itself while every sim has the spec's)."""
        if not self._coarse:
            return c
        r = self.resolution[ids]
        return c.with_resolution(self.spec, r[:, 0], r[:, 1], r[:, 2])

    @property
    def physics_dt_s(self) -> float:
        """The physics step (s): the spec's ``sampling.physics_dt_s``, the scalar twin's."""
        return float(self._plant.physics_dt_s)

    def _chain(self, ids: np.ndarray):
        """(state, steps) of the chain of the sims ``ids``: their filters' states, their resolutions'
        constants (calibrated at the nominal sensor gain), their sensors' gains."""
        from ballbeam.models.chain import NUMPY, ChainState, chain_steps
        st = ChainState(self.v_sen[ids], self.cmd_state[ids])
        return st, chain_steps(NUMPY, self._constants(ids, self.constants), st, self.sensor_gain[ids])

    def reset(self, ids: np.ndarray, eps: list[Episode]) -> None:
        """Start the sims ``ids`` at rest on their episodes ``eps`` (the single env's draws)."""
        from ballbeam.models.chain import ChainConstants, noise_tracks

        ids = np.asarray(ids, dtype=np.int64)
        x0_m = np.array([e.x0_m for e in eps])
        factors = [e.factors for e in eps] if any(e.factors is not None for e in eps) else None
        self.sensor_gain[ids] = [e.sensor_gain for e in eps]
        self.resolution[ids] = [self._res0 if e.resolution is None else e.resolution for e in eps]
        self._coarse = bool(np.any(self.resolution != self._res0))
        if factors is not None or self._expanded:
            if not self._expanded:
                for f in MODEL_FIELDS:
                    self.batch.expand(f)
                self._expanded = True
            for j, i in enumerate(ids):
                for f, idx, v in self.draws.fields(None if factors is None else factors[j]):
                    self.batch.expand(f)[i, idx] = v
            self.batch.set_const(ids)
        self.batch.reset(ids=ids, stage=self._mj.mjtStage.mjSTAGE_NONE)
        plant, hinge = self._plant, self.draws.hinge_dof
        d = plant.data
        for j, i in enumerate(ids):
            plant.reset(float(x0_m[j]), 0.0)           # the single env's placing, on the nominal model
            self._qpos[i] = d.qpos
            self._qvel[i] = d.qvel
            if self._act.size:
                self._act[i] = d.act
            self._ctrl[i] = d.ctrl
            self._qfrc[i, hinge] = self.draws.friction(None if factors is None else factors[j])[1]
            scale = float(eps[j].noise_scale)
            c = self.constants if scale == 1.0 else \
                ChainConstants.from_spec(noise_spec(self.spec, scale), self.dt_s, self.chain)
            # the single env's noise (its SignalChain's draws), as arrays: no per-sample float objects
            self.pos_n[i], self.ang_n[i], self.in_n[i] = noise_tracks(c, self.n_samples, int(eps[j].chain_seed))
        D = np.array([e.delay_steps for e in eps], dtype=np.int64)
        self.delay_q[ids], self.delay_r[ids] = np.divmod(D, self.nsub)
        self._line.set_delay(ids, self.delay_q[ids])
        self._w_last[ids] = 0.0
        self.k[ids] = 0
        self.v_sen[ids] = self._chain(ids)[1].sensor_V(x0_m)      # the sensor filter settled at the ball
        self.cmd_state[ids] = 0.0
        self.board_V[ids] = 0.0
        self.motor_V[ids] = 0.0
        self.at_stop[ids] = False
        self.max_abs_theta[ids] = 0.0
        self._sense(ids, self._qpos[ids][:, None, :], first=True)

    def _sense(self, ids: np.ndarray, qpos: np.ndarray, first: bool = False) -> None:
        """The chain's sensor path, the calibration and the rates over the ticks of ``qpos`` (n, m, nq)
        at the ends of the periods."""
        xs, ths, alphas = self.layout.truth(qpos)
        if alphas is not None:
            self.alpha_true[ids] = alphas[:, -1]
        k0 = self.k[ids]
        st, steps = self._chain(ids)
        sense, calibrate = steps.sense, steps.calibrate
        rates = self.rates
        rs = (self.vx[ids], self.vth[ids], self.prev_x[ids], self.prev_th[ids])
        m = xs.shape[1]
        for j in range(m):
            counts, v_ai = sense(xs[:, j], ths[:, j], self.pos_n[ids, k0 + j], self.ang_n[ids, k0 + j])
            x, th = calibrate(counts, v_ai)
            rs = rates.start(x, th) if (first and j == 0) else rates.step(rs, x, th)
        self.k[ids] = k0 + m
        self.v_sen[ids] = st.v_sen
        self.vx[ids], self.vth[ids], self.prev_x[ids], self.prev_th[ids] = rs
        self.obs[ids] = np.stack([rs[2], rs[0], rs[3], rs[1]], axis=1)
        self.x_true[ids], self.th_true[ids] = xs[:, -1], ths[:, -1]
        self.at_stop[ids] |= np.any(np.abs(xs) >= self.stop_x_m, axis=1)
        self.max_abs_theta[ids] = np.maximum(self.max_abs_theta[ids], np.max(np.abs(ths), axis=1))

    def step(self, ids: np.ndarray, u_cmd_V: np.ndarray, m: int) -> None:
        """Hold the motor-volt commands ``u_cmd_V`` (one per sim of ``ids``) for ``m`` inner ticks."""
        ids = np.asarray(ids, dtype=np.int64)
        n = ids.size
        if n == 0:
            return
        st, steps = self._chain(ids)
        condition, actuate = steps.condition, steps.actuate
        b_cmd = np.asarray(u_cmd_V, dtype=float) / self.constants.amplifier_gain
        ns = self.nsub
        ctrl = np.empty((n, m * ns, 1))
        k0 = self.k[ids] - 1          # the input noise of the sample sensed last
        r = self.delay_r[ids]
        line = self._line
        w_prev = self._w_last[ids]
        hold = bool(r.any())
        sub = np.arange(ns)[None, :]
        for j in range(m):
            bo, u = actuate(condition(b_cmd))
            w = line.push(u, ids) + self.in_n[ids, k0 + j]     # q whole periods: u of q ticks ago
            if hold:                  # the first r physics steps of the period hold the last input
                ctrl[:, j * ns:(j + 1) * ns, 0] = np.where(sub < r[:, None], w_prev[:, None], w[:, None])
            else:
                ctrl[:, j * ns:(j + 1) * ns, 0] = w[:, None]
            w_prev = w
        self.cmd_state[ids] = st.cmd
        self._w_last[ids] = w_prev
        self.board_V[ids], self.motor_V[ids] = bo, u
        rec = self.batch.rollout(m * ns, control=ctrl, control_spec=self._ctrl_spec, record=("qpos",), ids=ids)["qpos"]
        self._sense(ids, rec[:, ns - 1::ns])

    def physics_ticks(self) -> int:
        return int(self.k.sum()) * self.nsub
