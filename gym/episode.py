"""What the single, vector and rig environments share: an episode's draws, its reference, the reward.

One implementation for the scalar and the batched environments (plain floats or numpy arrays
go through the same arithmetic), so that a vector env and single envs with the same seeds
draw and score the same episodes.

Reward (per env step, in seconds of cost, so an episode's return is minus an integral):

    r = -env_step_s * [ c((x - x_ref) / x_scale_m) + action_weight * (a / V_max)^2 ]

with ``c(e) = e^2`` (``tracking_cost="squared"``, the default) or ``|e|`` (``"absolute"``),

with ``x`` the *sensed* ball position of the new observation (what a rig can score too),
``x_ref`` the reference at that sample, ``a`` the action's motor volts and ``V_max`` the
motor voltage limit, the action space's scale (so ``a / V_max`` is the normalised action itself). On termination (the ball at an end stop, or the beam past its limit)
the step also gets the cost of the rest of the episode at the largest tracking error the
beam allows, ``-remaining_s * c((travel + |x_ref|_max) / x_scale_m)``, so ending an episode
early never pays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .options import EnvOptions

__all__ = ["Episode", "draw_episode", "reference_at", "reward", "termination_cost"]


@dataclass(frozen=True)
class Episode:
    target_m: float          #: the step's target (fixed, drawn) or the square's amplitude
    x0_m: float
    #: randomisation factors of the nominal model (``ball_mass``, ``beam_inertia``, ``motor_inertia``,
    #: ``damping``; ``coulomb_pos`` and ``coulomb_neg`` of the spec's Coulomb levels c+ and c-), or None
    factors: dict | None
    noise_scale: float
    chain_seed: int
    delay_steps: int = 0     #: computation delay in physics steps
    sensor_gain: float = 1.0  #: the position sensor's gain, a factor of the nominal (the calibration keeps 1)
    #: (DAC bits, ADC bits, encoder counts per revolution), or None for the spec's
    resolution: tuple[int, int, int] | None = None


def _factor(rng: np.random.Generator, rel: float) -> float:
    return 1.0 + rel * float(np.clip(rng.standard_normal(), -3.0, 3.0))


def delay_steps_range(o: EnvOptions, physics_dt_s: float) -> tuple[int, int]:
    """The whole physics steps within ``randomisation.delay_s``: (fewest, most)."""
    lo, hi = o.randomisation.delay_s
    return int(math.ceil(lo / physics_dt_s - 1e-9)), int(math.floor(hi / physics_dt_s + 1e-9))


def draw_episode(rng: np.random.Generator, o: EnvOptions, physics_dt_s: float | None = None,
                 resolution: tuple[int, int, int] | None = None) -> Episode:
    """One episode's random choices, in a fixed order from the env's generator (the delay, drawn
    only where ``randomisation.delay_s`` is set, needs the twin's ``physics_dt_s``; the
    quantisation, only where ``randomisation.quantisation`` is set, the spec's ``resolution``,
    ``_chain_draws.nominal_resolution``). Each option added since draws after the earlier ones,
    so an episode of the earlier options stays the same."""
    target = float(rng.uniform(-o.reference_range_m, o.reference_range_m)) if o.reference == "random_step" \
        else float(o.reference_m)
    x0 = float(rng.uniform(-o.x0_range_m, o.x0_range_m)) if o.x0_range_m > 0 else 0.0
    r = o.randomisation
    factors = None
    if r.physical:
        factors = {"ball_mass": _factor(rng, r.ball_mass), "beam_inertia": _factor(rng, r.beam_inertia),
                   "motor_inertia": _factor(rng, r.motor_inertia), "damping": _factor(rng, r.damping)}
        f = _factor(rng, r.friction)      # the parameters family: both Coulomb levels by one factor
        factors["coulomb_pos"] = factors["coulomb_neg"] = f
    noise_scale = max(0.0, _factor(rng, r.noise)) if r.noise else 1.0
    seed = int(rng.integers(0, 2**31 - 1))
    delay = 0
    if r.delayed:
        lo, hi = delay_steps_range(o, physics_dt_s)
        if hi < lo:
            raise ValueError(f"randomisation.delay_s={r.delay_s} holds no whole physics step of {physics_dt_s} s")
        delay = int(rng.integers(lo, hi + 1))
    if r.coulomb_spread:
        # the friction family: c+ and c- apart, uniform in 1 +- spread times the spec's levels (replacing
        # the symmetric factor, as the robustness family "all" does); drawn last, so that the other
        # options' episodes stay those of before
        s = r.coulomb_spread
        factors["coulomb_pos"] = float(rng.uniform(1.0 - s, 1.0 + s))
        factors["coulomb_neg"] = float(rng.uniform(1.0 - s, 1.0 + s))
    gain = _factor(rng, r.sensor_gain) if r.sensor_gain else 1.0
    res = None
    if r.quantisation:       # the quantisation family: DAC 8 to the spec's bits, ADC 10 to, encoder / 2^(0..6)
        from ballbeam.twin.robustness.families import draw_resolution

        if resolution is None:
            raise ValueError("randomisation.quantisation needs the spec's resolution")
        res = draw_resolution(rng, *resolution)
    if r.noise_levels:       # the noise family: one of the levels, equally likely (as families.draw_sim draws it)
        from ballbeam.twin.robustness.families import draw_noise_level

        noise_scale = draw_noise_level(rng, r.noise_levels)
    return Episode(target, x0, factors, noise_scale, seed, delay, gain, res)


def reference_at(o: EnvOptions, target_m, t_s):
    """The reference (m) at time ``t_s`` for targets ``target_m`` (floats or arrays)."""
    if o.reference == "square":
        phase = np.mod(t_s, o.square_period_s) / o.square_period_s
        return target_m * np.where(phase < 0.5, 1.0, -1.0)
    return target_m * np.ones_like(t_s) if isinstance(t_s, np.ndarray) else target_m


def max_reference_m(o: EnvOptions) -> float:
    return abs(o.reference_range_m) if o.reference == "random_step" else abs(o.reference_m)


def reward(o: EnvOptions, x_m, ref_m, action_V, v_max: float):
    e = (x_m - ref_m) / o.x_scale_m
    a = action_V / v_max
    c = e * e if o.tracking_cost == "squared" else abs(e)
    return -o.env_step_s * (c + o.action_weight * a * a)


def termination_cost(o: EnvOptions, travel_m: float, remaining_s):
    w = (travel_m + max_reference_m(o)) / o.x_scale_m
    return -remaining_s * (w * w if o.tracking_cost == "squared" else w)
