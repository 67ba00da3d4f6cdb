"""The environments' options: one frozen dataclass each for the task and its randomisation.

Nothing here imports the twin or Gymnasium; the env classes read these and the adapter
(:mod:`ballbeam.gym._backend`) turns them into plants and chains.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Literal

__all__ = ["Randomisation", "EnvOptions", "options_from_kwargs", "REFERENCE_KINDS"]

REFERENCE_KINDS = ("fixed", "random_step", "square")

#: The longest computation delay the randomisation draws (s): 50 periods at 1 kHz, ten times the
#: robustness issue's 5 ms, far past where a 1 kHz design still balances.
MAX_DELAY_S = 0.05
#: the longest episode: an hour, as every run of the project (tools/_validate.MAX_DURATION_S)
MAX_DURATION_S = 3600.0


def check_batch_memory(num_envs: int, samples: int) -> None:
    """ValueError (one line, with the estimate) where ``num_envs`` twins of ``samples`` inner ticks
    each need more than the memory budget (:data:`ballbeam.models.budget.MAX_BYTES`): each env holds
    its noise tracks (:data:`~ballbeam.models.budget.GYM_BYTES_PER_ENV_SAMPLE` a tick) and its
    MjData and state (:data:`~ballbeam.models.budget.GYM_BYTES_PER_ENV`)."""
    from ballbeam.models import budget as bu

    n, s = int(num_envs), int(samples)
    per_env = bu.GYM_BYTES_PER_ENV + s * bu.GYM_BYTES_PER_ENV_SAMPLE
    need = n * per_env
    if need > bu.MAX_BYTES:
        raise ValueError(f"num_envs={n} of {s} inner ticks need ~{need / 1e9:.1f} GB (at most {bu.MAX_BYTES / 1e9:.1f} GB): "
                         f"at most {int(bu.MAX_BYTES // per_env)} envs of this duration_s")


@dataclass(frozen=True)
class Randomisation:
    """Domain randomisation drawn at every reset (relative standard deviations; 0 keeps one nominal).

    The physical factors are those of the Monte-Carlo runs (:class:`ballbeam.twin.montecarlo.Perturbation`):
    Gaussian ``1 + rel N(0, 1)``, truncated at three standard deviations. ``noise`` scales the
    spec's three noise levels (position, angle, input) together. The controller's side (the
    calibration, a policy's gains) keeps the nominal values, as on a rig whose numbers are not
    known exactly.

    ``friction`` is the parameters family's: one Gaussian factor of both Coulomb levels ``c+`` and
    ``c-``. ``coulomb_spread = s`` is the robustness issue's ``friction`` family
    (``twin/robustness/families.py``, ``s = 0.5`` there): ``c+`` and ``c-`` drawn apart, each uniform
    in ``[1 - s, 1 + s]`` times the spec's level, replacing ``friction``'s factor (as the family
    ``all`` does). Either way the levels go into the model through the studies' one mapping,
    ``twin.batch_loop.asymmetric_friction`` (the hinge's symmetric ``frictionloss`` of the mean and a
    constant hinge torque of minus half the difference, relative to the compiled model;
    :class:`ballbeam.gym._layout.ModelDraws`). A rig whose spec has no Coulomb friction (bb01) keeps none.

    ``sensor_gain`` is the parameters family's position-sensor gain (Gaussian, as the factors
    above): the sensor reads ``f`` times the nominal span, calibrated with the nominal.
    ``quantisation`` is the robustness issue's family of that name: each episode a DAC of 8 to
    the spec's bits, an ADC of 10 to the spec's, an encoder of the spec's counts per revolution
    over ``2^k``, ``k`` in 0..6 (each uniform), the calibration following the coarser resolution.
    ``noise_levels`` is the ``noise`` family: each episode one of these scales of the spec's noise
    levels, equally likely (``twin.robustness.families.NOISE_LEVELS``, (1, 3, 10), for the family's
    draw), in place of ``noise``'s continuous scale (give one or the other).

    ``delay_s = (lo, hi)`` is the computation delay between a sample and the output computed
    from it (the robustness issue's ``delay`` family: 0 to 5 ms): each episode draws it
    uniformly among the whole physics steps in ``[lo, hi]`` (the twin's step, 1 ms by default,
    so 0, 1, ..., 5 ms for ``(0, 0.005)``); ``(0, 0)`` draws nothing. The controller side does
    not know it, as on a rig whose loop runs late.
    """

    ball_mass: float = 0.0
    beam_inertia: float = 0.0
    motor_inertia: float = 0.0
    damping: float = 0.0
    friction: float = 0.0
    noise: float = 0.0
    delay_s: tuple[float, float] = (0.0, 0.0)
    coulomb_spread: float = 0.0
    sensor_gain: float = 0.0
    quantisation: bool = False
    noise_levels: tuple[float, ...] = ()

    def __post_init__(self):
        object.__setattr__(self, "noise_levels", tuple(self.noise_levels))    # a list from gym.make's dict too

    @property
    def physical(self) -> bool:
        return any(getattr(self, f) != 0.0 for f in ("ball_mass", "beam_inertia", "motor_inertia", "damping", "friction",
                                                     "coulomb_spread"))

    @property
    def active(self) -> bool:
        return (self.physical or self.noise != 0.0 or self.delayed or self.sensor_gain != 0.0 or self.quantisation
                or bool(self.noise_levels))

    @property
    def delayed(self) -> bool:
        return tuple(self.delay_s) != (0.0, 0.0)


#: the thesis' ball travel (Table 3.1, m): the default references are for it
THESIS_TRAVEL_M = 0.35
#: the default references on the thesis' rig (m); a rig of a shorter travel gets the same fractions of it
DEFAULT_REFERENCES_M = {"reference_m": 0.2, "reference_range_m": 0.25}


@dataclass(frozen=True)
class EnvOptions:
    """What an episode of ``ballbeam/BallBeam-v0`` (and the rig env) is.

    Attributes
    ----------
    env_step_s : float
        Time one ``step`` covers (s). The 1 kHz inner loop (the chain and the plant, at
        ``spec.sampling.control_rate_Hz``) holds the action for the whole step; it must be a
        whole number of inner periods. 0.01 by default; 0.001 gives one inner tick a step.
    duration_s : float
        Truncation time (simulated s): ``truncated`` once an episode has lasted this long.
    reference : "fixed", "random_step" or "square"
        ``fixed``: a step at t = 0 to ``reference_m``; ``random_step``: a step at t = 0 to a target
        drawn uniformly from +-``reference_range_m`` each episode; ``square``: +-``reference_m``
        with period ``square_period_s``, starting high. ``reference_m`` and ``reference_range_m``
        None (default): 0.2 m and 0.25 m on the thesis' rig, the same fractions of a shorter
        travel on another (bb01: 0.109 m and 0.136 m of its 0.19 m), :meth:`for_travel`.
    x0_range_m : float
        The ball starts at rest at a position drawn uniformly from +-this (0: at the pivot).
    friction, inductance : bool
        The motor's Coulomb friction (its dead zone) and armature inductance in the twin.
    noise : bool
        The chain's noise (position, angle, input) at the spec's levels.
    randomisation : Randomisation
    x_scale_m, action_weight : float
        The reward's scales, see :mod:`ballbeam.gym.episode`.
    tracking_cost : "squared" or "absolute"
        The tracking term: ``(e / x_scale_m)^2``, or ``|e| / x_scale_m``, which weighs a small
        steady error or oscillation more against the step's transient.
    spec : str or None
        A rig spec TOML (full or overlay); None: the thesis' rig.
    render_size : (int, int)
        Width and height of ``rgb_array`` frames (even numbers).
    camera : str
        A camera of the scene, as ``ballbeam render --camera``.
    """

    env_step_s: float = 0.01
    duration_s: float = 20.0
    reference: Literal["fixed", "random_step", "square"] = "fixed"
    reference_m: float | None = None
    reference_range_m: float | None = None
    square_period_s: float = 10.0
    x0_range_m: float = 0.0
    friction: bool = True
    inductance: bool = True
    noise: bool = True
    randomisation: Randomisation = field(default_factory=Randomisation)
    x_scale_m: float = 0.1
    action_weight: float = 0.01
    tracking_cost: Literal["squared", "absolute"] = "squared"
    spec: str | None = None
    render_size: tuple[int, int] = (640, 480)
    camera: str = "three_quarter"

    def for_travel(self, travel_m: float) -> "EnvOptions":
        """The options with the default references (None) set for a rig of ``travel_m``: the thesis'
        0.2 m and 0.25 m (:data:`DEFAULT_REFERENCES_M`) times ``min(1, travel_m / 0.35 m)``."""
        k = min(1.0, float(travel_m) / THESIS_TRAVEL_M)
        return replace(self, **{name: v * k for name, v in DEFAULT_REFERENCES_M.items() if getattr(self, name) is None})

    def validate(self, travel_m: float, inner_dt_s: float) -> None:
        """Raise ValueError with one line for an impossible option."""
        n = self.env_step_s / inner_dt_s
        if not (math.isfinite(n) and n >= 1 - 1e-9 and abs(n - round(n)) < 1e-9):
            raise ValueError(f"env_step_s={self.env_step_s} is not a whole number of inner periods of {inner_dt_s} s")
        if not (math.isfinite(self.duration_s) and self.duration_s >= self.env_step_s):
            raise ValueError(f"duration_s={self.duration_s} must be at least one env step")
        if self.duration_s > MAX_DURATION_S:
            raise ValueError(f"duration_s={self.duration_s:g} is beyond {MAX_DURATION_S:g} s: an episode's noise tracks are "
                             f"drawn for its whole length at reset (24 B an inner tick), and a run is at most an hour")
        if self.reference not in REFERENCE_KINDS:
            raise ValueError(f"reference={self.reference!r}: one of {', '.join(REFERENCE_KINDS)}")
        resolved = self.for_travel(travel_m)
        for name in ("reference_m", "reference_range_m", "x0_range_m"):
            v = getattr(resolved, name)
            if not (math.isfinite(v) and abs(v) < travel_m):
                raise ValueError(f"{name}={v} is beyond the ball's travel of +-{travel_m} m")
        if self.reference == "square" and not self.square_period_s > 0:
            raise ValueError("square_period_s must be positive")
        if self.tracking_cost not in ("squared", "absolute"):
            raise ValueError(f"tracking_cost={self.tracking_cost!r}: 'squared' or 'absolute'")
        if not (self.x_scale_m > 0 and self.action_weight >= 0):
            raise ValueError("x_scale_m must be positive and action_weight non-negative")
        d = self.randomisation.delay_s
        if not (len(d) == 2 and all(isinstance(v, (int, float)) and math.isfinite(v) for v in d)
                and 0.0 <= d[0] <= d[1] <= MAX_DELAY_S):
            raise ValueError(f"randomisation.delay_s={d!r}: (lo, hi) with 0 <= lo <= hi <= {MAX_DELAY_S} s")
        if not isinstance(self.randomisation.quantisation, bool):
            raise ValueError(f"randomisation.quantisation={self.randomisation.quantisation!r}: true or false")
        s = self.randomisation.coulomb_spread
        if not (isinstance(s, (int, float)) and math.isfinite(s) and 0.0 <= s < 1.0):
            raise ValueError(f"randomisation.coulomb_spread={s}: a half-width in [0, 1) (levels stay positive)")
        lv = self.randomisation.noise_levels
        if not all(isinstance(v, (int, float)) and math.isfinite(v) and v > 0 for v in lv):
            raise ValueError(f"randomisation.noise_levels={lv!r}: positive scales of the spec's noise, e.g. (1, 3, 10)")
        if lv and self.randomisation.noise:
            raise ValueError("randomisation: give noise (a continuous scale) or noise_levels (the noise family), not both")
        for f in fields(Randomisation):
            if f.name in ("delay_s", "coulomb_spread", "quantisation", "noise_levels"):
                continue
            v = getattr(self.randomisation, f.name)
            if not (math.isfinite(v) and 0.0 <= v < 1.0 / 3.0):
                raise ValueError(f"randomisation.{f.name}={v}: a relative std in [0, 1/3) (factors stay positive)")

    def steps(self, inner_dt_s: float) -> tuple[int, int]:
        """(inner ticks per env step, env steps per episode)."""
        m = int(round(self.env_step_s / inner_dt_s))
        return m, int(round(self.duration_s / self.env_step_s))


def options_from_kwargs(options: EnvOptions | None, kwargs: dict) -> EnvOptions:
    """``options`` (or the defaults) with the keyword overrides ``gym.make`` passed; a dict for
    ``randomisation`` becomes a :class:`Randomisation`."""
    base = options if options is not None else EnvOptions()
    if "randomisation" in kwargs and isinstance(kwargs["randomisation"], dict):
        r = dict(kwargs["randomisation"])
        if "delay_s" in r:
            r["delay_s"] = tuple(r["delay_s"])
        kwargs = {**kwargs, "randomisation": Randomisation(**r)}
    names = {f.name for f in fields(EnvOptions)}
    bad = sorted(set(kwargs) - names)
    if bad:
        raise TypeError(f"unknown option(s) {', '.join(bad)}; options: {', '.join(sorted(names))}")
    return replace(base, **kwargs) if kwargs else base
