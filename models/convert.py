"""Pure conversions between the rig's physical quantities and its board's raw signals.

Used by the twin's signal chain (:mod:`ballbeam.models.chain`, which holds the converters) and by the
hardware bridge alike, so the twin sees the numbers the board will see. All functions are pure; their
arguments carry their units. :func:`calibrate` is the rig's calibration, the one formula: the chain's
``calibrate`` step, :meth:`~ballbeam.models.chain.ChainConstants.calibrate` and the hardware's
:func:`counts_to_angle_rad` and :func:`sensor_volts_to_position_m` are it.

Conventions (rig-facts, Sec. 6.1, App. F):

- Encoder: ``counts_per_rev`` counts per output revolution, zero where the beam was at
  start (levelled by hand); ``theta = sign * counts * 2 pi / counts_per_rev``.
- Position sensor: one rail fed with ``supply_V``; the return reads
  ``(L - X) / L * supply_V`` with ``X = x + L/2`` the distance from the grounded end
  (eq. 6.1), times the sensor amplifier's gain; so ``x = L/2 - v L / (gain supply_V)``.
- Motor command: the board's analog output times the amplifier gain is the motor voltage;
  ``polarity`` maps the model's positive voltage (positive torque on theta) to the wiring.
"""

from __future__ import annotations

import math

__all__ = [
    "calibrate", "counts_to_angle_rad", "sensor_volts_to_position_m", "motor_to_board_V", "board_to_motor_V", "clip",
    "first_order_alpha",
]


def clip(v: float, limit: float) -> float:
    """v limited to [-limit, limit]; NaN comes back as 0.0."""
    if v != v:  # NaN
        return 0.0
    return limit if v > limit else (-limit if v < -limit else v)


def calibrate(length_m, span_V, centre, rad_per_count, counts, ai_V):
    """(ball position m from mid-beam, beam angle rad) from (encoder counts, analog-input volts), for
    floats or numpy arrays alike: ``x = L (c - v / span)`` (eq. 6.2 with X = x + L/2; ``span`` the
    sensor's volts over the beam, amplifier gain times supply; ``c`` its reading at mid-beam as a
    fraction of the span, ``electronics.sensor_centre_fraction``: 1/2 on the thesis' divider, 0 on the
    BB01) and ``theta = counts rad_per_count`` (Table F.1: 2 pi / 400000 rad per count).

    The constants come first so that ``functools.partial`` binds them once (the chain's step)."""
    return length_m * (centre - ai_V / span_V), counts * rad_per_count


def counts_to_angle_rad(counts: int, counts_per_rev: int, sign: int = 1) -> float:
    """Beam angle (rad) from encoder counts: :func:`calibrate`'s angle, the counts signed by ``sign``."""
    return calibrate(1.0, 1.0, 0.0, 2.0 * math.pi / counts_per_rev, sign * counts, 0.0)[1]


def sensor_volts_to_position_m(v: float, length_m: float, supply_V: float, gain: float = 1.0,
                               centre: float = 0.5) -> float:
    """Ball position from mid-beam (m) from the sensor voltage: :func:`calibrate`'s position, the
    span ``gain supply_V``."""
    return calibrate(length_m, gain * supply_V, centre, 0.0, 0, v)[0]


def motor_to_board_V(motor_V: float, amplifier_gain: float, polarity: int = 1) -> float:
    """The board output that makes the amplifier put ``motor_V`` (model sign) on the motor."""
    return polarity * motor_V / amplifier_gain


def board_to_motor_V(board_V: float, amplifier_gain: float, amplifier_max_V: float, polarity: int = 1) -> float:
    """The motor voltage (model sign) for a board output: gain, then the amplifier's rail."""
    return clip(polarity * board_V * amplifier_gain, amplifier_max_V)


def first_order_alpha(cutoff_Hz: float, dt_s: float) -> float:
    """Coefficient a of the ZOH-exact first-order low-pass ``y += (1 - a) (u - y)``."""
    return math.exp(-2.0 * math.pi * cutoff_Hz * dt_s)
