"""The families of perturbation of a robustness study, and the per-simulation draws.

Every simulation draws its own numbers from its own generator,
``numpy.random.default_rng(sim_seed)`` with ``sim_seed = SeedSequence(seed,
spawn_key=(family code, sim)).generate_state(1)[0]``: the draws (and the noise the run then
draws from the same generator) depend on the study seed, the family and the simulation's
index only, never on the chunk, the worker or the engine that runs it. The controller is not
in the key, so every controller meets the same rigs (a paired comparison). The family codes
are the positions in :data:`FAMILIES` and must stay stable.

The families and their assumptions (:data:`FAMILY_DOCS`):

parameters
    :class:`~ballbeam.twin.montecarlo.Perturbation`: ball mass, beam and motor inertia,
    damping, Coulomb friction (symmetric) and position-sensor gain, each Gaussian with its
    relative standard deviation, truncated at three; the controller keeps the nominal numbers.
noise
    The spec's position and input noise at 1x, 3x or 10x (one of the three, equally likely),
    white and Gaussian as in the spec. (The BB01's spec has an assumed 0.5 mm of position noise and no
    input noise: there only the position noise grows.)
delay
    A computation delay of 0-5 ms between sampling and output, uniform over whole
    milliseconds (:data:`DELAY_STEP_S`). On the thesis' rig (1 kHz) that is whole control
    periods: the output changes a whole number of periods after its sample, as from a board
    that writes once a period. On a slower loop (the BB01's 100 Hz) the delay is the part of a
    period in which the motor still gets the previous output, as ``simulate --delay`` holds it
    (:func:`~ballbeam.twin.batch_loop.split_delay`); the physics step must divide 1 ms. The
    draw does not depend on the physics step.
quantisation
    Coarser converters and encoder: DAC from 8 bits and ADC from 10 bits up to the spec's own
    (uniform; the thesis' 12 and 14, the BB01's 12 and 12), encoder the spec's counts per
    revolution / 2^k with k uniform in 0..6 (the thesis' 400000 down to 6250, the SRV02's 4096
    down to 64); calibrated for the coarser resolution.
friction
    The motor's Coulomb friction +-50 %, asymmetric: the levels for positive and negative
    motion ``c+`` and ``c-`` drawn separately, uniform in [0.5, 1.5] x nominal, applied through
    :func:`~ballbeam.twin.batch_loop.asymmetric_friction` (the one mapping, Monte Carlo's too;
    on a lever-arm rig at the servo's shaft). A spec with no Coulomb friction (the BB01's:
    Quanser's files give none) has nothing to scale: there this family is the nominal rig with
    its own noise draws, and :func:`family_note` says so; give a spec with Coulomb levels
    (e.g. a ``--spec`` overlay of ``motor_friction.coulomb_*_N_m``) to study them.
all
    Everything at once (the friction family's asymmetric levels replace the parameters'
    symmetric one).
"""

from __future__ import annotations

import numpy as np

from ballbeam.twin.batch_loop import asymmetric_friction
from ballbeam.twin.montecarlo import Perturbation

__all__ = ["draw_resolution", "draw_noise_level", "FAMILIES", "FAMILY_DOCS", "PARAMETERS", "nominal", "draw_sim", "sim_seed", "asymmetric_friction",
           "family_note", "DELAY_STEP_S"]

#: Family names; a family's code (in the seed key) is its position here: do not reorder.
FAMILIES = ("parameters", "noise", "delay", "quantisation", "friction", "all")

FAMILY_DOCS = {
    "parameters": "ball mass, beam and motor inertia, damping, friction, sensor gain: Gaussian (Perturbation), truncated at 3 sigma",
    "noise": "the spec's position and input noise at 1x, 3x or 10x",
    "delay": "computation delay 0-5 ms, whole milliseconds (whole control periods at 1 kHz)",
    "quantisation": "DAC from 8 and ADC from 10 bits up to the spec's, encoder counts/rev of the spec / 2^k, k in 0..6",
    "friction": "Coulomb friction c+ and c- drawn separately, uniform 0.5-1.5 x nominal (none on a spec without Coulomb friction)",
    "all": "every family at once",
}

#: The drawn columns, in runs.csv order, and their nominal values (factors of the nominal rig
#: or the spec's values, filled in by :func:`nominal`).
PARAMETERS = ("ball_mass_factor", "beam_inertia_factor", "motor_inertia_factor", "damping_factor",
              "sensor_gain_factor", "coulomb_pos_N_m", "coulomb_neg_N_m", "noise_factor", "delay_s",
              "dac_bits", "adc_bits", "encoder_counts_per_rev")

NOISE_LEVELS = (1.0, 3.0, 10.0)
MAX_DELAY_STEPS = 5
#: the delay family's unit (s): whole milliseconds, whatever the control period
DELAY_STEP_S = 1e-3
ENCODER_HALVINGS = 6
DAC_MIN_BITS = 8
ADC_MIN_BITS = 10


def draw_noise_level(rng, levels=NOISE_LEVELS) -> float:
    """The noise family's draw from ``rng``: one of ``levels``, equally likely. The studies and the
    Gymnasium randomisation (``noise_levels``) both draw it."""
    return float(levels[int(rng.integers(len(levels)))])


def draw_resolution(rng, dac_bits: int, adc_bits: int, counts_per_rev: int) -> tuple[int, int, int]:
    """The quantisation family's draw from ``rng``, in this order: DAC bits uniform in
    DAC_MIN_BITS..``dac_bits``, ADC bits in ADC_MIN_BITS..``adc_bits`` (a spec already coarser keeps
    its own), the encoder's counts over 2^k, k uniform in 0..ENCODER_HALVINGS. The studies and the
    Gymnasium randomisation both draw it."""
    return (int(rng.integers(min(DAC_MIN_BITS, dac_bits), dac_bits + 1)),
            int(rng.integers(min(ADC_MIN_BITS, adc_bits), adc_bits + 1)),
            int(counts_per_rev) >> int(rng.integers(ENCODER_HALVINGS + 1)))


def nominal(spec) -> dict[str, float]:
    """The nominal value of every drawn column for ``spec``."""
    mf = spec.motor_friction
    e = spec.electronics
    return {"ball_mass_factor": 1.0, "beam_inertia_factor": 1.0, "motor_inertia_factor": 1.0, "damping_factor": 1.0,
            "sensor_gain_factor": 1.0, "coulomb_pos_N_m": float(mf.coulomb_positive_N_m),
            "coulomb_neg_N_m": float(mf.coulomb_negative_N_m), "noise_factor": 1.0,
            "delay_s": 0.0, "dac_bits": int(e.board_ao_bits), "adc_bits": int(e.board_ai_bits),
            "encoder_counts_per_rev": int(spec.counts_per_rev)}



def family_note(spec, family: str) -> str | None:
    """A one-line caveat where ``family`` perturbs nothing on ``spec``'s rig, else None."""
    mf = spec.motor_friction
    if family == "friction" and mf.coulomb_positive_N_m == 0 and mf.coulomb_negative_N_m == 0:
        from pathlib import Path
        return (f"friction: {Path(str(spec.source)).name} has no Coulomb friction (0 N m both ways), so this family is the nominal "
                "rig (its own noise draws only)")
    return None


def sim_seed(seed: int, family: str, sim: int) -> int:
    """The 32-bit seed of simulation ``sim`` of ``family`` in a study seeded ``seed``."""
    ss = np.random.SeedSequence(int(seed), spawn_key=(FAMILIES.index(family), int(sim)))
    return int(ss.generate_state(1, dtype=np.uint32)[0])


def _gauss(rng, rel: float) -> float:
    return 1.0 if rel == 0 else 1.0 + rel * float(np.clip(rng.standard_normal(), -3.0, 3.0))


def draw_sim(spec, family: str, seed: int, sim: int,
             perturbation: Perturbation = Perturbation()) -> tuple[int, dict, np.random.Generator]:
    """(sim seed, drawn columns, the generator left for the run's noise) of one simulation.

    Columns the family does not draw keep their nominal values.
    """
    if family not in FAMILIES:
        raise ValueError(f"unknown family {family!r}; families: {', '.join(FAMILIES)}")
    s = sim_seed(seed, family, sim)
    rng = np.random.default_rng(s)
    p = nominal(spec)
    every = family == "all"
    if family == "parameters" or every:
        q = perturbation
        p["ball_mass_factor"] = _gauss(rng, q.ball_mass)
        p["beam_inertia_factor"] = _gauss(rng, q.beam_inertia)
        p["motor_inertia_factor"] = _gauss(rng, q.motor_inertia)
        p["damping_factor"] = _gauss(rng, q.damping)
        f = _gauss(rng, q.friction)
        p["coulomb_pos_N_m"] *= f      # both levels by one factor, as Monte Carlo's friction draw
        p["coulomb_neg_N_m"] *= f
        p["sensor_gain_factor"] = _gauss(rng, q.sensor_gain)
    if family == "noise" or every:
        p["noise_factor"] = draw_noise_level(rng)
    if family == "delay" or every:
        p["delay_s"] = int(rng.integers(MAX_DELAY_STEPS + 1)) * DELAY_STEP_S
    if family == "quantisation" or every:
        p["dac_bits"], p["adc_bits"], p["encoder_counts_per_rev"] = draw_resolution(
            rng, int(p["dac_bits"]), int(p["adc_bits"]), int(p["encoder_counts_per_rev"]))
    if family == "friction" or every:
        mf = spec.motor_friction
        p["coulomb_pos_N_m"] = float(mf.coulomb_positive_N_m) * float(rng.uniform(0.5, 1.5))
        p["coulomb_neg_N_m"] = float(mf.coulomb_negative_N_m) * float(rng.uniform(0.5, 1.5))
    return s, p, rng
