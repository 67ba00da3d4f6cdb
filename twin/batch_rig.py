"""The batched rigs: ``nsim`` twins of a spec on one ``mujoco.batch.Batch``, each with its own draws.

What the batched closed loop (:mod:`ballbeam.twin.batch_loop`) steps, apart from the loop itself:

- :class:`RigDraws`, each simulation's rig: factors of the ball mass, the beam and motor inertia and
  the damping, and its Coulomb levels ``c+`` and ``c-``. The Coulomb levels go in one way
  (:func:`asymmetric_friction`, the split of :class:`~ballbeam.models.friction.FrictionLaw`): the
  hinge's symmetric ``frictionloss`` scaled from the compiled one, and the change of the constant
  part ``-(c+ - c-)/2`` from the compiled model's (its dcmotor cogging) as an applied hinge torque
  (:func:`hinge_friction`); a simulation at the spec's levels is the compiled model exactly
  (:func:`apply_draws`, one mapping for both layouts; on the lever arm the "hinge" is the servo's shaft);
- :class:`BatchRigBase`, what both layouts' rigs share: the batch, the control-period step and a
  computation delay's hold of the last input for some physics steps of a period (:func:`split_delay`:
  a delay is whole periods of the loop's delay line plus such steps);
- :class:`BatchRig`, the thesis' direct-drive beam (:class:`~ballbeam.twin.lever_batch.LeverBatchRig`
  is the lever-arm layout's, Quanser's BB01).

The physics step is ``LoopOptions.physics_dt_s``, by default the spec's ``sampling.physics_dt_s``
(the one default: the MJCF's, the scalar plants', the gym's), through
:func:`~ballbeam.models.model.load_model`, which also sets the friction's ``solref`` for it.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

__all__ = ["LoopOptions", "RigDraws", "BatchRigBase", "BatchRig", "apply_draws", "split_delay", "asymmetric_friction",
           "hinge_friction", "true_state", "substeps"]


@dataclass(frozen=True)
class LoopOptions:
    """How the batched closed loop runs (the rig and the controller come apart)."""

    duration_s: float = 20.0
    reference_m: float = 0.2
    #: physics step (s), a divisor of the control period; None: the spec's ``sampling.physics_dt_s``
    physics_dt_s: float | None = None
    record_every: int = 10          #: record the true state every this many control periods
    nthread: int = 1                #: threads of the batch
    friction: bool = True           #: the motor's Coulomb friction (Table 6.2) and the ball's rolling resistance
    progress_calls: int = 100       #: about how many times ``progress(done, total)`` is called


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


def true_state(qpos: np.ndarray, ix, origin) -> tuple[np.ndarray, np.ndarray]:
    """(ball position along the beam m, beam angle rad) from ``qpos`` of shape (..., nq): the
    plant's ``models.model.ball_x_m`` over numpy arrays."""
    from ballbeam.models.model import ball_x_m

    th = qpos[..., ix.hinge_qpos]
    bq = ix.ball_qpos
    return ball_x_m(th, qpos[..., bq], qpos[..., bq + 2], origin, np), th


class BatchRigBase:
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


class BatchRig(BatchRigBase):
    """``nsim`` twins of ``spec`` (the thesis' direct-drive layout) on one ``mujoco.batch.Batch``, each
    with its :class:`RigDraws`, started at rest with the ball at the beam's centre.
    :func:`~ballbeam.twin.batch_loop.make_rig`
    picks it or the lever-arm rig by the spec's layout."""

    def __init__(self, spec, draws: RigDraws, control_dt_s: float, opts: LoopOptions, *, delay_substeps=None):
        from ballbeam.models import model as mm

        model = mm.load_model(spec, friction=opts.friction, physics_dt_s=opts.physics_dt_s)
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
