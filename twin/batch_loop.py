"""The batched closed loop: ``nsim`` twins on one ``mujoco.batch``, one control period at a time.

One period, for every simulation at once, is :func:`ballbeam.control.closed_loop.period` on the numpy
chain (:class:`~ballbeam.models.chain.BatchChain`), the scalar twin's period:

    true state -> sense -> calibrate -> controller -> condition -> actuate -> computation delay
    (:class:`DelayLine`) -> + input noise -> ``ctrl`` -> ``Batch.step(nstep=nsub)``

with ``nsub`` physics steps a control period. Monte Carlo (:mod:`ballbeam.twin.montecarlo`) and
the robustness chunks (:mod:`ballbeam.twin.robustness.chunk`) both run it;
``gym._twin.BatchTwin`` shares its delay line and its true state.

:func:`make_rig` gives the perturbed physics of the spec's layout (:mod:`ballbeam.twin.batch_rig`):
:class:`~ballbeam.twin.batch_rig.BatchRig` for the thesis' direct-drive beam,
:class:`~ballbeam.twin.lever_batch.LeverBatchRig` for the lever-arm layout (Quanser's BB01; its
measured angle is the servo's), each simulation with its :class:`~ballbeam.twin.batch_rig.RigDraws`.
A computation delay is whole periods of :class:`DelayLine` plus physics steps of the rig's hold of
its last input within a period (:func:`~ballbeam.twin.batch_rig.split_delay`). The physics step is
``LoopOptions.physics_dt_s``, by default the spec's ``sampling.physics_dt_s``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ballbeam.control.closed_loop import period

from .batch_rig import (BatchRig, BatchRigBase, LoopOptions, RigDraws, apply_draws, asymmetric_friction,
                        hinge_friction, split_delay, substeps, true_state)
from .lever_batch import LeverBatchRig

__all__ = ["LoopOptions", "RigDraws", "BatchRig", "BatchRigBase", "LeverBatchRig", "make_rig", "scalar_bank",
           "apply_draws", "split_delay", "DelayLine", "LoopRecord", "run_loop", "asymmetric_friction", "hinge_friction",
           "true_state", "substeps", "cores"]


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
        return LeverBatchRig(spec, draws, control_dt_s, opts, delay_substeps=delay_substeps)
    return BatchRig(spec, draws, control_dt_s, opts, delay_substeps=delay_substeps)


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
        The simulations' signal chain (its constants calibrate the readings; the encoder has no noise).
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
    n = int(round(opts.duration_s / control_dt_s))
    rec = int(opts.record_every)
    nrec = (n + rec - 1) // rec
    rec_x, rec_th, rec_u = (np.empty((nrec, nsim)) for _ in range(3))
    ref = np.full(nsim, opts.reference_m)
    off = np.zeros(nsim, dtype=bool)
    line = DelayLine(np.zeros(nsim, dtype=np.int64) if delay_periods is None else delay_periods)
    run_period = period(chain.steps, controller.step, chain.c.amplifier_gain).run
    position_noise, input_noise = chain.position_noise, chain.input_noise
    stop_x = rig.stop_x_m
    every = max(1, n // max(1, int(opts.progress_calls)))
    absx = np.empty(nsim)
    t0 = time.perf_counter()
    for k in range(n):
        if progress is not None and k % every == 0:
            progress(k, n)
        x, th = rig.truth()
        np.abs(x, out=absx)
        off |= absx >= stop_x
        u_motor = run_period(x, th, position_noise(), 0.0, ref, 0.0)[6]
        u_out = line.push(u_motor)
        w = u_out + input_noise()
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
