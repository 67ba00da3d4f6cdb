"""The batched closed loop: ``nsim`` twins on one ``mujoco.batch``, one control period at a time.

One tick, for every simulation at once (numpy over the batch):

    true state -> :class:`~ballbeam.models.chain.BatchChain` ``sense`` -> calibration -> controller
    -> command ``condition`` -> converter and amplifier (``actuate``) -> computation delay
    (:class:`DelayLine`) -> + input noise -> ``ctrl`` -> ``Batch.step(nstep=nsub)``

with ``nsub`` physics steps a control period. Monte Carlo (:mod:`ballbeam.twin.montecarlo`) and
the robustness chunks (:mod:`ballbeam.twin.robustness.chunk`) both run it;
``gym._twin.BatchTwin`` shares its delay line and its true state.

:class:`BatchRig` is the perturbed physics: per-simulation factors of the ball mass, the beam
and motor inertia and the damping, and per-simulation Coulomb levels ``c+`` and ``c-``
(:class:`RigDraws`). The Coulomb levels go in one way (:func:`asymmetric_friction`, the split of
:class:`~ballbeam.models.friction.FrictionLaw`): the hinge's symmetric ``frictionloss`` scaled
from the compiled one, and the change of the constant part ``-(c+ - c-)/2`` from the compiled
model's (its dcmotor cogging) as an applied hinge torque; a simulation at the spec's levels is
the compiled model exactly.

The physics step is ``LoopOptions.physics_dt_s`` (default
:data:`~ballbeam.models.build.DEFAULT_PHYSICS_DT_S`, the closed-loop plants' step), through
:func:`~ballbeam.models.model.load_model` which also sets the friction's ``solref`` for it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import mujoco
import numpy as np

__all__ = ["LoopOptions", "RigDraws", "BatchRig", "DelayLine", "LoopRecord", "run_loop", "asymmetric_friction", "true_state",
           "physics_step_s", "substeps", "cores"]


@dataclass(frozen=True)
class LoopOptions:
    """How the batched closed loop runs (the rig and the controller come apart)."""

    duration_s: float = 20.0
    reference_m: float = 0.2
    #: physics step (s), a divisor of the control period; None: models.build.DEFAULT_PHYSICS_DT_S
    physics_dt_s: float | None = None
    record_every: int = 10          #: record the true state every this many control periods
    nthread: int = 1                #: threads of the batch
    friction: bool = True           #: the motor's Coulomb friction (Table 6.2) and the ball's rolling resistance
    progress_calls: int = 100       #: about how many times ``progress(done, total)`` is called


def physics_step_s(physics_dt_s: float | None) -> float:
    """The physics step of a run: the given one, or the plants' default."""
    from ballbeam.models.build import DEFAULT_PHYSICS_DT_S
    return float(DEFAULT_PHYSICS_DT_S if physics_dt_s is None else physics_dt_s)


def substeps(control_dt_s: float, physics_dt_s: float) -> int:
    """Physics steps per control period; ValueError unless the step divides the period."""
    nsub = int(round(control_dt_s / physics_dt_s))
    if nsub < 1 or abs(nsub * physics_dt_s - control_dt_s) > 1e-9 * control_dt_s:
        raise ValueError(f"control period {control_dt_s} s is not a whole number of physics steps of {physics_dt_s} s")
    return nsub


def asymmetric_friction(c_pos, c_neg):
    """(joint ``frictionloss``, constant joint torque) for Coulomb levels ``c+`` (resisting positive
    motion) and ``c-`` (negative motion), N m at the hinge.

    The friction torque ``-c+`` for positive and ``+c-`` for negative velocity is
    ``-(c+ + c-)/2 sign(v) - (c+ - c-)/2``: MuJoCo's symmetric ``frictionloss`` of the mean plus
    a constant torque of minus half the difference (at rest too), the split of
    :class:`ballbeam.models.friction.FrictionLaw` (``symmetric_N_m``, ``bias_N_m``), which the
    compiled model carries as the hinge's ``frictionloss`` and the dcmotor's cogging.
    """
    c_pos = np.asarray(c_pos, dtype=float)
    c_neg = np.asarray(c_neg, dtype=float)
    return 0.5 * (c_pos + c_neg), -0.5 * (c_pos - c_neg)


@dataclass(frozen=True)
class RigDraws:
    """Each simulation's rig: factors of the nominal model, and its Coulomb levels (N m, model sign)."""

    ball_mass: np.ndarray
    beam_inertia: np.ndarray
    motor_inertia: np.ndarray
    damping: np.ndarray
    coulomb_pos_N_m: np.ndarray
    coulomb_neg_N_m: np.ndarray

    @property
    def nsim(self) -> int:
        return int(np.size(self.ball_mass))


class BatchRig:
    """``nsim`` twins of ``spec`` on one ``mujoco.batch.Batch``, each with its :class:`RigDraws`,
    started at rest with the ball at the beam's centre."""

    def __init__(self, spec, draws: RigDraws, control_dt_s: float, opts: LoopOptions):
        import mujoco.batch as mbatch

        from ballbeam.models import model as mm
        from ballbeam.models.friction import FrictionLaw

        self.physics_dt_s = physics_step_s(opts.physics_dt_s)
        self.nsub = substeps(control_dt_s, self.physics_dt_s)
        self.model = model = mm.load_model(spec, friction=opts.friction, timestep_s=self.physics_dt_s)
        self.ix = ix = mm.indices(model)
        self.nsim = n = draws.nsim
        self.batch = batch = mbatch.Batch(model, nsim=n, nthread=max(1, int(opts.nthread)))
        mass, inertia = batch.expand("body_mass"), batch.expand("body_inertia")
        f_ball = np.asarray(draws.ball_mass, dtype=float)
        mass[:, ix.ball_body] = model.body_mass[ix.ball_body] * f_ball
        inertia[:, ix.ball_body] = model.body_inertia[ix.ball_body] * f_ball[:, None]
        inertia[:, ix.beam_body] = model.body_inertia[ix.beam_body] * np.asarray(draws.beam_inertia)[:, None]
        batch.expand("dof_armature")[:, ix.hinge_dof] = model.dof_armature[ix.hinge_dof] * draws.motor_inertia
        batch.expand("dof_damping")[:, ix.hinge_dof] = model.dof_damping[ix.hinge_dof] * draws.damping
        loss, bias = asymmetric_friction(draws.coulomb_pos_N_m, draws.coulomb_neg_N_m)
        # the compiled model carries the spec's law (models/build.py): the symmetric level as the hinge's
        # frictionloss (scaled, so that the compiled value stays the reference) and the constant part as
        # the dcmotor's cogging; only the drawn change of the constant part goes on as an applied torque
        law0 = FrictionLaw.from_spec(spec, opts.friction)
        if law0.symmetric_N_m > 0:
            batch.expand("dof_frictionloss")[:, ix.hinge_dof] = \
                model.dof_frictionloss[ix.hinge_dof] * (loss / law0.symmetric_N_m)
        else:
            batch.expand("dof_frictionloss")[:, ix.hinge_dof] = loss
        bias = bias - law0.bias_N_m
        self.mass_kg = mass[:, ix.ball_body].copy()
        batch.set_const()

        d0 = mujoco.MjData(model)
        mm.place_ball(model, d0, 0.0, 0.0)
        self.qpos, qvel, act = batch.bind("qpos"), batch.bind("qvel"), batch.bind("act")
        self.qpos[:] = d0.qpos
        qvel[:] = d0.qvel
        if act.size:
            act[:] = d0.act
        if np.any(bias != 0):
            batch.bind("qfrc_applied")[:, ix.hinge_dof] = bias
        self.ctrl = batch.bind("ctrl")
        self.origin = mm.hinge_origin_m(model, ix)
        stop_g = ix.stop_geoms[0]
        self.stop_x_m = float(model.geom_pos[stop_g, 0] - model.geom_size[stop_g, 0]
                              - model.geom_size[ix.ball_geom, 0]) - 1e-3

    def truth(self) -> tuple[np.ndarray, np.ndarray]:
        """(ball position along the beam m, beam angle rad) of every simulation, now."""
        return true_state(self.qpos, self.ix, self.origin)

    def step(self, motor_V: np.ndarray) -> None:
        """Hold ``motor_V`` (the plant's input, noise included) for one control period."""
        self.ctrl[:, self.ix.actuator] = motor_V
        self.batch.step(nstep=self.nsub)


def true_state(qpos: np.ndarray, ix, origin) -> tuple[np.ndarray, np.ndarray]:
    """(ball position along the beam m, beam angle rad) from ``qpos`` of shape (..., nq): the
    plant's ``models.model.ball_x_m`` over numpy arrays."""
    from ballbeam.models.model import ball_x_m

    th = qpos[..., ix.hinge_qpos]
    bq = ix.ball_qpos
    return ball_x_m(th, qpos[..., bq], qpos[..., bq + 2], origin, np), th


class DelayLine:
    """A computation delay of whole control periods per simulation: ``push(u)`` returns, for each
    simulation ``i``, the ``u`` pushed ``delay[i]`` periods ago (0 V before the first).

    ``ids`` picks the simulations of a push (all by default), each with a clock of its own, so
    that simulations may restart apart (``reset(ids)``)."""

    def __init__(self, delay_periods):
        d = np.asarray(delay_periods, dtype=np.int64)
        self.delay = d
        self.depth = int(d.max(initial=0)) + 1
        self.buf = np.zeros((self.depth, d.size))
        self.k = np.zeros(d.size, dtype=np.int64)
        self.cols = np.arange(d.size)
        self.active = bool(d.any())

    def set_delay(self, ids, delay_periods) -> None:
        """New delays for ``ids``, their lines emptied (the others keep theirs)."""
        ids = np.asarray(ids, dtype=np.int64)
        d = self.delay.copy()
        d[ids] = delay_periods
        depth = int(d.max(initial=0)) + 1
        if depth > self.depth:      # a longer line: each column's history kept in its own order
            grown = np.zeros((depth, d.size))
            for j in range(self.depth):
                grown[(self.k - 1 - j) % depth, self.cols] = self.buf[(self.k - 1 - j) % self.depth, self.cols]
            self.buf, self.depth = grown, depth
        self.delay = d
        self.buf[:, ids] = 0.0
        self.active = bool(d.any())

    def push(self, u: np.ndarray, ids=None) -> np.ndarray:
        if not self.active:
            return u
        if ids is None:
            k, cols, d = self.k, self.cols, self.delay
        else:
            k, cols, d = self.k[ids], self.cols[ids], self.delay[ids]
        self.buf[k % self.depth, cols] = u
        out = self.buf[(k - d) % self.depth, cols]
        if ids is None:
            self.k += 1
        else:
            self.k[ids] = k + 1
        return out


@dataclass
class LoopRecord:
    """What a run recorded every ``record_every`` periods: times (nrec,), true ball position,
    beam angle and the motor voltage as applied (before its noise), each (nrec, nsim); and
    which simulations reached an end stop."""

    t: np.ndarray
    x: np.ndarray
    theta: np.ndarray
    u: np.ndarray
    left_beam: np.ndarray
    wall_time_s: float


def run_loop(rig: BatchRig, chain, controller, control_dt_s: float, opts: LoopOptions, *,
             delay_periods=None, progress=None, controls_out: list | None = None) -> LoopRecord:
    """Run the closed loop for ``opts.duration_s``.

    Parameters
    ----------
    rig : BatchRig
    chain : BatchChain
        The simulations' signal chain (its constants calibrate the readings).
    controller
        ``step(x_m, theta_rad, reference_m) -> motor volts``, on (nsim,) arrays
        (:class:`~ballbeam.control.batch.BatchController`, or one scalar controller per simulation).
    delay_periods : (nsim,) ints, optional
        Computation delay of each simulation in whole control periods.
    progress : callable, optional
        ``progress(done, total)`` in control periods, about ``opts.progress_calls`` times and at the end.
    controls_out : list, optional
        Receives the plant's input (noise included) of every simulation each period.
    """
    nsim = rig.nsim
    consts = chain.c
    n = int(round(opts.duration_s / control_dt_s))
    rec = int(opts.record_every)
    nrec = (n + rec - 1) // rec
    rec_x, rec_th, rec_u = (np.empty((nrec, nsim)) for _ in range(3))
    ref = np.full(nsim, opts.reference_m)
    off = np.zeros(nsim, dtype=bool)
    line = DelayLine(np.zeros(nsim, dtype=np.int64) if delay_periods is None else delay_periods)
    amp = consts.amplifier_gain
    stop_x = rig.stop_x_m
    every = max(1, n // max(1, int(opts.progress_calls)))
    absx = np.empty(nsim)
    cmd = np.empty(nsim)
    t0 = time.perf_counter()
    for k in range(n):
        if progress is not None and k % every == 0:
            progress(k, n)
        x, th = rig.truth()
        np.abs(x, out=absx)
        off |= absx >= stop_x
        counts, v_ai = chain.sense(x, th)
        x_meas, th_meas = consts.calibrate(counts, v_ai)
        u = controller.step(x_meas, th_meas, ref)
        np.divide(u, amp, out=cmd)
        _, u_motor = chain.actuate(chain.condition(cmd))
        u_out = line.push(u_motor)
        w = u_out + chain.input_noise()
        if controls_out is not None:
            controls_out.append(w.copy())
        if k % rec == 0:
            r = k // rec
            rec_x[r], rec_th[r], rec_u[r] = x, th, u_out
        rig.step(w)
    if progress is not None:
        progress(n, n)
    wall = time.perf_counter() - t0
    return LoopRecord(t=np.arange(nrec) * control_dt_s * rec, x=rec_x, theta=rec_th, u=rec_u, left_beam=off,
                      wall_time_s=wall)


def cores() -> int:
    """The cores this process may run on."""
    import os
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on every platform
        return max(1, os.cpu_count() or 1)
