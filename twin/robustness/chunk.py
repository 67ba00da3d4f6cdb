"""One chunk of a study: simulations ``start..stop`` of one controller and family on ``mujoco.batch``.

The chunk is the unit of work of every engine. Each simulation takes its draws and its noise
from its own generator (:func:`~.families.draw_sim`), every per-simulation number is an
array element of its own, and the physics of a ``mujoco.batch`` simulation is its own
``MjData``: so a simulation's result does not depend on which chunk, thread or process ran it.

The loop is :func:`ballbeam.twin.batch_loop.run_loop`, Monte Carlo's too (true state -> the
numpy signal chain :class:`~ballbeam.models.chain.BatchChain` -> calibration -> controller ->
command conditioning -> converter and amplifier -> delay line -> the motor), with the families'
per-simulation numbers: converter and encoder resolutions (the chain constants as arrays), the
computation delay, and both Coulomb levels (:func:`~ballbeam.twin.batch_loop.make_rig`: the
thesis' direct-drive beam, or the lever-arm rig of a ``layout = "lever_arm"`` spec such as
``bb01``).

Controllers: a linear design (a preset or a design JSON of the state-feedback or observer
structures) runs as one vectorised :class:`~ballbeam.control.batch.BatchController`; any
other name :func:`~ballbeam.control.construct.build_controller` knows (``pid``, ``mpc``,
``feedback-linearisation``, ``sliding-mode``, their design files, and on a lever-arm spec
``lqr``, ``lqr-ee222`` and its design files) runs as one scalar runtime controller per
simulation (:class:`~ballbeam.control.batch.ScalarBank`, built as ``ballbeam simulate``
builds it, with the step reference for a feedforward), stepped on the same batched physics
and chain.

The ``tilt_*`` metrics are of the angle the rig measures: the thesis' beam angle, and on a
lever-arm rig the servo's load angle theta (the encoder's; ``simulate --spec bb01``'s metrics
and run log's ``theta`` too), not the beam angle alpha (about r_arm / L = 1/16.75 of it).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ballbeam.control.metrics import run_metrics
from ballbeam.models.chain import BatchChain, Chain, ChainConstants
from ballbeam.models.mjcf import physics_dt_s_for
from ballbeam.twin.batch_loop import LoopOptions, RigDraws, make_rig, run_loop, scalar_bank, split_delay
from ballbeam.twin.montecarlo import Perturbation

from .families import PARAMETERS, draw_sim

__all__ = ["ChunkTask", "run_chunk", "linear_design", "METRICS"]

_LINEAR = ("state_feedback", "full_observer", "reduced_observer")

#: The metric columns of runs.csv, in order (those of :func:`~ballbeam.control.metrics.run_metrics`).
METRICS = ("settling_time_2_s", "settling_time_5_s", "settling_time_80_s", "rise_time_s", "overshoot_percent",
           "steady_state_error_m", "tilt_min_deg", "tilt_max_deg", "tilt_range_deg", "rms_voltage_V",
           "peak_voltage_V", "saturation_time_s", "left_beam", "step_count", "steps_settled_5")


@dataclass(frozen=True)
class ChunkTask:
    """What one chunk runs (picklable: it travels to Ray workers)."""

    spec: object                 #: the RigSpec
    controller: str
    family: str
    seed: int
    start: int                   #: first simulation index (within controller and family)
    stop: int                    #: one past the last
    duration_s: float
    reference_m: float = 0.2
    perturbation: Perturbation = Perturbation()
    nthread: int = 1
    record_every: int = 10
    #: the physics step (s), a divisor of the control period; None: the spec's ``sampling.physics_dt_s``
    physics_dt_s: float | None = None
    #: fault injection for the retry test: the first chunk to find no file here makes it and kills
    #: its own process (only ever set by tests through BALLBEAM_ROBUSTNESS_KILL_MARKER)
    kill_marker: str | None = None

    @property
    def nsim(self) -> int:
        return self.stop - self.start


def linear_design(spec, name: str):
    """The :class:`~ballbeam.control.presets.Design` of a preset or linear design file, or None for
    a controller that only has a scalar runtime form."""
    from ballbeam.control.construct import structures
    from ballbeam.control.presets import PRESETS, DesignError, design, load_design_spec
    from ballbeam.models.files import read_json

    if name in structures():
        return None
    if name in PRESETS:
        return design(spec, PRESETS[name], name=name)
    try:
        data = read_json(name, "design")
    except (OSError, ValueError) as exc:
        if Path(name).exists() or Path(name).is_symlink():   # a file that is there but cannot be read: say why
            raise DesignError(str(exc)) from None
        data = None
    if isinstance(data, dict) and data.get("structure") in _LINEAR:
        return design(spec, load_design_spec(name), name=Path(name).stem)
    return None


class _Normals:
    """``standard_normal(n)`` for :class:`BatchChain`: one draw per simulation, each from its own
    generator (drawn in blocks), scaled by the simulation's noise factor."""

    def __init__(self, rngs, scale, block: int = 1024):
        self.rngs, self.scale, self.block = rngs, np.asarray(scale, dtype=float), block
        self.buf = np.empty((block, len(rngs)))
        self.j = block

    def standard_normal(self, n: int) -> np.ndarray:
        if self.j == self.block:
            for i, r in enumerate(self.rngs):
                self.buf[:, i] = r.standard_normal(self.block)
            self.j = 0
        out = self.buf[self.j] * self.scale
        self.j += 1
        return out


def _kill_once(marker: str | None) -> None:
    if not marker:
        return
    try:
        fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        return
    os.close(fd)
    os._exit(17)     # the worker dies mid-task, as a crashed or pre-empted node would


def _column(draws, key):
    return np.array([d[key] for d in draws], dtype=float)


def run_chunk(task: ChunkTask, progress=None, controls_out: list | None = None) -> list[dict]:
    """The rows (``controller``, ``family``, ``sim``, ``seed``, drawn columns, metrics,
    ``wall_time_s``) of the chunk's simulations, in order.

    ``controls_out``, a list, receives the motor voltage of every simulation each control
    period (an ``(nsim,)`` array a period; the benchmark replays them open loop)."""
    _kill_once(task.kill_marker)
    from ballbeam.control.batch import BatchController
    from ballbeam.control.deadzone import DeadZoneCompensator

    spec = task.spec
    t0 = time.perf_counter()
    dt = 1.0 / spec.sampling.control_rate_Hz
    nsim = task.nsim
    seeds, draws, rngs = [], [], []
    for i in range(task.start, task.stop):
        s, p, rng = draw_sim(spec, task.family, task.seed, i, task.perturbation)
        seeds.append(s)
        draws.append(p)
        rngs.append(rng)
    col = {k: _column(draws, k) for k in PARAMETERS}
    opts = LoopOptions(duration_s=task.duration_s, reference_m=task.reference_m, physics_dt_s=task.physics_dt_s,
                       record_every=task.record_every, nthread=task.nthread, progress_calls=20)
    periods, held = split_delay(col["delay_s"], dt, physics_dt_s_for(spec, task.physics_dt_s))
    rig = make_rig(spec, RigDraws(ball_mass=col["ball_mass_factor"], beam_inertia=col["beam_inertia_factor"],
                                  motor_inertia=col["motor_inertia_factor"], damping=col["damping_factor"],
                                  coulomb_pos_N_m=col["coulomb_pos_N_m"], coulomb_neg_N_m=col["coulomb_neg_N_m"]),
                   dt, opts, delay_substeps=held)

    base = ChainConstants.from_spec(spec, dt, Chain(noise=True))
    dac_bits, adc_bits = col["dac_bits"].astype(np.int64), col["adc_bits"].astype(np.int64)
    cpr = col["encoder_counts_per_rev"]
    chain = base.with_resolution(spec, dac_bits, adc_bits, cpr)
    bc = BatchChain(chain, nsim, _Normals(rngs, col["noise_factor"]), sensor_gain_factor=col["sensor_gain_factor"])

    lin = linear_design(spec, task.controller)
    if lin is not None:
        ctl = BatchController(lin, nsim, dt, spec.motor_voltage_limit_V,
                              deadzone=DeadZoneCompensator(polarity=spec.motor_friction.polarity))
    else:
        ctl = scalar_bank(task.controller, spec, nsim, dt, task.reference_m)
    run = run_loop(rig, bc, ctl, dt, opts, delay_periods=periods, progress=progress, controls_out=controls_out)

    t = run.t
    refs = np.full(t.size, task.reference_m)
    wall = (time.perf_counter() - t0) / nsim
    rows = []
    for j in range(nsim):
        m = run_metrics(t, refs, run.x[:, j], run.theta[:, j], run.u[:, j], voltage_limit_V=spec.motor_voltage_limit_V,
                        travel_m=spec.limits.ball_travel_m, left_beam=bool(run.left_beam[j]))
        row = {"controller": task.controller, "family": task.family, "sim": task.start + j, "seed": seeds[j]}
        row.update(draws[j])
        row.update({k: m[k] for k in METRICS})
        row["wall_time_s"] = wall
        rows.append(row)
    return rows
