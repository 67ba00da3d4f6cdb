"""The batched closed loop: ``nsim`` twins on one ``mujoco.batch``, one control period at a time.

One tick, for every simulation at once (numpy over the batch):

    true state -> :class:`~ballbeam.models.chain.BatchChain` ``sense`` -> calibration -> controller
    -> command ``condition`` -> converter and amplifier (``actuate``) -> computation delay
    (:class:`DelayLine`) -> + input noise -> ``ctrl`` -> ``Batch.step(nstep=nsub)``

with ``nsub`` physics steps a control period. Monte Carlo (:mod:`ballbeam.twin.montecarlo`) and
the robustness chunks (:mod:`ballbeam.twin.robustness.chunk`) both run it;
``gym._twin.BatchTwin`` shares its delay line and its true state.

:func:`make_rig` gives the perturbed physics of the spec's layout: :class:`BatchRig` for the
thesis' direct-drive beam, :class:`~ballbeam.twin.lever_batch.LeverBatchRig` for the lever-arm
layout (Quanser's BB01; its measured angle is the servo's). Both take per-simulation factors of the ball mass, the beam
and motor inertia and the damping, and per-simulation Coulomb levels ``c+`` and ``c-``
(:class:`RigDraws`). The Coulomb levels go in one way (:func:`asymmetric_friction`, the split of
:class:`~ballbeam.models.friction.FrictionLaw`): the hinge's symmetric ``frictionloss`` scaled
from the compiled one, and the change of the constant part ``-(c+ - c-)/2`` from the compiled
model's (its dcmotor cogging) as an applied hinge torque; a simulation at the spec's levels is
the compiled model exactly (:func:`apply_draws`, one mapping for both layouts; on the lever arm the
"hinge" is the servo's shaft). A computation delay is whole periods of :class:`DelayLine` plus
physics steps of the rig's hold of its last input within a period (:func:`split_delay`).

The physics step is ``LoopOptions.physics_dt_s`` (default :func:`physics_step_s`: on the thesis'
rig :data:`~ballbeam.models.build.DEFAULT_PHYSICS_DT_S`, the closed-loop plants' step, through
:func:`~ballbeam.models.model.load_model` which also sets the friction's ``solref`` for it; on a
lever-arm rig its MJCF's step, as ``LeverPlant``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import mujoco
import numpy as np

__all__ = ["LoopOptions", "RigDraws", "BatchRig", "make_rig", "scalar_bank", "apply_draws", "split_delay", "DelayLine", "LoopRecord",
           "run_loop", "asymmetric_friction", "hinge_friction", "true_state", "physics_step_s", "substeps", "cores"]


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


def physics_step_s(physics_dt_s: float | None, spec=None) -> float:
    """The physics step of a run: the given one, or the default of ``spec``'s layout (the thesis'
    plants' ``models.build.DEFAULT_PHYSICS_DT_S``; a lever-arm spec's MJCF step,
    ``models.build.TIMESTEP_S``, which ``LeverPlant`` and so ``simulate --spec bb01`` take too)."""
    from ballbeam.models.build import DEFAULT_PHYSICS_DT_S, TIMESTEP_S
    if physics_dt_s is not None:
        return float(physics_dt_s)
    return float(TIMESTEP_S if getattr(spec, "layout", "direct") == "lever_arm" else DEFAULT_PHYSICS_DT_S)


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


def apply_draws(batch, model, ix, draws: RigDraws, law0) -> tuple[np.ndarray, np.ndarray]:
    """Write each simulation's :class:`RigDraws` into ``batch`` (ball mass and inertia, beam inertia,
    the motor's armature and damping and Coulomb levels on ``ix.hinge_dof``); return each one's ball
    mass (kg) and constant hinge torque (N m: the drawn change of the friction's constant part,
    :func:`asymmetric_friction`).

    ``ix`` is :class:`~ballbeam.models.model.Indices` or, for a lever-arm model,
    :class:`~ballbeam.models.lever_model.LeverIndices` (whose ``hinge_dof`` is the servo's); ``law0``
    the :class:`~ballbeam.models.friction.FrictionLaw` the model was compiled with. Call
    ``batch.set_const()`` after."""
    mass, inertia = batch.expand("body_mass"), batch.expand("body_inertia")
    f_ball = np.asarray(draws.ball_mass, dtype=float)
    mass[:, ix.ball_body] = model.body_mass[ix.ball_body] * f_ball
    inertia[:, ix.ball_body] = model.body_inertia[ix.ball_body] * f_ball[:, None]
    inertia[:, ix.beam_body] = model.body_inertia[ix.beam_body] * np.asarray(draws.beam_inertia)[:, None]
    batch.expand("dof_armature")[:, ix.hinge_dof] = model.dof_armature[ix.hinge_dof] * draws.motor_inertia
    batch.expand("dof_damping")[:, ix.hinge_dof] = model.dof_damping[ix.hinge_dof] * draws.damping
    loss, bias = hinge_friction(model.dof_frictionloss[ix.hinge_dof], law0, draws.coulomb_pos_N_m,
                                draws.coulomb_neg_N_m)
    batch.expand("dof_frictionloss")[:, ix.hinge_dof] = loss
    return mass[:, ix.ball_body].copy(), bias


def hinge_friction(frictionloss0, law0, c_pos, c_neg):
    """(hinge ``frictionloss``, applied hinge torque N m) that give Coulomb levels ``c_pos``, ``c_neg``
    (floats or arrays) on a model compiled with ``frictionloss0`` and the
    :class:`~ballbeam.models.friction.FrictionLaw` ``law0``.

    The compiled model carries the spec's law (models/build.py): the symmetric level as the hinge's
    frictionloss and, on the thesis' rig, the constant part as the dcmotor's cogging. So the drawn
    symmetric level (:func:`asymmetric_friction`) is scaled from the compiled frictionloss (the spec's
    levels give the compiled value exactly) and only the drawn change of the constant part goes on as
    an applied torque. The batched studies and the Gymnasium randomisation both use it."""
    loss, bias = asymmetric_friction(c_pos, c_neg)
    s = law0.symmetric_N_m
    if s > 0:
        loss = frictionloss0 * (loss / s)
    return loss, bias - law0.bias_N_m


def split_delay(delay_s, control_dt_s: float, physics_dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(whole control periods, further physics steps) of each computation delay ``delay_s``: a delay of
    ``D = q n + r`` physics steps (``n`` a period) is ``q`` periods of :class:`DelayLine` and ``r`` steps
    of the rig's hold of its last input (``delay_substeps``); ValueError unless ``D`` is whole."""
    d = np.asarray(delay_s, dtype=float) / physics_dt_s
    steps = np.rint(d).astype(np.int64)
    if np.any(np.abs(d - steps) > 1e-6) or np.any(steps < 0):
        raise ValueError(f"a computation delay must be a whole number of physics steps of {physics_dt_s} s")
    n = substeps(control_dt_s, physics_dt_s)
    return steps // n, steps % n


class _Rig:
    """What the batched rigs share: the batch, the control-period step and the computation delay's
    hold within a period (``delay_substeps``: the first ``r`` physics steps of a period keep the
    previous input, as the scalar plants' ``delay_steps``)."""

    def _setup(self, spec, model, ix, draws: RigDraws, control_dt_s: float, opts: LoopOptions, place,
               delay_substeps) -> None:
        """The batch of ``model`` (at its own timestep) with the draws written in, every simulation
        started at the state ``place(data)`` sets on a fresh ``MjData``."""
        import mujoco.batch as mbatch

        from ballbeam.models.friction import FrictionLaw

        self.model, self.ix = model, ix
        self.physics_dt_s = float(model.opt.timestep)
        self.nsub = substeps(control_dt_s, self.physics_dt_s)
        self.nsim = n = draws.nsim
        self.batch = batch = mbatch.Batch(model, nsim=n, nthread=max(1, int(opts.nthread)))
        self.mass_kg, bias = apply_draws(batch, model, ix, draws, FrictionLaw.from_spec(spec, opts.friction))
        batch.set_const()
        d0 = mujoco.MjData(model)
        place(d0)
        self.qpos, qvel, act = batch.bind("qpos"), batch.bind("qvel"), batch.bind("act")
        self.qpos[:] = d0.qpos
        qvel[:] = d0.qvel
        if act.size:
            act[:] = d0.act
        if np.any(bias != 0):
            batch.bind("qfrc_applied")[:, ix.hinge_dof] = bias
        self.ctrl = batch.bind("ctrl")
        sub = np.zeros(n, dtype=np.int64) if delay_substeps is None else np.asarray(delay_substeps, np.int64)
        if sub.shape != (n,) or np.any(sub < 0) or np.any(sub >= self.nsub):
            raise ValueError(f"delay_substeps: one value in 0..{self.nsub - 1} per simulation")
        self._sub = sub if sub.any() else None
        self._bounds = [int(b) for b in np.unique(sub) if b > 0]
        self._u_old = np.zeros(n)

    def step(self, motor_V: np.ndarray) -> None:
        """Hold ``motor_V`` (the plant's input, noise included) for one control period."""
        col = self.ix.actuator
        if self._sub is None:
            self.ctrl[:, col] = motor_V
            self.batch.step(nstep=self.nsub)
            return
        done = 0
        for b in self._bounds:           # steps done..b: a simulation still in its delay holds its last input
            self.ctrl[:, col] = np.where(self._sub > done, self._u_old, motor_V)
            self.batch.step(nstep=b - done)
            done = b
        self.ctrl[:, col] = motor_V
        self.batch.step(nstep=self.nsub - done)
        self._u_old[:] = motor_V


class BatchRig(_Rig):
    """``nsim`` twins of ``spec`` (the thesis' direct-drive layout) on one ``mujoco.batch.Batch``, each
    with its :class:`RigDraws`, started at rest with the ball at the beam's centre. :func:`make_rig`
    picks it or the lever-arm rig by the spec's layout."""

    def __init__(self, spec, draws: RigDraws, control_dt_s: float, opts: LoopOptions, *, delay_substeps=None):
        from ballbeam.models import model as mm

        model = mm.load_model(spec, friction=opts.friction, timestep_s=physics_step_s(opts.physics_dt_s))
        ix = mm.indices(model)
        self._setup(spec, model, ix, draws, control_dt_s, opts, lambda d: mm.place_ball(model, d, 0.0, 0.0),
                    delay_substeps)
        self.origin = mm.hinge_origin_m(model, ix)
        stop_g = ix.stop_geoms[0]
        self.stop_x_m = float(model.geom_pos[stop_g, 0] - model.geom_size[stop_g, 0]
                              - model.geom_size[ix.ball_geom, 0]) - 1e-3

    def truth(self) -> tuple[np.ndarray, np.ndarray]:
        """(ball position along the beam m, beam angle rad) of every simulation, now."""
        return true_state(self.qpos, self.ix, self.origin)


def scalar_bank(name: str, spec, nsim: int, dt_s: float, reference_m: float):
    """The :class:`~ballbeam.control.batch.ScalarBank` of ``name``: the study's controller options (the
    motor's voltage limit, dead-zone compensation on) and its step reference, for a controller with
    feedforward (the lever-arm LQR), as ``simulate`` gives it."""
    from ballbeam.control.batch import ScalarBank
    from ballbeam.control.construct import ControllerOptions
    from ballbeam.twin.scenario import Reference

    opts = ControllerOptions(voltage_limit_V=spec.motor_voltage_limit_V, deadzone_comp="on",
                             reference=Reference(amplitude=reference_m))
    return ScalarBank(name, spec, nsim, dt_s, opts)


def make_rig(spec, draws: RigDraws, control_dt_s: float, opts: LoopOptions, *, delay_substeps=None):
    """The batched rig of ``spec``'s layout: :class:`BatchRig` (``direct``) or
    :class:`~ballbeam.twin.lever_batch.LeverBatchRig` (``lever_arm``, Quanser's BB01)."""
    if getattr(spec, "layout", "direct") == "lever_arm":
        from .lever_batch import LeverBatchRig
        return LeverBatchRig(spec, draws, control_dt_s, opts, delay_substeps=delay_substeps)
    return BatchRig(spec, draws, control_dt_s, opts, delay_substeps=delay_substeps)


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
    measured angle (the thesis' beam angle; a lever-arm rig's servo angle) and the motor voltage as
    applied (before its noise), each (nrec, nsim); and which simulations reached an end stop."""

    t: np.ndarray
    x: np.ndarray
    theta: np.ndarray
    u: np.ndarray
    left_beam: np.ndarray
    wall_time_s: float


def run_loop(rig, chain, controller, control_dt_s: float, opts: LoopOptions, *,
             delay_periods=None, progress=None, controls_out: list | None = None) -> LoopRecord:
    """Run the closed loop for ``opts.duration_s``.

    Parameters
    ----------
    rig : BatchRig or LeverBatchRig
        ``truth() -> (x, measured angle)``, ``step(motor_V)``, ``nsim``, ``stop_x_m`` (:func:`make_rig`).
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
