"""Monte-Carlo robustness: many twins with perturbed parameters under one controller design.

The simulations run in one ``mujoco.batch.Batch`` (MuJoCo 4) on a thread pool; the
controller is a :class:`~ballbeam.control.batch.BatchController` and the signal chain is
the numpy evaluator of the rig's signal chain (:class:`~ballbeam.models.chain.BatchChain`:
the constants of the scalar :class:`~ballbeam.models.chain.SignalChain`, noise per
simulation). Each simulation draws its own ball mass, beam inertia, motor inertia, damping, Coulomb friction and position-sensor gain (Gaussian, relative standard deviations
of :class:`Perturbation`, truncated at three of them); the controller and the sensor
calibration keep the nominal values, as on a rig whose numbers are not known exactly.

The loop is :func:`ballbeam.twin.batch_loop.run_loop` (the one batched closed loop) on the rig of
the spec's layout (:func:`~ballbeam.twin.batch_loop.make_rig`: the thesis' beam, or the lever-arm
BB01 whose motor terms are the servo's), at the spec's physics step (``sampling.physics_dt_s``) unless
``physics_dt_s`` says otherwise. A controller that is no linear design (the lever-arm LQR) runs
as one scalar runtime controller per simulation (:func:`~ballbeam.twin.batch_loop.scalar_bank`). Metrics are computed per
simulation on the true ball position sampled every ``record_every`` control periods.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ballbeam.control.batch import BatchController
from ballbeam.control.deadzone import DeadZoneCompensator
from ballbeam.control.presets import Design
from ballbeam.models.chain import BatchChain, Chain, ChainConstants
from ballbeam.models.spec import RigSpec
from ballbeam.twin.batch_loop import LoopOptions, RigDraws, cores, make_rig, run_loop, scalar_bank

from ballbeam.control.metrics import run_metrics

__all__ = ["Perturbation", "MonteCarloResult", "monte_carlo"]


@dataclass(frozen=True)
class Perturbation:
    """Relative standard deviations of the perturbed parameters (0 keeps one nominal)."""

    ball_mass: float = 0.05
    beam_inertia: float = 0.10
    motor_inertia: float = 0.10
    damping: float = 0.20
    friction: float = 0.20
    sensor_gain: float = 0.02


@dataclass
class MonteCarloResult:
    """Per-simulation parameters and metrics, and their summary."""

    parameters: dict[str, np.ndarray]
    metrics: dict[str, np.ndarray]
    wall_time_s: float
    nsim: int
    duration_s: float
    physics_dt_s: float | None = None
    #: with ``keep_traces``: ``t`` (n,) and the true ``x``, ``theta`` and motor ``u`` (n, nsim)
    traces: dict[str, np.ndarray] | None = None

    @property
    def settled(self) -> np.ndarray:
        """Simulations that settle to 5 % and stay on the beam."""
        ts = self.metrics["settling_time_5_s"]
        return np.isfinite(ts) & ~self.metrics["left_beam"].astype(bool)

    def summary(self) -> dict:
        out = {"nsim": self.nsim, "duration_s": self.duration_s, "physics_dt_s": self.physics_dt_s,
               "wall_time_s": self.wall_time_s,
               "fraction_settled": float(np.mean(self.settled)),
               "fraction_left_beam": float(np.mean(self.metrics["left_beam"]))}
        for k, v in self.metrics.items():
            if k == "left_beam":
                continue
            v = v[np.isfinite(v)]
            if v.size:
                out[k] = {"median": float(np.median(v)), "p5": float(np.percentile(v, 5)),
                          "p95": float(np.percentile(v, 95)), "max": float(v.max())}
        return out


def _draw(rng: np.random.Generator, n: int, rel: float) -> np.ndarray:
    if rel == 0:
        return np.ones(n)
    return 1.0 + rel * np.clip(rng.standard_normal(n), -3.0, 3.0)


def monte_carlo(spec: RigSpec, design: Design | str, *, nsim: int = 100, duration_s: float = 20.0,
                reference_m: float = 0.2, perturbation: Perturbation = Perturbation(), seed: int = 0,
                nthread: int = 0, deadzone_comp: bool = True, noise: bool = True, friction: bool = True,
                record_every: int = 10, dt_s: float | None = None, physics_dt_s: float | None = None,
                keep_traces: bool = False, progress=None) -> MonteCarloResult:
    """Run ``nsim`` perturbed twins of ``spec`` under ``design`` for ``duration_s``.

    Parameters
    ----------
    spec : RigSpec
        The nominal rig.
    design : Design or str
        The controller design (one vectorised controller for all simulations), or the name of a
        controller ``build_controller`` knows (one scalar controller per simulation; the lever-arm
        LQR ``lqr``, ``lqr-ee222`` or its design file; ``deadzone_comp`` does not apply).
    nthread : int
        Threads of the batch (0: as many as cores).
    physics_dt_s : float, optional
        The physics step, a divisor of the control period (default: the plants',
        the spec's ``sampling.physics_dt_s``).
    keep_traces : bool
        Keep the recorded samples (``MonteCarloResult.traces``).
    progress : callable, optional
        Called as ``progress(done, total)`` with control steps done, about every 1 % of the run.

    Returns
    -------
    MonteCarloResult
    """
    from ballbeam.models.friction import FrictionLaw

    dt = dt_s if dt_s is not None else 1.0 / spec.sampling.control_rate_Hz
    rng = np.random.default_rng(seed)
    p = perturbation
    f_ball, f_beam, f_motor = _draw(rng, nsim, p.ball_mass), _draw(rng, nsim, p.beam_inertia), _draw(rng, nsim, p.motor_inertia)
    f_damp, f_fric, f_gain = _draw(rng, nsim, p.damping), _draw(rng, nsim, p.friction), _draw(rng, nsim, p.sensor_gain)
    law = FrictionLaw.from_spec(spec, friction)
    # one friction draw scales both Coulomb levels (models/friction.py's asymmetric law)
    draws = RigDraws(ball_mass=f_ball, beam_inertia=f_beam, motor_inertia=f_motor, damping=f_damp,
                     coulomb_pos_N_m=law.coulomb_positive_N_m * f_fric, coulomb_neg_N_m=law.coulomb_negative_N_m * f_fric)
    opts = LoopOptions(duration_s=duration_s, reference_m=reference_m, physics_dt_s=physics_dt_s,
                       record_every=record_every, nthread=nthread or cores(), friction=friction)
    rig = make_rig(spec, draws, dt, opts)
    model, ix = rig.model, rig.ix
    chain = ChainConstants.from_spec(spec, dt, Chain(noise=noise))
    bc = BatchChain(chain, nsim, rng, sensor_gain_factor=f_gain)
    if isinstance(design, str):
        ctrl_obj = scalar_bank(design, spec, nsim, dt, reference_m)
    else:
        ctrl_obj = BatchController(design, nsim, dt, spec.motor_voltage_limit_V,
                                   deadzone=DeadZoneCompensator(polarity=spec.motor_friction.polarity) if deadzone_comp else None)
    run = run_loop(rig, bc, ctrl_obj, dt, opts, progress=progress)

    t = run.t
    refs = np.full(t.size, reference_m)
    per = [run_metrics(t, refs, run.x[:, i], run.theta[:, i], run.u[:, i], voltage_limit_V=spec.motor_voltage_limit_V,
                       travel_m=spec.limits.ball_travel_m, left_beam=bool(run.left_beam[i])) for i in range(nsim)]
    metrics = {k: np.array([np.nan if m[k] is None else float(m[k]) for m in per]) for k in per[0]}
    params = {"ball_mass_kg": rig.mass_kg, "beam_inertia_factor": f_beam,
              "motor_inertia_kg_m2": model.dof_armature[ix.hinge_dof] * f_motor,
              "damping_N_m_s_per_rad": model.dof_damping[ix.hinge_dof] * f_damp,
              "coulomb_N_m": model.dof_frictionloss[ix.hinge_dof] * f_fric,
              "coulomb_positive_N_m": draws.coulomb_pos_N_m, "coulomb_negative_N_m": draws.coulomb_neg_N_m,
              "sensor_gain_factor": f_gain}
    traces = {"t": t, "x": run.x, "theta": run.theta, "u": run.u} if keep_traces else None
    return MonteCarloResult(parameters=params, metrics=metrics, wall_time_s=run.wall_time_s, nsim=nsim,
                            duration_s=duration_s, physics_dt_s=rig.physics_dt_s, traces=traces)
